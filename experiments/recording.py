"""Rerun recordings (.rrd) of the twin under control: 3D chain, tracking, hysteresis, pneumatics.

Built against rerun-sdk 0.41 (pinned in pyproject.toml; its API moves between releases). Every
series is logged whole with ``rr.send_columns`` on two time lines, ``sample`` (sequence: the control
sample index k) and ``time`` (duration: simulated time t_k, s), into a per-call
``rr.RecordingStream`` (never the global one). The file is written atomically: a temporary file
beside the target, renamed into place only once the stream is flushed and closed. A caller's
``live`` stream (``srm record --connect/--serve/--stdout``: ``rr.script_setup``'s) then gets the
same data and blueprint.

Entity paths (all SI units; rad, N m, bar, Hz):

- ``world``: view coordinates (right-handed, z up), the MuJoCo world frame.
- ``world/base``: the clamp body (static transform) with its geoms as children
  (``world/base/clamp``: a box, ``world/base/root_half``: a capsule).
- ``world/links/link_i``: each link body's pose per sample (``Transform3D``, from ``xpos`` and
  ``xquat`` after ``mj_kinematics``), its geom as a static capsule child ``.../link_i_geom``.
- ``world/tip``: the tip site's frame per sample (``Transform3D`` + ``TransformAxes3D``), and
  ``world/tip_trace``: the tip's path over the whole run (static line strip).
- ``plots/tracking/{x1,r1}`` (+ ``x1_true``): the paper's Fig. 4-6 tracking plots (rad).
- ``plots/hysteresis/z_true``, ``plots/hysteresis/z_hat/<name>``: eq. 1b's z (N m) and its
  estimates.
- ``plots/pressures/group_{0,1,2}`` (+ ``command``): group pressures (bar), signed command A.
- ``plots/mode``: the active mode as an integer code, ``states/mode``: the same as labelled state
  changes (one row per switch, in a state-timeline view).
- ``plots/cc_residual``: distance of the shape from constant curvature (rad).
- ``spectrogram/power``: the reference's STFT power (static tensor, dB re its maximum, rows =
  frequency from 0 Hz up to ``spectrogram_f_max``, columns = time), and
  ``spectrogram/dominant_hz``: its dominant frequency per spectrogram column (Hz, paper Fig. 3).
- ``info``: a markdown note (static) with the caller's metadata.

``write_recording_2d`` records the 2-DoF twin (``srm.twin.twin.Twin2D``: a hinge pair per segment
about axes a = -y, in the plane of gravity, and b = -z; tip angles x1 = (theta_a, theta_b)) on the
same time lines, written as atomically. Its entity paths, ``{a,b}`` one per axis:

- ``world``, ``world/base``, ``world/links/link_i``, ``world/tip``, ``world/tip_trace``: as above,
  the chain now bending in 3D (theta_a > 0 lifts the tip along +z, theta_b > 0 moves it along -y).
- ``plots/tracking/{a,b}/{x1,r1}`` (+ ``x1_true``): each axis' tip angle and reference (rad).
- ``plots/hysteresis/{a,b}/z_true``, ``plots/hysteresis/{a,b}/z_hat/<name>``: z per axis (N m).
- ``plots/pressures/group_{0,1,2}``: group pressures (bar), ``plots/pressures/command/{a,b}``: the
  command (A_a, A_b) (bar).
- ``plots/mode``, ``states/mode``: as above, only when a mode is given.
- ``plots/cc_residual``: the shape's distance from constant curvature over both axes (rad).
- ``tip_angle/reference``: the reference's whole path r1 in tip-angle space (static line strip,
  x = theta_a, y = theta_b, rad; rerun's 2D views draw y downwards), ``tip_angle/target``: r1 per
  sample (a point), ``tip_angle/tip``: the measured x1 per sample (a point),
  ``tip_angle/tip_trace``: its whole path (static line strip), ``tip_angle/axes``: the theta_a and
  theta_b axes through 0 (static).
- ``info``: as above.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import uuid
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from srm.twin import names
from srm.twin.atomic import atomic_write

APPLICATION_ID = "srm_twin"
TIMELINE_SAMPLE = "sample"  # sequence: control sample index k
TIMELINE_TIME = "time"  # duration: simulated time t_k (s)

WORLD = "world"
BASE = "world/base"
LINKS = "world/links"
TIP = "world/tip"
TIP_TRACE = "world/tip_trace"
TRACKING = "plots/tracking"
HYSTERESIS = "plots/hysteresis"
PRESSURES = "plots/pressures"
MODE = "plots/mode"
MODE_STATE = "states/mode"
CC_RESIDUAL = "plots/cc_residual"
SPECTROGRAM = "spectrogram/power"
DOMINANT = "spectrogram/dominant_hz"
INFO = "info"
AXES = ("a", "b")  # the 2-DoF twin's bending axes: column 0 and column 1 of its (T, 2) series
TIP_ANGLE = "tip_angle"
TIP_ANGLE_REFERENCE = "tip_angle/reference"
TIP_ANGLE_TARGET = "tip_angle/target"
TIP_ANGLE_TIP = "tip_angle/tip"
TIP_ANGLE_TRACE = "tip_angle/tip_trace"
TIP_ANGLE_AXES = "tip_angle/axes"

DB_FLOOR = -60.0  # dB re the spectrogram's maximum: the tensor's lower bound
_TIP_AXIS_LENGTH = 0.01  # m, drawn length of the tip frame's axes
_GROUP_COLORS = ((214, 39, 40), (44, 160, 44), (31, 119, 180))
_HAT_COLORS = ((255, 127, 14), (148, 103, 189), (140, 86, 75), (227, 119, 194), (188, 189, 34))
_TRACK_COLORS = {"r1": (128, 128, 128), "x1": (31, 119, 180), "x1_true": (255, 127, 14)}
# The camera's offset from the model's centre, in model extents: planar from the side (-y) so the
# vertical bending plane faces the viewer; 2-DoF from behind, above and aside to see both axes.
_EYE_PLANAR = (0.05, -0.65, 0.15)
_EYE_2D = (-0.35, -0.5, 0.35)


@dataclass(frozen=True)
class LinkPoses:
    """World poses per sample of the model's bodies and of the tip site (Fig. 1's chain in 3D)."""

    body_ids: np.ndarray  # (B,) body ids, world (0) excluded
    body_pos: np.ndarray  # m, (T, B, 3) xpos
    body_quat: np.ndarray  # (T, B, 4) xquat, MuJoCo order (w, x, y, z)
    tip_pos: np.ndarray  # m, (T, 3) site_xpos of the tip
    tip_quat: np.ndarray  # (T, 4) tip frame orientation (w, x, y, z)


def link_poses(model: mujoco.MjModel, qpos: np.ndarray) -> LinkPoses:
    """Forward kinematics (mj_kinematics) of qpos (T, nq) on a private MjData of ``model``."""
    qpos = np.asarray(qpos, dtype=float)
    if qpos.ndim != 2 or qpos.shape[1] != model.nq:
        raise ValueError(f"qpos must have shape (T, nq={model.nq}), got {qpos.shape}")
    data = mujoco.MjData(model)
    tip = model.site(names.TIP_SITE).id
    bodies = np.arange(1, model.nbody)
    n = qpos.shape[0]
    body_pos = np.empty((n, bodies.size, 3))
    body_quat = np.empty((n, bodies.size, 4))
    tip_pos = np.empty((n, 3))
    tip_quat = np.empty((n, 4))
    for k in range(n):
        data.qpos[:] = qpos[k]
        mujoco.mj_kinematics(model, data)
        body_pos[k] = data.xpos[bodies]
        body_quat[k] = data.xquat[bodies]
        tip_pos[k] = data.site_xpos[tip]
        mujoco.mju_mat2Quat(tip_quat[k], data.site_xmat[tip])
    return LinkPoses(bodies, body_pos, body_quat, tip_pos, tip_quat)


def _xyzw(q_wxyz: np.ndarray) -> np.ndarray:
    """MuJoCo (w, x, y, z) -> rerun (x, y, z, w)."""
    return np.ascontiguousarray(np.asarray(q_wxyz)[..., [1, 2, 3, 0]])


def _body_name(model: mujoco.MjModel, body: int) -> str:
    return model.body(body).name or f"body_{body}"


def body_entity(model: mujoco.MjModel, body: int) -> str:
    """Entity path: ``world/<name>`` for a body welded to the world, else ``world/links/<name>``."""
    name = _body_name(model, body)
    return f"{WORLD}/{name}" if model.body_weldid[body] == 0 else f"{LINKS}/{name}"


# --- input checks ------------------------------------------------------------------------------
def _series(name: str, value: Any, n: int, *, finite: bool = False) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    if a.shape != (n,):
        raise ValueError(f"{name} must have shape (T,) = ({n},), got {a.shape}")
    if finite and not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite")
    return a


def _modes(mode: Any, n: int, mode_names: Sequence[str] | None) -> tuple[np.ndarray, list[str]]:
    """(integer code per sample (T,), label per sample) from integer or string modes."""
    m = np.asarray(mode)
    if m.shape != (n,):
        raise ValueError(f"mode must have shape (T,) = ({n},), got {m.shape}")
    if m.dtype.kind in "iub":
        codes = m.astype(np.int64)
        if mode_names is None:
            return codes, [str(c) for c in codes.tolist()]
        if codes.min() < 0 or codes.max() >= len(mode_names):
            raise ValueError(
                f"mode codes must lie in [0, {len(mode_names) - 1}] for mode_names="
                f"{list(mode_names)}, got [{codes.min()}, {codes.max()}]"
            )
        return codes, [mode_names[c] for c in codes.tolist()]
    if m.dtype.kind in "US":
        labels = [str(s) for s in m]
        names = list(mode_names) if mode_names is not None else sorted(set(labels))
        unknown = sorted(set(labels) - set(names))
        if unknown:
            raise ValueError(f"mode labels {unknown} are not in mode_names={names}")
        index = {s: i for i, s in enumerate(names)}
        return np.array([index[s] for s in labels], dtype=np.int64), labels
    raise ValueError(f"mode must hold integers or strings, got dtype {m.dtype}")


@dataclass(frozen=True)
class _Spectrogram:
    freqs: np.ndarray  # Hz, (F,) ascending, cropped to f_max
    times: np.ndarray  # s, (K,) decimated
    db: np.ndarray  # dB re max, (F, K), float32
    dominant: np.ndarray  # Hz, (K,)


def _spectrogram(spec: Any, *, f_max: float, max_columns: int) -> _Spectrogram:
    try:
        freqs, times, power = spec
    except (TypeError, ValueError) as exc:
        raise ValueError(
            "spectrogram must be a tuple (freqs (F,), times (K,), power (F, K))"
        ) from exc
    freqs = np.asarray(freqs, dtype=float)
    times = np.asarray(times, dtype=float)
    power = np.asarray(power, dtype=float)
    if freqs.ndim != 1 or times.ndim != 1 or freqs.size < 2 or times.size < 1:
        raise ValueError(
            f"spectrogram freqs and times must be 1-D (freqs with >= 2 bins), got {freqs.shape} "
            f"and {times.shape}"
        )
    if power.shape != (freqs.size, times.size):
        raise ValueError(
            f"spectrogram power must have shape (F, K) = ({freqs.size}, {times.size}), got "
            f"{power.shape} (scipy.signal.spectrogram's layout; transpose a (K, F) array)"
        )
    if not (np.all(np.diff(freqs) > 0) and np.all(np.isfinite(power)) and np.all(power >= 0)):
        raise ValueError("spectrogram freqs must increase and power must be finite and >= 0")
    if not (np.isfinite(f_max) and f_max > freqs[0]):
        raise ValueError(f"spectrogram_f_max must be > {freqs[0]} Hz, got {f_max!r}")
    if max_columns < 1:
        raise ValueError(f"spectrogram_max_columns must be >= 1, got {max_columns!r}")
    dominant = freqs[np.argmax(power, axis=0)]
    keep = freqs <= f_max
    stride = max(1, -(-times.size // max_columns))  # ceil: at most max_columns columns
    p = power[keep][:, ::stride]
    peak = float(p.max())
    with np.errstate(divide="ignore"):
        db = 10.0 * np.log10(p / peak) if peak > 0 else np.full(p.shape, DB_FLOOR)
    db = np.maximum(db, DB_FLOOR).astype(np.float32)
    return _Spectrogram(freqs[keep], times[::stride], db, dominant[::stride])


# --- the recording ------------------------------------------------------------------------------
def _eye(model: mujoco.MjModel | None, offset: Sequence[float]) -> rrb.EyeControls3D | None:
    """A 3D camera at the model's centre + extent * offset, looking at the centre, z up."""
    if model is None:
        return None
    centre = np.asarray(model.stat.center, dtype=float)
    extent = float(model.stat.extent)  # m
    return rrb.EyeControls3D(
        position=centre + extent * np.asarray(offset, dtype=float),
        look_target=centre,
        eye_up=[0.0, 0.0, 1.0],
    )


