"""``srm facts``: every physics figure the README quotes, measured on the twin -> DIR/facts.json
and DIR/facts.md.

The README's section "The twin, measured" is this command's markdown, pasted between the markers
``<!-- srm facts: begin -->`` and ``<!-- srm facts: end -->``; tests/experiments/test_facts.py
regenerates it and fails when they disagree, so a change to the physics cannot leave a stale
figure behind. The speed line is machine-dependent: it is marked as such in both files, and the
check skips it.

Each figure is measured the way tests/twin/test_physics.py checks it against beam theory (pure
moment, Euler-Bernoulli, cantilever sag, the slow loop); the tests keep their own closed-form
asserts. Nothing here changes a parameter default: each measurement lays its few changes (gravity
or hysteresis off, a finer timestep) over the parameters the command was given.
"""

from __future__ import annotations

import argparse
import math
import textwrap
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from srm.experiments.cli import add_common, load_common_params
from srm.experiments.progress import snapshot, stage, summary
from srm.twin.atomic import atomic_write, atomic_write_json
from srm.twin.params import SRMParams
from srm.twin.twin import Twin

FACTS_JSON = "facts.json"
FACTS_MD = "facts.md"
BEGIN = "<!-- srm facts: begin -->"
END = "<!-- srm facts: end -->"
SPEED_PREFIX = "- Speed (machine-dependent"  # the one bullet the README check does not compare

BETA1_L = 1.8751  # first root of the clamped-free Euler-Bernoulli frequency equation
PAPER_DAMPING = 1.9e-5  # N m s/rad, the paper's identified D (II.C.1)
FREQ_TIMESTEP = 2e-4  # s: fine enough that the integrator's own damping does not blur the period
LINKS_FULL = (10, 20, 40, 80)
LINKS_QUICK = (10, 20, 40)
LOOP_AMPLITUDE = 2.0  # bar, the triangle's peak command
SPEED_SECONDS = {True: 4.0, False: 20.0}  # simulated seconds per variant (quick, full)
STEP_HOLDS = {True: 40, False: 40}  # settled pressure steps for the z spread (same in both)
STEP_HOLD_S = 2.0  # s per step: the default rod has settled well within it


def linear_params(base: SRMParams, **over: dict[str, Any]) -> SRMParams:
    """Gravity and hysteresis off, linear springs: the Euler-Bernoulli beam's assumptions."""
    sections: dict[str, dict[str, Any]] = {
        "mounting": {"gravity": 0.0},
        "hysteresis": {"type": "none"},
        "material": {"stiffness_quadratic": 0.0, "stiffness_cubic": 0.0},
        "sensor": {"angle_noise": 0.0},
    }
    for sec, table in over.items():
        sections.setdefault(sec, {}).update(table)
    return base.replace(**sections)


def _settle(twin: Twin, command: float, seconds: float) -> None:
    for _ in range(int(seconds * twin.params.sensor.rate)):
        twin.step(command)


def pure_moment(base: SRMParams, command: float = 1.5) -> dict[str, float]:
    """Tip angle under a pure moment (gravity, hysteresis off) against M0 L / (E I)."""
    params = linear_params(base)
    twin = Twin(params)
    _settle(twin, command, 10.0)
    truth = twin.truth()
    theory = twin.gamma * command * params.geometry.length / params.bending_stiffness
    return {
        "command_bar": command,
        "tip_angle": truth.x1,
        "theory": theory,
        "relative_error": truth.x1 / theory - 1.0,
        "cc_residual": truth.cc_residual,
    }


def euler_bernoulli_frequency(params: SRMParams) -> float:
    """The first clamped-free bending frequency (Hz) of a uniform Euler-Bernoulli beam."""
    mu, ei, length = params.mass_per_length, params.bending_stiffness, params.geometry.length
    return BETA1_L**2 * math.sqrt(ei / (mu * length**4)) / (2 * math.pi)


def _release(
    params: SRMParams, command: float, hold_s: float, record_s: float
) -> tuple[Twin, np.ndarray]:
    """Hold a small command, release it at once, and record the tip angle every physics step."""
    twin = Twin(params)
    twin.set_command(command)
    for _ in range(int(hold_s / params.simulation.timestep)):
        twin.physics_step()
    twin.set_command(0.0)
    twin.data.act[:] = 0.0  # release at once, not through the regulator lag
    x = np.empty(int(record_s / params.simulation.timestep))
    for i in range(x.size):
        twin.physics_step()
        x[i] = twin.reduction.tip_angle(twin.data.qpos)
    return twin, x


