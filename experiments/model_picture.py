"""Render ``models/srm.png``: the scene of ``models/`` with the rod bent by a held pressure.

``python -m srm.experiments.model_picture [--out PATH] [--scene PATH] [--pressure BAR]`` loads
``scene.xml`` (which includes ``srm.xml``, so the native ``srm.hysteresis`` plugin must be
registered: the ``mujoco.plugins`` entry point does it on ``import mujoco``), holds group 0 at
``--pressure`` bar until the rod has settled, and renders one frame offscreen with
``mujoco.Renderer``. Headless machines need an offscreen GL: ``MUJOCO_GL=egl`` (the default ``main``
sets when nothing is set, before mujoco is imported) or ``MUJOCO_GL=osmesa``.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np

WIDTH, HEIGHT = 640, 480  # px: MuJoCo's default offscreen framebuffer
PRESSURE = 2.0  # bar on group 0 (the paper's command limit): about 0.85 rad up against gravity
SETTLE = 3.0  # s held before the frame (the first mode's ringing has died out by then)


def render_picture(
    scene: str | Path | None = None,
    *,
    pressure: float = PRESSURE,
    settle: float = SETTLE,
    width: int = WIDTH,
    height: int = HEIGHT,
) -> np.ndarray:
    """The frame (height, width, 3) uint8 of ``scene`` (default models/scene.xml), rod settled
    under ``pressure`` bar on group 0."""
    import mujoco
    from srm.twin import plugin
    from srm.twin.params import MODELS_DIR

    plugin.load()  # the entry point has done it already where the plugin is installed
    model = mujoco.MjModel.from_xml_path(
        str(scene if scene is not None else MODELS_DIR / "scene.xml")
    )
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    data.ctrl[:] = 0.0
    data.ctrl[0] = pressure
    for _ in range(round(settle / model.opt.timestep)):
        mujoco.mj_step(model, data)

    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    camera.lookat[:] = [0.05, 0.0, 0.16]  # m: the middle of the bent rod
    camera.distance = 0.2
    camera.azimuth = 110.0  # deg: from the side of the bending plane, a little behind the clamp
    camera.elevation = -30.0  # deg: from above, so that the floor fills the background
    option = mujoco.MjvOption()
    option.sitegroup[:] = 0  # hide the tip sensor's site
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
    model.vis.global_.offheight = max(model.vis.global_.offheight, height)
    with mujoco.Renderer(model, height=height, width=width) as renderer:
        renderer.update_scene(data, camera=camera, scene_option=option)
        return renderer.render().copy()


def write_picture(out: str | Path | None = None, **kwargs) -> Path:
    """Render (``render_picture``) and write the PNG (default models/srm.png)."""
    import matplotlib.image
    from srm.twin.params import MODELS_DIR

    path = Path(out) if out is not None else MODELS_DIR / "srm.png"
    matplotlib.image.imsave(path, render_picture(**kwargs))
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=None, help="PNG to write (default models/srm.png)")
    parser.add_argument("--scene", default=None, help="scene MJCF (default models/scene.xml)")
    parser.add_argument("--pressure", type=float, default=PRESSURE, help="group 0 pressure, bar")
    args = parser.parse_args(argv)
    # Before anything imports mujoco: a headless offscreen GL (MUJOCO_GL=osmesa where EGL fails).
    os.environ.setdefault("MUJOCO_GL", "egl")
    path = write_picture(args.out, scene=args.scene, pressure=args.pressure)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