def _twin_tabs(eye: rrb.EyeControls3D | None) -> rrb.Tabs:
    return rrb.Tabs(
        rrb.Spatial3DView(origin=WORLD, name="twin (3D)", eye_controls=eye),
        rrb.TextDocumentView(origin=INFO, name="info"),
    )


def _hysteresis_name(z_hat_names: Sequence[str]) -> str:
    if not z_hat_names:
        return "z_true (N m)"
    return "z_true vs " + ", ".join(f"hat z ({n})" for n in z_hat_names) + " (N m)"


def _layout(root: Any) -> rrb.Blueprint:
    """``root`` with the time panel on simulated time and the side panels collapsed."""
    return rrb.Blueprint(
        root,
        rrb.TimePanel(timeline=TIMELINE_TIME),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        collapse_panels=False,
    )


def blueprint(
    *,
    z_hat_names: Sequence[str] = (),
    spectrogram: bool = True,
    model: mujoco.MjModel | None = None,
) -> rrb.Blueprint:
    """The viewer layout: 3D twin and spectrogram on the left, time histories on the right.

    With ``model``, the 3D camera looks at the model's centre from the side (-y), so the vertical
    bending plane faces the viewer.
    """
    left: list[Any] = [_twin_tabs(_eye(model, _EYE_PLANAR))]
    if spectrogram:
        left.append(
            rrb.TensorView(
                origin=SPECTROGRAM,
                name="reference spectrogram (dB re max; frequency up, time right)",
                slice_selection=rrb.TensorSliceSelection(
                    width=rr.TensorDimensionSelection(1),
                    height=rr.TensorDimensionSelection(0, invert=True),
                ),
                scalar_mapping=rrb.TensorScalarMapping(colormap="viridis"),
            )
        )
    right: list[Any] = [
        rrb.TimeSeriesView(origin=TRACKING, name="x1 vs r1 (rad)"),
        rrb.TimeSeriesView(origin=HYSTERESIS, name=_hysteresis_name(z_hat_names)),
        rrb.TimeSeriesView(origin=PRESSURES, name="group pressures (bar)"),
        rrb.Horizontal(
            rrb.StateTimelineView(origin=MODE_STATE, name="active mode"),
            rrb.TimeSeriesView(origin=CC_RESIDUAL, name="CC residual (rad)"),
        ),
    ]
    if spectrogram:
        right.append(rrb.TimeSeriesView(origin=DOMINANT, name="dominant frequency (Hz)"))
    return _layout(
        rrb.Horizontal(rrb.Vertical(*left, row_shares=[3, 2][: len(left)]), rrb.Vertical(*right))
    )