def first_frequency(
    base: SRMParams,
    n_links: int,
    *,
    hysteresis: bool = False,
    timestep: float = FREQ_TIMESTEP,
) -> float:
    """First bending frequency (Hz) of the free vibration after releasing a small pure moment
    (0.2 bar), nearly undamped; ``hysteresis`` keeps the element of ``base`` on."""
    over: dict[str, dict[str, Any]] = {
        "simulation": {
            "n_links": n_links,
            "timestep": timestep,
            "compensate_numerical_damping": False,
        },
        "material": {"damping": 1e-9},
    }
    if hysteresis:
        over["hysteresis"] = {"type": base.hysteresis.type}
    _, x = _release(linear_params(base, **over), 0.2, 1.0, 0.6)
    x = x - np.mean(x)
    crossings = np.flatnonzero(np.diff(np.sign(x)) > 0)
    # Interpolate the upward zero crossings; the mean period over them is the first mode's.
    t = crossings - x[crossings] / (x[crossings + 1] - x[crossings])
    return float(1.0 / (np.mean(np.diff(t)) * timestep))


def own_timestep_frequency(base: SRMParams) -> float:
    """First bending frequency (Hz) at the twin's own timestep, undamped but for the discrete
    integrator's h k: that damping is not negligible here, so the rest angle comes from the tail
    of a 2 s record and the period from the first five cycles, where the swing is large."""
    params = linear_params(
        base, simulation={"compensate_numerical_damping": False}, material={"damping": 1e-9}
    )
    _, x = _release(params, 0.2, 1.0, 2.0)
    x = x - np.mean(x[-x.size // 4 :])
    crossings = np.flatnonzero(np.diff(np.sign(x)) > 0)[:6]
    t = crossings - x[crossings] / (x[crossings + 1] - x[crossings])
    return float(1.0 / (np.mean(np.diff(t)) * params.simulation.timestep))


def frequencies(base: SRMParams, links: tuple[int, ...]) -> dict[str, Any]:
    """First mode against Euler-Bernoulli over ``links``, hysteresis off, and at N = 20 with it."""
    theory = euler_bernoulli_frequency(base)
    off = {n: first_frequency(base, n) for n in links}
    on = first_frequency(base, base.simulation.n_links, hysteresis=True)
    # At the twin's own (coarser) timestep the discrete integrator shortens the period a little:
    # the figure a run at the default timestep sees, beside the converged one above.
    own_h = base.simulation.timestep
    own = own_timestep_frequency(base)
    return {
        "euler_bernoulli_hz": theory,
        "n_links": list(links),
        "hz": [off[n] for n in links],
        "relative_error": [off[n] / theory - 1.0 for n in links],
        "twin_timestep": {"timestep": own_h, "hz": own, "relative_error": own / theory - 1.0},
        "hysteresis_on": {
            "n_links": base.simulation.n_links,
            "hz": on,
            "relative_error": on / theory - 1.0,
        },
    }


def gravity_sag(base: SRMParams) -> dict[str, float]:
    """Tip angle under its own weight (hysteresis off, linear springs) against wL^3/(6EI)."""
    params = linear_params(base, mounting={"gravity": base.mounting.gravity})
    twin = Twin(params)
    _settle(twin, 0.0, 10.0)
    w = params.mass_per_length * params.mounting.gravity
    theory = -w * params.geometry.length**3 / (6 * params.bending_stiffness)
    x1 = twin.truth().x1
    return {"tip_angle": x1, "theory": theory, "relative_error": x1 / theory - 1.0}


def triangular_cycle(
    twin: Twin, period: float, cycles: int = 2
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Quasi-static triangle 0 -> +2 -> -2 -> ... bar; returns tau, x1, the element's cumulative
    work, and the samples per cycle."""
    rate = twin.params.sensor.rate
    n = int(period * rate)
    t = np.arange(cycles * n) / rate
    phase = (t / period) % 1.0
    command = LOOP_AMPLITUDE * np.where(
        phase < 0.25, 4 * phase, np.where(phase < 0.75, 2 - 4 * phase, 4 * phase - 4)
    )
    taus, xs, work = [], [], []
    w = 0.0
    q_prev = twin.truth().qpos
    for a in command:
        twin.step(float(a))
        tr = twin.truth()
        w += float(twin.hysteresis_restoring() @ (tr.qpos - q_prev))  # work done on the element
        q_prev = tr.qpos
        taus.append(tr.tau)
        xs.append(tr.x1)
        work.append(w)
    return np.asarray(taus), np.asarray(xs), np.asarray(work), n


def loop_area(tau: np.ndarray, x1: np.ndarray) -> float:
    """Signed area of a closed (tau, x1) loop (shoelace), counter-clockwise positive."""
    return 0.5 * float(np.sum(x1 * np.roll(tau, -1) - np.roll(x1, -1) * tau))


def hysteresis_loops(base: SRMParams, periods: tuple[float, ...]) -> dict[str, Any]:
    """Second-cycle (past the virgin curve) loop area, tip range and dissipated energy of slow
    triangular +-2 bar cycles at each period."""
    out: dict[str, Any] = {}
    for period in periods:
        twin = Twin(base.replace(sensor={"angle_noise": 0.0}))
        tau, x1, work, n = triangular_cycle(twin, period)
        last = slice(n, 2 * n)
        out[f"{period:g}"] = {
            "period_s": period,
            # tau lags x1: the loop runs clockwise in (x1, tau), so the area is the negated sum
            "area": -loop_area(tau[last], x1[last]),
            "tip_min": float(x1[last].min()),
            "tip_max": float(x1[last].max()),
            "dissipated": float(work[last][-1] - work[last][0]),
        }
    return out


def decay_damping_ratio(params: SRMParams) -> dict[str, float]:
    """Damping ratio of the first mode from the log decrement of a free decay's peaks, at the
    twin's own timestep (its integrator damping compensated as it runs), hysteresis off so that
    only the viscous D decays it."""
    params = params.replace(hysteresis={"type": "none"}, sensor={"angle_noise": 0.0})
    _, x = _release(params, 0.2, 3.0, 2.0)
    x = x - np.mean(x[-x.size // 4 :])
    h = params.simulation.timestep
    peaks = np.flatnonzero((x[1:-1] > x[:-2]) & (x[1:-1] >= x[2:]) & (x[1:-1] > 0)) + 1
    peaks = peaks[x[peaks] > 1e-3 * x[peaks[0]]]  # above the rest estimate's own error
    slope, _ = np.polyfit(peaks * h, np.log(x[peaks]), 1)
    sigma = -float(slope)
    wd = 2 * math.pi / (float(np.mean(np.diff(peaks))) * h)
    return {"damping": params.material.damping, "damping_ratio": sigma / math.hypot(wd, sigma)}


def settled_z_spread(params: SRMParams, holds: int, seed: int) -> float:
    """Standard deviation (N m) of the Bouc-Wen z at the end of ``holds`` random pressure steps
    (uniform in +-2 bar, STEP_HOLD_S each): how much hysteretic memory survives the steps."""
    twin = Twin(params.replace(sensor={"angle_noise": 0.0}), seed=seed)
    commands = np.random.default_rng(seed).uniform(-LOOP_AMPLITUDE, LOOP_AMPLITUDE, holds)
    z = []
    for a in commands:
        _settle(twin, float(a), STEP_HOLD_S)
        z.append(twin.truth().z_true)
    return float(np.std(z))


def damping(base: SRMParams, *, quick: bool, seed: int) -> dict[str, Any]:
    """Damping ratio and the settled z spread at the default D and at the paper's D."""
    out: dict[str, Any] = {}
    for name, d in (("default", base.material.damping), ("paper", PAPER_DAMPING)):
        params = base.replace(material={"damping": d})
        entry = decay_damping_ratio(params)
        entry["settled_z_std"] = settled_z_spread(params, STEP_HOLDS[quick], seed)
        out[name] = entry
    return out


def speed(base: SRMParams, *, quick: bool, seed: int) -> dict[str, Any]:
    """Simulated seconds per wall second, native plugin and Python element, a random command
    every sample (machine- and load-dependent; ``srm bench`` gives ratios)."""
    seconds = SPEED_SECONDS[quick]
    out: dict[str, Any] = {"machine_dependent": True, "simulated_s": seconds}
    for name, native in (("native", None), ("python", False)):
        twin = Twin(base, seed=seed, native=native)
        n = int(seconds * base.sensor.rate)
        commands = np.random.default_rng(seed).uniform(-LOOP_AMPLITUDE, LOOP_AMPLITUDE, n)
        t0 = time.perf_counter()
        for a in commands:
            twin.step(float(a))
        out[name] = {"loaded_native": twin.native, "ratio": seconds / (time.perf_counter() - t0)}
    return out


def measure(
    base: SRMParams, *, quick: bool = False, seed: int = 0, with_speed: bool = True
) -> dict[str, Any]:
    """Every figure of the README's "The twin, measured", with stage headers on stdout."""
    facts: dict[str, Any] = {"quick": quick, "seed": seed, "params_digest": base.digest()}
    links = LINKS_QUICK if quick else LINKS_FULL
    periods = (20.0,) if quick else (20.0, 40.0)
    jobs: list[tuple[str, str, Callable[[], Any]]] = [
        ("pure_moment", "pure bending moment against M0 L/(E I)", lambda: pure_moment(base)),
        (
            "first_mode",
            f"first bending frequency against Euler-Bernoulli, N = {links}, hysteresis off/on",
            lambda: frequencies(base, links),
        ),
        ("gravity_sag", "gravity sag against wL^3/(6EI)", lambda: gravity_sag(base)),
        (
            "loops",
            f"slow triangular +-2 bar cycles, periods {periods} s",
            lambda: hysteresis_loops(base, periods),
        ),
        (
            "damping",
            f"damping ratio and settled z at D = {base.material.damping:g} and {PAPER_DAMPING:g}",
            lambda: damping(base, quick=quick, seed=seed),
        ),
    ]
    if with_speed:
        jobs.append(
            (
                "speed",
                "speed, native plugin and Python element",
                lambda: speed(base, quick=quick, seed=seed),
            )
        )
    for i, (key, title, fn) in enumerate(jobs, 1):
        with stage(f"facts {i}/{len(jobs)}: {title}"):
            facts[key] = fn()
    return facts


def _pct(x: float) -> str:
    return f"{x * 100:+.2f}%"


def bullets(facts: dict[str, Any]) -> list[str]:
    """The markdown bullets (unwrapped), in the README's order. The figures are printed to the
    digits that are reproducible: the CC residual is round-off, printed as a bound."""
    pm, fm, gs = facts["pure_moment"], facts["first_mode"], facts["gravity_sag"]
    residual = "below 1e-12" if pm["cc_residual"] < 1e-12 else f"{pm['cc_residual']:.1e}"
    out = [
        f"- Pure bending moment (gravity and hysteresis off, {pm['command_bar']:g} bar): tip angle "
        f"{pm['tip_angle']:.6f} rad against M0 L / (E I) = {pm['theory']:.6f} rad "
        f"({pm['relative_error'] * 100:+.4f}%), CC residual {residual} rad.",
    ]
    n_links, own = fm["n_links"], fm["twin_timestep"]
    i20 = n_links.index(20) if 20 in n_links else 0
    conv = ", ".join(_pct(e) for e in fm["relative_error"])
    names = ", ".join(str(n) for n in n_links)
    out.append(
        f"- First bending frequency (hysteresis off, {FREQ_TIMESTEP * 1e3:g} ms steps) "
        f"{fm['hz'][i20]:.3f} Hz against "
        f"Euler-Bernoulli's {fm['euler_bernoulli_hz']:.3f} Hz ({_pct(fm['relative_error'][i20])}); "
        f"N = {names} give {conv}: second-order convergence to a limit that carries the "
        "sections' rotary inertia, which Euler-Bernoulli neglects. At the twin's own "
        f"{own['timestep'] * 1e3:g} ms step the discrete integrator shifts it to "
        f"{own['hz']:.3f} Hz ({_pct(own['relative_error'])})."
    )
    on = fm["hysteresis_on"]
    out.append(
        f"- With the hysteresis element on (small amplitude, 0.2 bar released) the first mode "
        f"rings at {on['hz']:.3f} Hz ({_pct(on['relative_error'])} against Euler-Bernoulli): "
        "the element adds stiffness at small amplitude (a known issue, to be fixed in the twin)."
    )
    out.append(
        f"- Gravity sag {gs['tip_angle']:.4f} rad against cantilever theory wL^3/(6EI) = "
        f"{gs['theory']:.4f} rad ({gs['relative_error'] * 100:+.1f}%)."
    )
    loops = facts["loops"]
    first = next(iter(loops.values()))
    areas = " and ".join(
        f"{v['area']:.3e} N m rad at a {v['period_s']:g} s period" for v in loops.values()
    )
    rate = ""
    if len(loops) > 1:
        a = [v["area"] for v in loops.values()]
        rate = f" (rate independent to {abs(a[0] / a[-1] - 1) * 100:.1f}%)"
    out.append(
        f"- Slow triangular +-2 bar cycle (the second, past the virgin curve): loop area {areas}"
        f"{rate}; tip angle {first['tip_min']:+.3f} .. {first['tip_max']:+.3f} rad (gravity and "
        f"the Bouc-Wen asymmetry); the element dissipates {first['dissipated']:.3e} J per cycle."
    )
    dd, dp = facts["damping"]["default"], facts["damping"]["paper"]
    out.append(
        f"- Damping (first-mode log decrement, hysteresis off): the default D = {dd['damping']:g} "
        f"N m s/rad gives a damping ratio of {dd['damping_ratio']:.3f}; the paper's D = "
        f"{dp['damping']:g} N m s/rad gives {dp['damping_ratio']:.3f}, and its ringing after each "
        "pressure step wipes much of the Bouc-Wen memory: the standard deviation of z at the end "
        f"of {STEP_HOLDS[bool(facts['quick'])]} settled random steps is {dp['settled_z_std']:.2e} "
        f"N m, against {dd['settled_z_std']:.2e} N m at the default D."
    )
    if "speed" in facts:
        sp = facts["speed"]
        out.append(
            f"{SPEED_PREFIX}, not checked against the README): {sp['native']['ratio']:.0f} "
            f"simulated seconds per wall second with the native plugin, "
            f"{sp['python']['ratio']:.0f} with the Python element (one thread, a command every "
            "40 ms sample, other jobs may share the cores; see `srm bench` for ratios)."
        )
    return out


def wrap(bullet: str) -> str:
    """One bullet wrapped at the README's 100 columns, continuation lines indented two spaces."""
    return textwrap.fill(
        bullet, width=100, subsequent_indent="  ", break_long_words=False, break_on_hyphens=False
    )


def markdown(facts: dict[str, Any]) -> str:
    """DIR/facts.md: the bullets, what the README holds between the markers."""
    return "\n".join(wrap(b) for b in bullets(facts)) + "\n"


def split_bullets(text: str) -> list[str]:
    """The bullets of a markdown list, each unwrapped to one line (for comparing text blocks)."""
    out: list[str] = []
    for line in text.splitlines():
        if line.startswith("- "):
            out.append(line)
        elif line.startswith("  ") and out:
            out[-1] += " " + line.strip()
    return out


def readme_block(readme: str) -> str:
    """The text between the README's facts markers."""
    start, end = readme.index(BEGIN) + len(BEGIN), readme.index(END)
    return readme[start:end].strip("\n") + "\n"


def configure(parser: argparse.ArgumentParser) -> None:
    add_common(parser)
    parser.add_argument(
        "--no-speed", action="store_true", help="skip the (machine-dependent) speed measurement"
    )


def run(args: argparse.Namespace) -> int:
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    before = snapshot(out_dir)
    t0 = time.perf_counter()
    facts = measure(
        load_common_params(args), quick=args.quick, seed=args.seed, with_speed=not args.no_speed
    )
    facts["wall_s"] = time.perf_counter() - t0
    text = markdown(facts)
    atomic_write(out_dir / FACTS_MD, lambda tmp: Path(tmp).write_text(text))
    atomic_write_json(out_dir / FACTS_JSON, facts)
    fm = facts["first_mode"]
    summary(
        "facts",
        out_dir,
        before,
        elapsed=facts["wall_s"],
        headlines=[
            f"first mode {_pct(fm['relative_error'][fm['n_links'].index(20)])} against "
            f"Euler-Bernoulli (hysteresis on: {_pct(fm['hysteresis_on']['relative_error'])})",
            f"paste {out_dir / FACTS_MD} into README.md between {BEGIN} and {END}",
        ],
    )
    return 0
