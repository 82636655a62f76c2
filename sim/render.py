"""Offscreen rendering of the G1 to RGB arrays and PNG files, without a display.

MuJoCo picks its OpenGL backend from ``$MUJOCO_GL`` once, when ``mujoco`` is first imported. Call
:func:`choose_gl_backend` before anything imports mujoco (the ``g1stack robot render`` handler does): it keeps
an existing ``$MUJOCO_GL``, else picks ``egl`` (GPU or Mesa's software EGL) when libEGL is installed, else
``osmesa`` when libOSMesa is, else leaves MuJoCo's default (GLFW, which needs a display).

This module imports mujoco only inside its functions, for the reason above.
"""

from __future__ import annotations

import ctypes.util
import os
import platform
import sys
import types
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from g1stack.sim.errors import RenderError
from g1stack.sim.png import write_png

if TYPE_CHECKING:
    import mujoco

    from g1stack.contract.robot_spec import RobotSpec

_HEADLESS_BACKENDS = (("egl", "EGL"), ("osmesa", "OSMesa"))  # MUJOCO_GL value, library name, in preference order


def choose_gl_backend() -> str:
    """Set ``$MUJOCO_GL`` for offscreen rendering unless already set; returns the value in effect ("" = default).

    Has no effect once mujoco has been imported (the choice is made at import time).
    """
    current = os.environ.get("MUJOCO_GL", "")
    if current or "mujoco" in sys.modules or platform.system() != "Linux":
        return current
    for value, library in _HEADLESS_BACKENDS:
        if ctypes.util.find_library(library):
            os.environ["MUJOCO_GL"] = value
            return value
    return ""


def _gl_hint() -> str:
    backend = os.environ.get("MUJOCO_GL") or "unset (GLFW, needs a display)"
    return (
        f"MUJOCO_GL is {backend}. Without a display, install libegl1 (MUJOCO_GL=egl) or libosmesa6 "
        "(MUJOCO_GL=osmesa), and set MUJOCO_GL before Python imports mujoco."
    )


def _import_mujoco() -> types.ModuleType:
    """``import mujoco``, turning a broken OpenGL backend (it fails at import) into a RenderError."""
    try:
        import mujoco
    except Exception as exc:  # PyOpenGL fails with AttributeError/ImportError when the library is missing
        raise RenderError(f"mujoco cannot load its OpenGL backend ({type(exc).__name__}: {exc}). {_gl_hint()}") from exc
    return mujoco


@dataclass(frozen=True)
class RenderCamera:
    """A free camera orbiting a point (MuJoCo's ``mjCAMERA_FREE``)."""

    lookat: tuple[float, float, float] = (0.0, 0.0, 0.62)
    """Point looked at, m, world frame (about the middle of the standing G1)."""
    distance: float = 2.4
    """Distance from the camera to ``lookat``, m."""
    azimuth: float = -135.0
    """Horizontal viewing direction, deg: −135 looks along −x−y, i.e. from the robot's front-left."""
    elevation: float = -10.0
    """Vertical viewing angle, deg (negative: looking down)."""

    def to_mjv(self) -> mujoco.MjvCamera:
        import mujoco

        camera = mujoco.MjvCamera()
        camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        camera.lookat[:] = self.lookat
        camera.distance = self.distance
        camera.azimuth = self.azimuth
        camera.elevation = self.elevation
        return camera


DEFAULT_CAMERA = RenderCamera()
DEFAULT_SIZE = (640, 480)
"""Default image (width, height), pixels."""


def render_rgb(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    *,
    width: int = DEFAULT_SIZE[0],
    height: int = DEFAULT_SIZE[1],
    camera: RenderCamera = DEFAULT_CAMERA,
) -> np.ndarray:
    """One frame of ``data`` seen from ``camera``. Shape: (height, width, 3), uint8, row 0 at the top.

    Enlarges the model's offscreen framebuffer when the image is larger. Raises RenderError when no
    OpenGL context can be made (no display and no EGL/OSMesa) or rendering fails.
    """
    mujoco = _import_mujoco()
    if width < 1 or height < 1:
        raise ValueError(f"image size must be positive, got {width}×{height}")
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
    model.vis.global_.offheight = max(model.vis.global_.offheight, height)
    try:
        renderer = mujoco.Renderer(model, height=height, width=width)
    except Exception as exc:  # the GL backends raise a variety of types (ImportError, RuntimeError, GLError…)
        raise RenderError(f"cannot create an offscreen OpenGL context ({exc}). {_gl_hint()}") from exc
    try:
        renderer.update_scene(data, camera=camera.to_mjv())
        return renderer.render().copy()
    finally:
        renderer.close()  # frees the GL context now: left to the interpreter's exit, it prints an error


def render_default_pose(
    path: str | os.PathLike[str],
    *,
    robot: RobotSpec | None = None,
    mjcf: str | os.PathLike[str] | None = None,
    width: int = DEFAULT_SIZE[0],
    height: int = DEFAULT_SIZE[1],
    camera: RenderCamera = DEFAULT_CAMERA,
) -> Path:
    """Render the G1 standing in its default pose to the PNG ``path`` (parent folder created); returns the path."""
    choose_gl_backend()
    mujoco = _import_mujoco()
    from g1stack.sim.g1_model import DEFAULT_POSE_KEY, build_g1_model

    model = build_g1_model(robot, mjcf)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(DEFAULT_POSE_KEY).id)
    mujoco.mj_forward(model, data)
    return write_png(path, render_rgb(model, data, width=width, height=height, camera=camera))