def _square_bounds(points: np.ndarray, margin: float = 0.1) -> rrb.VisualBounds2D:
    """Equal x and y ranges about the points' bounding box (+ margin each side), so that a circle
    in tip-angle space shows as a circle."""
    lo, hi = np.nanmin(points, axis=0), np.nanmax(points, axis=0)
    centre = 0.5 * (lo + hi)
    half = 0.5 * float(np.max(hi - lo)) * (1.0 + 2.0 * margin) or 0.1  # rad; 0.1: a still run
    return rrb.VisualBounds2D(
        x_range=[centre[0] - half, centre[0] + half],
        y_range=[centre[1] - half, centre[1] + half],
    )


def blueprint_2d(
    *,
    z_hat_names: Sequence[str] = (),
    mode: bool = False,
    model: mujoco.MjModel | None = None,
    tip_angles: np.ndarray | None = None,
) -> rrb.Blueprint:
    """The 2-DoF layout: the 3D twin over the tip-angle plane on the left, per-axis histories on
    the right (the mode's timeline only with ``mode``).

    With ``model`` the 3D camera looks at the model's centre from behind, above and aside, so that
    bending about both axes shows; ``tip_angles`` ((T, 2) rad) frame the tip-angle view.
    """
    bounds = None if tip_angles is None else _square_bounds(np.asarray(tip_angles, dtype=float))
    tip_view = rrb.Spatial2DView(
        origin=TIP_ANGLE,
        name="tip angles: reference vs measured x1 (theta_a right, theta_b down; rad)",
        visual_bounds=bounds,
    )
    hyst = _hysteresis_name(z_hat_names)
    bottom: list[Any] = [rrb.TimeSeriesView(origin=CC_RESIDUAL, name="CC residual (rad)")]
    if mode:
        bottom.insert(0, rrb.StateTimelineView(origin=MODE_STATE, name="active mode"))
    right = rrb.Vertical(
        *(
            rrb.TimeSeriesView(origin=f"{TRACKING}/{ax}", name=f"{ax}: x1 vs r1 (rad)")
            for ax in AXES
        ),
        rrb.Horizontal(
            *(rrb.TimeSeriesView(origin=f"{HYSTERESIS}/{ax}", name=f"{ax}: {hyst}") for ax in AXES)
        ),
        rrb.TimeSeriesView(origin=PRESSURES, name="group pressures, command (A_a, A_b) (bar)"),
        rrb.Horizontal(*bottom),
    )
    left = rrb.Vertical(_twin_tabs(_eye(model, _EYE_2D)), tip_view, row_shares=[3, 2])
    return _layout(rrb.Horizontal(left, right))


