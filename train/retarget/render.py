"""Side-by-side render of a retarget: the source skeleton (scaled, orange) next to the G1, offscreen, to PNG frames
and a contact sheet.

It reuses the sim's helpers: :func:`~g1stack.sim.render.choose_gl_backend` (``$MUJOCO_GL``),
:class:`~g1stack.sim.render.RenderCamera`, :func:`~g1stack.sim.replay.sample_frames` (subsampling to ``fps_out``) and
:func:`~g1stack.sim.replay.write_contact_sheet` (the labelled grid); the skeleton is drawn as capsules added to the
robot's MuJoCo scene (``mjv_connector``), shifted sideways by ``offset_m``. Output folder layout::

    OUT/frames/frame_0000.png …   one per output frame
    OUT/contact_sheet.png         up to 8 frames, labelled with their time

Call ``choose_gl_backend()`` before anything imports mujoco (the CLI does) for headless machines.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from g1stack.sim.render import RenderCamera, choose_gl_backend

SKELETON_RGBA = (1.0, 0.55, 0.1, 1.0)
"""Colour of the source skeleton (orange)."""
BONE_RADIUS_M = 0.015
JOINT_RADIUS_M = 0.025
DEFAULT_OFFSET_M = (0.0, 1.0, 0.0)
"""Where the skeleton is drawn relative to its place in the world: 1 m to the robot's left (world +y)."""


def render_side_by_side(
    qpos: np.ndarray,
    skeleton: np.ndarray,
    out_dir: str | os.PathLike[str],
    *,
    fps: float,
    bones: Sequence[tuple[int, int]] = (),
    fps_out: float = 10.0,
    width: int = 480,
    height: int = 360,
    offset_m: tuple[float, float, float] = DEFAULT_OFFSET_M,
    model: Any = None,
) -> dict[str, Any]:
    """Render the G1 at ``qpos`` (T, nq) beside ``skeleton`` (T, J, 3) world joint positions, m (the scaled source).

    ``bones``: joint index pairs drawn as capsules (e.g. a BVH skeleton's child → parent); joints are always drawn
    as spheres. The camera looks from the front-left and follows the midpoint of robot and skeleton. Returns a
    JSON-ready dict (frames, frames_dir, contact_sheet, notes). Raises RenderError without an OpenGL context.
    """
    choose_gl_backend()
    from g1stack.sim.errors import RenderError
    from g1stack.sim.render import _gl_hint, _import_mujoco
    from g1stack.sim.replay import sample_frames, write_contact_sheet

    mujoco = _import_mujoco()
    from g1stack.sim.png import write_png

    if model is None:
        from g1stack.sim.g1_model import build_g1_model

        model = build_g1_model()
    q = np.asarray(qpos, dtype=np.float64)
    sk = np.asarray(skeleton, dtype=np.float64) + np.asarray(offset_m)
    if q.ndim != 2 or q.shape[1] != model.nq or sk.ndim != 3 or sk.shape[0] != q.shape[0]:
        raise ValueError(f"qpos {q.shape} and skeleton {sk.shape} must be (T, nq={model.nq}) and (T, J, 3), same T")
    times = np.arange(q.shape[0]) / fps
    indices, frame_times = sample_frames(q.shape[0], fps_out, times)
    out = Path(out_dir)
    frames_dir = out / "frames"
    frames_dir.mkdir(parents=True, exist_ok=True)
    for stale in frames_dir.glob("frame_*.png"):
        stale.unlink()
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
    model.vis.global_.offheight = max(model.vis.global_.offheight, height)
    data = mujoco.MjData(model)
    camera = RenderCamera(distance=3.2, azimuth=-160.0, elevation=-12.0).to_mjv()
    sheet_at = set(np.unique(np.linspace(0, indices.size - 1, min(8, indices.size)).round().astype(int)).tolist())
    sheet: list[tuple[float, np.ndarray]] = []
    try:
        renderer = mujoco.Renderer(model, height=height, width=width)
    except Exception as exc:  # the GL backends raise a variety of types
        raise RenderError(f"cannot create an offscreen OpenGL context ({exc}). {_gl_hint()}") from exc
    try:
        for k, i in enumerate(indices):
            data.qpos[:] = q[i]
            mujoco.mj_kinematics(model, data)
            mid = 0.5 * (q[i, :3] + sk[i].mean(axis=0))
            camera.lookat[:] = (mid[0], mid[1], 0.6)
            renderer.update_scene(data, camera=camera)
            _add_skeleton(mujoco, renderer.scene, sk[i], bones)
            rgb = renderer.render()
            write_png(frames_dir / f"frame_{k:04d}.png", rgb)
            if k in sheet_at:
                sheet.append((float(frame_times[k]), rgb.copy()))
    finally:
        renderer.close()
    notes: list[str] = []
    contact = write_contact_sheet(sheet, out / "contact_sheet.png", notes)
    return {"frames": int(indices.size), "frames_dir": str(frames_dir), "contact_sheet": str(contact), "notes": notes}


def _add_skeleton(mujoco: Any, scene: Any, joints: np.ndarray, bones: Sequence[tuple[int, int]]) -> None:
    """Append spheres at ``joints`` (J, 3) and capsules along ``bones`` to ``scene`` (as many as fit)."""
    eye = np.eye(3).reshape(-1)
    rgba = np.asarray(SKELETON_RGBA, dtype=np.float32)

    def new_geom() -> Any:
        if scene.ngeom >= scene.maxgeom:
            return None
        g = scene.geoms[scene.ngeom]
        scene.ngeom += 1
        return g

    for p in joints:
        g = new_geom()
        if g is None:
            return
        mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_SPHERE, np.full(3, JOINT_RADIUS_M), p, eye, rgba)
    for a, b in bones:
        if np.linalg.norm(joints[a] - joints[b]) < 1e-6:
            continue  # zero-length bones (CMU's LHipJoint, lowerback) draw nothing
        g = new_geom()
        if g is None:
            return
        mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_CAPSULE, np.zeros(3), np.zeros(3), eye, rgba)
        mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_CAPSULE, BONE_RADIUS_M, joints[a], joints[b])
