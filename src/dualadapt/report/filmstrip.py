"""A filmstrip of a run on the MuJoCo plant: MuJoCo's offscreen rendering of the arm at a few
times of one controller's run, side by side (:func:`write_filmstrip`).

Offscreen rendering needs an OpenGL context without a screen: EGL (Debian's ``libegl1``) or OSMesa
(``libosmesa6``), chosen by ``MUJOCO_GL`` (the package sets ``egl`` where no display and no choice
is given).  Where neither works, :class:`RenderingUnavailable` says why, and the report says so.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

from ..mujoco.model import _mujoco, build_mujoco

__all__ = ["write_filmstrip", "RenderingUnavailable"]


class RenderingUnavailable(RuntimeError):
    """MuJoCo cannot render offscreen here (no EGL or OSMesa OpenGL context)."""


def _camera(mj, model, top_view: bool):
    cam = mj.MjvCamera()
    cam.type = mj.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = model.stat.center
    cam.distance = 1.9 * model.stat.extent if top_view else 1.3 * model.stat.extent
    cam.azimuth, cam.elevation = (90.0, -90.0) if top_view else (135.0, -20.0)
    return cam


def render_frames(scenario, result, times, size=(320, 320)) -> list[np.ndarray]:
    """MuJoCo's pictures of the plant at the states of ``result`` nearest to ``times``."""
    from ..models.two_link import TwoLinkArm

    mj = _mujoco()
    backend = getattr(getattr(mj, "GLContext", None), "__module__", "")
    if backend.endswith("glfw") and sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
        # (GLFW needs a screen, and a second try after its failure can abort the process)
        raise RenderingUnavailable("MuJoCo was loaded with its GLFW backend and there is no screen; set "
                                   "MUJOCO_GL=egl (or osmesa) before MuJoCo is first imported")
    system = build_mujoco(scenario.plant, scenario.dt)
    m = system.model
    d = system.new_data()
    try:
        renderer = mj.Renderer(m, size[0], size[1])
    except Exception as exc:  # (no GL context: the backend's own words)
        raise RenderingUnavailable(f"MuJoCo cannot render offscreen here ({type(exc).__name__}: {exc}); install "
                                   f"an EGL or OSMesa OpenGL library (Debian: libegl1 or libosmesa6)") from None
    m.vis.headlight.ambient[:] = 0.45  # (a URDF brings no lights of its own)
    m.vis.headlight.diffuse[:] = 0.6
    cam = _camera(mj, m, isinstance(scenario.plant.model, TwoLinkArm))
    frames = []
    try:
        for t in times:
            k = int(np.argmin(np.abs(result.t - t)))
            d.qpos[:] = result.q[k]
            mj.mj_forward(m, d)
            renderer.update_scene(d, camera=cam)
            frames.append(renderer.render().copy())
    finally:
        renderer.close()
    return frames


def write_filmstrip(path, scenario, result, frames: int = 6) -> Path:
    """A PNG at ``path``: ``frames`` pictures of the arm from ``t = 0`` to the run's end under the
    controller of ``result``, each titled with its time.  Raises :class:`RenderingUnavailable`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    times = np.linspace(0.0, float(result.t[-1]), frames)
    pictures = render_frames(scenario, result, times)
    fig, axes = plt.subplots(1, frames, figsize=(1.9 * frames, 2.2))
    for ax, t, img in zip(np.atleast_1d(axes), times, pictures):
        ax.imshow(img)
        ax.set_title(f"t = {t:.3g} s", fontsize=9)
        ax.set_axis_off()
    fig.suptitle(f"{result.controller_name} on {scenario.name}: MuJoCo's picture of the plant", fontsize=10)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