def _indexes(samples: np.ndarray, times: np.ndarray) -> list[rr.TimeColumn]:
    return [
        rr.TimeColumn(TIMELINE_SAMPLE, sequence=np.asarray(samples, dtype=np.int64)),
        rr.TimeColumn(TIMELINE_TIME, duration=np.asarray(times, dtype=float)),
    ]


def _scalars(
    rec: rr.RecordingStream,
    entity: str,
    index: list[rr.TimeColumn],
    values: np.ndarray,
    *,
    name: str,
    color: Sequence[int] | None = None,
) -> None:
    rec.log(entity, rr.SeriesLines(names=name, colors=color), static=True)
    rec.send_columns(entity, indexes=index, columns=rr.Scalars.columns(scalars=values))


def _log_model(rec: rr.RecordingStream, model: mujoco.MjModel, poses: LinkPoses, index) -> None:
    """Bodies (static or per-sample transforms), their geoms as static shapes, the tip frame."""
    rec.log(WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    for j, body in enumerate(poses.body_ids):
        entity = body_entity(model, int(body))
        pos, quat = poses.body_pos[:, j], _xyzw(poses.body_quat[:, j])
        if model.body_weldid[body] == 0:
            rec.log(entity, rr.Transform3D(translation=pos[0], quaternion=quat[0]), static=True)
        else:
            rec.send_columns(
                entity,
                indexes=index,
                columns=rr.Transform3D.columns(translation=pos, quaternion=quat),
            )
        for g in np.flatnonzero(model.geom_bodyid == body):
            _log_geom(rec, model, int(g), entity)
    rec.send_columns(
        TIP,
        indexes=index,
        columns=rr.Transform3D.columns(translation=poses.tip_pos, quaternion=_xyzw(poses.tip_quat)),
    )
    rec.log(TIP, rr.TransformAxes3D(_TIP_AXIS_LENGTH), static=True)
    rec.log(
        TIP_TRACE,
        rr.LineStrips3D([poses.tip_pos], radii=0.0003, colors=[(230, 230, 230)]),
        static=True,
    )


def _log_geom(rec: rr.RecordingStream, model: mujoco.MjModel, g: int, parent: str) -> None:
    """One geom in its body's frame: cylinders and capsules as capsules, boxes, spheres."""
    kind = mujoco.mjtGeom(int(model.geom_type[g]))
    size, pos, quat = model.geom_size[g], model.geom_pos[g], model.geom_quat[g]
    color = np.round(255 * model.geom_rgba[g]).astype(np.uint8)
    entity = f"{parent}/{model.geom(g).name or f'geom_{g}'}"
    if kind in (mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_CAPSULE):
        # MuJoCo: centred on pos, axis = local z, half-length size[1]; rerun: from 0 to +length z.
        rot = np.empty(9)
        mujoco.mju_quat2Mat(rot, quat)
        start = pos - rot.reshape(3, 3)[:, 2] * size[1]
        shape: rr.Capsules3D | rr.Boxes3D | rr.Ellipsoids3D = rr.Capsules3D(
            lengths=[2.0 * size[1]],
            radii=[size[0]],
            translations=[start],
            quaternions=[_xyzw(quat)],
            colors=[color],
            fill_mode="solid",
        )
    elif kind == mujoco.mjtGeom.mjGEOM_BOX:
        shape = rr.Boxes3D(
            half_sizes=[size],
            centers=[pos],
            quaternions=[_xyzw(quat)],
            colors=[color],
            fill_mode="solid",
        )
    elif kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        shape = rr.Ellipsoids3D(
            half_sizes=[[size[0]] * 3], centers=[pos], colors=[color], fill_mode="solid"
        )
    else:
        return  # other geom types have no visual role in the twin's model
    rec.log(entity, shape, static=True)


def _info_markdown(
    info: Mapping[str, Any] | None, n: int, duration: float, *, title: str = "SRM twin recording"
) -> str:
    lines = [
        f"# {title}",
        "",
        f"{n} samples, {duration:.2f} s simulated. Time lines: `{TIMELINE_SAMPLE}` (sample "
        f"index) and `{TIMELINE_TIME}` (simulated time).",
        "",
    ]
    lines += [f"- **{k}**: {v}" for k, v in (info or {}).items()]
    return "\n".join(lines) + "\n"


def save_recording(
    path: str | Path,
    log: Callable[[rr.RecordingStream], None],
    *,
    default_blueprint: rrb.Blueprint | None = None,
) -> Path:
    """Run ``log(rec)`` on a fresh RecordingStream saving to a temp file, then rename it to path.

    If ``log`` raises, the temporary file is removed and an existing file at ``path`` is kept.
    """

    def write(tmp: Path) -> None:
        rec = rr.RecordingStream(APPLICATION_ID, recording_id=uuid.uuid4())
        rec.save(tmp, default_blueprint=default_blueprint)
        try:
            log(rec)
            rec.flush()
        finally:
            rec.disconnect()  # closes the file (writes its footer) before the rename or removal
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp's 0600 -> the usual permissions of a new file

    return atomic_write(Path(path), write)


@dataclass(frozen=True)
class _Run:
    """The validated inputs of one recording."""

    t: np.ndarray  # s, (T,)
    qpos: np.ndarray  # rad, (T, nq)
    tracking: dict[str, np.ndarray]  # r1, x1 (+ x1_true), rad
    z_true: np.ndarray  # N m
    z_hat: dict[str, np.ndarray]  # N m, per estimator
    pressures: np.ndarray  # bar, (T, 3)
    command: np.ndarray | None  # bar
    mode_codes: np.ndarray  # (T,) int
    mode_labels: list[str]  # (T,) label per sample
    cc_residual: np.ndarray  # rad
    spectrogram: _Spectrogram | None
    info: str  # markdown


def _log_tracking(
    rec: rr.RecordingStream,
    prefix: str,
    index: list[rr.TimeColumn],
    tracking: Mapping[str, np.ndarray],
    suffix: str = "",
) -> None:
    for name, values in tracking.items():
        label = name + suffix
        _scalars(rec, f"{prefix}/{name}", index, values, name=label, color=_TRACK_COLORS[name])


def _log_hysteresis(
    rec: rr.RecordingStream,
    prefix: str,
    index: list[rr.TimeColumn],
    z_true: np.ndarray,
    z_hat: Mapping[str, np.ndarray],
    suffix: str = "",
) -> None:
    _scalars(rec, f"{prefix}/z_true", index, z_true, name="z_true" + suffix, color=(0, 0, 0))
    for i, (name, z) in enumerate(z_hat.items()):
        color = _HAT_COLORS[i % len(_HAT_COLORS)]
        label = f"hat z ({name}){suffix}"
        _scalars(rec, f"{prefix}/z_hat/{name}", index, z, name=label, color=color)


def _log_pressures(rec: rr.RecordingStream, index: list[rr.TimeColumn], p: np.ndarray) -> None:
    for g in range(3):
        entity = f"{PRESSURES}/group_{g}"
        _scalars(rec, entity, index, p[:, g], name=f"group {g}", color=_GROUP_COLORS[g])


def _log_mode(
    rec: rr.RecordingStream,
    t: np.ndarray,
    index: list[rr.TimeColumn],
    codes: np.ndarray,
    labels: Sequence[str],
) -> None:
    """The mode code per sample, and its labelled state changes (one row per switch)."""
    _scalars(rec, MODE, index, codes.astype(float), name="mode code", color=(0, 0, 0))
    switches = np.flatnonzero(np.r_[True, codes[1:] != codes[:-1]])
    rec.send_columns(
        MODE_STATE,
        indexes=_indexes(switches, t[switches]),
        columns=rr.StateChange.columns(state=[labels[int(k)] for k in switches]),
    )


def _log_run(rec: rr.RecordingStream, model: mujoco.MjModel, run: _Run) -> None:
    """Everything of one run into ``rec``: whole series per entity with send_columns."""
    t = run.t
    index = _indexes(np.arange(t.size), t)
    rec.log(INFO, rr.TextDocument(run.info, media_type="text/markdown"), static=True)
    _log_model(rec, model, link_poses(model, run.qpos), index)
    _log_tracking(rec, TRACKING, index, run.tracking)
    _log_hysteresis(rec, HYSTERESIS, index, run.z_true, run.z_hat)
    _log_pressures(rec, index, run.pressures)
    if run.command is not None:
        _scalars(rec, f"{PRESSURES}/command", index, run.command, name="command A", color=(0, 0, 0))
    _log_mode(rec, t, index, run.mode_codes, run.mode_labels)
    _scalars(rec, CC_RESIDUAL, index, run.cc_residual, name="CC residual", color=(0, 0, 0))
    spec = run.spectrogram
    if spec is not None:
        # Row i is freqs[i]; the blueprint inverts the height axis so that frequency goes up.
        tensor = rr.Tensor(spec.db, dim_names=["frequency", "time"], value_range=(DB_FLOOR, 0.0))
        rec.log(SPECTROGRAM, tensor, static=True)
        rate = 1.0 / float(np.median(np.diff(t)))  # Hz: spectrogram times -> sample indices
        samples = np.rint((spec.times - t[0]) * rate).astype(np.int64)
        index = _indexes(samples, spec.times)
        _scalars(rec, DOMINANT, index, spec.dominant, name="dominant frequency", color=(0, 0, 0))


@dataclass(frozen=True)
class _Run2D:
    """The validated inputs of one 2-DoF recording; (T, 2) series have a column per axis."""

    t: np.ndarray  # s, (T,)
    qpos: np.ndarray  # rad, (T, nq)
    tracking: dict[str, np.ndarray]  # r1, x1 (+ x1_true), rad, (T, 2)
    z_true: np.ndarray  # N m, (T, 2)
    z_hat: dict[str, np.ndarray]  # N m, (T, 2) per estimator
    pressures: np.ndarray  # bar, (T, 3)
    command: np.ndarray | None  # bar, (T, 2)
    mode_codes: np.ndarray | None  # (T,) int
    mode_labels: list[str] | None  # (T,) label per sample
    cc_residual: np.ndarray  # rad, (T,)
    info: str  # markdown


def _log_tip_angle(
    rec: rr.RecordingStream, index: list[rr.TimeColumn], r1: np.ndarray, x1: np.ndarray
) -> None:
    """Tip-angle space: the whole reference and measured paths (static), their points per sample."""
    # Sizes in UI points: the plane's units are radians, whose drawn scale depends on the zoom.
    thin, dot = rr.Radius.ui_points(1.0), rr.Radius.ui_points(5.0)
    span = float(np.nanmax(np.abs(np.r_[r1.ravel(), x1.ravel()]))) or 0.1  # rad
    axes = [[[-span, 0.0], [span, 0.0]], [[0.0, -span], [0.0, span]]]
    rec.log(
        TIP_ANGLE_AXES,
        rr.LineStrips2D(
            axes,
            radii=rr.Radius.ui_points(0.5),
            colors=[(90, 90, 90)],
            labels=["theta_a", "theta_b"],
        ),
        static=True,
    )
    rec.log(
        TIP_ANGLE_REFERENCE,
        rr.LineStrips2D([r1], radii=thin, colors=[_TRACK_COLORS["r1"]], labels=["r1"]),
        static=True,
    )
    rec.log(
        TIP_ANGLE_TRACE,
        rr.LineStrips2D([x1], radii=thin, colors=[_TRACK_COLORS["x1"]], labels=["x1"]),
        static=True,
    )
    for entity, path, name in ((TIP_ANGLE_TARGET, r1, "r1"), (TIP_ANGLE_TIP, x1, "x1")):
        look = rr.Points2D.from_fields(radii=dot, colors=[_TRACK_COLORS[name]], labels=[name])
        rec.log(entity, look, static=True)
        rec.send_columns(entity, indexes=index, columns=rr.Points2D.columns(positions=path))


def _log_run_2d(rec: rr.RecordingStream, model: mujoco.MjModel, run: _Run2D) -> None:
    """Everything of one 2-DoF run into ``rec``: whole series per entity with send_columns."""
    t = run.t
    index = _indexes(np.arange(t.size), t)
    rec.log(INFO, rr.TextDocument(run.info, media_type="text/markdown"), static=True)
    _log_model(rec, model, link_poses(model, run.qpos), index)
    for i, ax in enumerate(AXES):
        tracking = {name: v[:, i] for name, v in run.tracking.items()}
        _log_tracking(rec, f"{TRACKING}/{ax}", index, tracking, suffix=f" ({ax})")
        z_hat = {name: z[:, i] for name, z in run.z_hat.items()}
        _log_hysteresis(rec, f"{HYSTERESIS}/{ax}", index, run.z_true[:, i], z_hat, f" ({ax})")
    _log_pressures(rec, index, run.pressures)
    if run.command is not None:
        for i, ax in enumerate(AXES):
            entity, color = f"{PRESSURES}/command/{ax}", ((0, 0, 0), (120, 120, 120))[i]
            _scalars(rec, entity, index, run.command[:, i], name=f"command A_{ax}", color=color)
    if run.mode_codes is not None and run.mode_labels is not None:
        _log_mode(rec, t, index, run.mode_codes, run.mode_labels)
    _scalars(rec, CC_RESIDUAL, index, run.cc_residual, name="CC residual", color=(0, 0, 0))
    _log_tip_angle(rec, index, run.tracking["r1"], run.tracking["x1"])


# --- input checks and the writers ---------------------------------------------------------------
def _pairs(name: str, value: Any, n: int) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    if a.shape != (n, 2):
        raise ValueError(f"{name} must have shape (T, 2) = ({n}, 2) (axes a, b), got {a.shape}")
    return a


def _check_run(
    model: mujoco.MjModel, t: Any, qpos: Any, pressures: Any
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, qpos, pressures) as float arrays: t strictly increasing, qpos finite (T, nq)."""
    t = _series("t", t, np.size(t), finite=True)
    n = t.size
    if n < 2 or not np.all(np.diff(t) > 0):
        raise ValueError(f"t must hold >= 2 strictly increasing times, got {n} samples")
    qpos = np.asarray(qpos, dtype=float)
    if qpos.shape != (n, model.nq) or not np.all(np.isfinite(qpos)):
        raise ValueError(
            f"qpos must be finite with shape (T, nq) = ({n}, {model.nq}), got {qpos.shape}"
        )
    pressures = np.asarray(pressures, dtype=float)
    if pressures.shape != (n, 3):
        raise ValueError(f"pressures must have shape (T, 3) = ({n}, 3), got {pressures.shape}")
    return t, qpos, pressures


def _write(
    path: str | Path,
    bp: rrb.Blueprint,
    log: Callable[[rr.RecordingStream], None],
    *,
    spawn: bool,
    live: Callable[[rrb.Blueprint], rr.RecordingStream] | None,
) -> Path:
    """``log`` into the file at ``path`` (atomically), then into ``live(bp)``; ``spawn``: view."""
    out = save_recording(path, log, default_blueprint=bp)
    if live is not None:
        rec = live(bp)
        log(rec)
        rec.flush()
    if spawn:
        open_viewer(out)
    return out


def write_recording(
    path: str | Path,
    *,
    model: mujoco.MjModel,
    t: np.ndarray,
    qpos: np.ndarray,
    x1: np.ndarray,
    r1: np.ndarray,
    z_true: np.ndarray,
    z_hat: Mapping[str, np.ndarray],
    pressures: np.ndarray,
    mode: np.ndarray,
    cc_residual: np.ndarray,
    spectrogram: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    spawn: bool = False,
    live: Callable[[rrb.Blueprint], rr.RecordingStream] | None = None,
    mode_names: Sequence[str] | None = None,
    command: np.ndarray | None = None,
    x1_true: np.ndarray | None = None,
    info: Mapping[str, Any] | None = None,
    spectrogram_f_max: float = 0.5,
    spectrogram_max_columns: int = 1024,
) -> Path:
    """Write a rerun recording of one run (paper Figs. 3-6 plus the twin's truth), atomically.

    Shapes: t (T,) s, qpos (T, model.nq) rad, x1 / r1 (T,) rad, z_true and each z_hat (T,) N m
    (eq. 1b), pressures (T, 3) bar, mode (T,) ints (labelled by ``mode_names``) or strings,
    cc_residual (T,) rad; spectrogram = (freqs (F,) Hz, times (K,) s, power (F, K)) of the
    reference (paper Fig. 3), cropped to ``spectrogram_f_max`` Hz and decimated to at most
    ``spectrogram_max_columns`` columns. ``command`` (T,) bar and ``x1_true`` (T,) rad are optional
    extra series. ``spawn=True`` also opens the viewer on the written file where one exists.
    ``live(blueprint)``, given, returns a further stream (a viewer, a web viewer, stdout: e.g.
    ``rr.script_setup``) that the same run and blueprint are logged into once the file is written.
    Returns the path written.
    """
    t, qpos, pressures = _check_run(model, t, qpos, pressures)
    n = t.size
    tracking = {"r1": _series("r1", r1, n), "x1": _series("x1", x1, n)}
    if x1_true is not None:
        tracking["x1_true"] = _series("x1_true", x1_true, n)
    codes, labels = _modes(mode, n, mode_names)
    run = _Run(
        t=t,
        qpos=qpos,
        tracking=tracking,
        z_true=_series("z_true", z_true, n),
        z_hat={str(k): _series(f"z_hat[{k!r}]", v, n) for k, v in z_hat.items()},
        pressures=pressures,
        command=None if command is None else _series("command", command, n),
        mode_codes=codes,
        mode_labels=labels,
        cc_residual=_series("cc_residual", cc_residual, n),
        spectrogram=None
        if spectrogram is None
        else _spectrogram(
            spectrogram, f_max=spectrogram_f_max, max_columns=spectrogram_max_columns
        ),
        info=_info_markdown(info, n, float(t[-1] - t[0])),
    )
    bp = blueprint(
        z_hat_names=list(run.z_hat), spectrogram=run.spectrogram is not None, model=model
    )
    return _write(path, bp, lambda rec: _log_run(rec, model, run), spawn=spawn, live=live)


def write_recording_2d(
    path: str | Path,
    *,
    model: mujoco.MjModel,
    t: np.ndarray,
    qpos: np.ndarray,
    x1: np.ndarray,
    r1: np.ndarray,
    z_true: np.ndarray,
    z_hat: Mapping[str, np.ndarray],
    pressures: np.ndarray,
    cc_residual: np.ndarray,
    mode: np.ndarray | None = None,
    mode_names: Sequence[str] | None = None,
    command: np.ndarray | None = None,
    x1_true: np.ndarray | None = None,
    info: Mapping[str, Any] | None = None,
    spawn: bool = False,
    live: Callable[[rrb.Blueprint], rr.RecordingStream] | None = None,
) -> Path:
    """Write a rerun recording of one run of the 2-DoF twin (``Twin2D``), atomically.

    Shapes, column 0 about axis a and column 1 about b: x1 / r1 (T, 2) rad (tip angles), z_true
    and each z_hat (T, 2) N m, ``command`` (T, 2) bar and ``x1_true`` (T, 2) rad (optional); t
    (T,) s, qpos (T, model.nq) rad (the dof = 2 model's hinge pairs), pressures (T, 3) bar,
    cc_residual (T,) rad; ``mode`` (T,) ints (labelled by ``mode_names``) or strings, optional.
    ``spawn`` and ``live`` as ``write_recording``'s. Returns the path written.
    """
    t, qpos, pressures = _check_run(model, t, qpos, pressures)
    n = t.size
    tracking = {"r1": _pairs("r1", r1, n), "x1": _pairs("x1", x1, n)}
    if x1_true is not None:
        tracking["x1_true"] = _pairs("x1_true", x1_true, n)
    codes, labels = (None, None) if mode is None else _modes(mode, n, mode_names)
    run = _Run2D(
        t=t,
        qpos=qpos,
        tracking=tracking,
        z_true=_pairs("z_true", z_true, n),
        z_hat={str(k): _pairs(f"z_hat[{k!r}]", v, n) for k, v in z_hat.items()},
        pressures=pressures,
        command=None if command is None else _pairs("command", command, n),
        mode_codes=codes,
        mode_labels=labels,
        cc_residual=_series("cc_residual", cc_residual, n),
        info=_info_markdown(info, n, float(t[-1] - t[0]), title="SRM 2-DoF twin recording"),
    )
    bp = blueprint_2d(
        z_hat_names=list(run.z_hat),
        mode=codes is not None,
        model=model,
        tip_angles=np.concatenate([tracking["r1"], tracking["x1"]]),
    )
    return _write(path, bp, lambda rec: _log_run_2d(rec, model, run), spawn=spawn, live=live)


def open_viewer(path: str | Path) -> bool:
    """Open the rerun viewer on a saved file, detached; False (with a note) where there is none."""
    exe = shutil.which("rerun") or shutil.which("rerun", path=str(Path(sys.executable).parent))
    has_display = sys.platform != "linux" or bool(
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    )
    if exe is None or not has_display:
        why = "no rerun executable on PATH" if exe is None else "no display"
        print(f"not opening the viewer ({why}); open it later with: rerun {path}", file=sys.stderr)
        return False
    subprocess.Popen(
        [exe, str(path)],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    return True
