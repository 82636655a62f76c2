"""One env's episode kept during :func:`~g1stack.train.eval.metrics.evaluate`, saved or rendered for a replay.

Rendering (opt-in, ``g1stack eval --render``): an :class:`EpisodeRecorder` handed to :func:`evaluate` keeps one
env's episode (robot and reference pose per row) and :meth:`EpisodeRecorder.render` replays it with
:func:`g1stack.sim.replay.render_trajectory` (frames, contact sheet, GIF; the reference as a translucent ghost);
``evaluate_onnx(render_dir=…)`` renders env 0's episode and ``sim2sim_eval(render=True)`` the sim2sim run
(``<report_dir>/render``). A rendering failure (no OpenGL) never loses the report: ``report["render"]`` then holds
``{"error": …}``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from g1stack.train.eval.errors import EvalError

if TYPE_CHECKING:
    from g1stack.contract.robot_spec import RobotSpec
    from g1stack.train.env.tracking_env import TrackingEnv


class EpisodeRecorder:
    """Keeps env ``env_id``'s first episode during :func:`evaluate`: the robot's and the reference's pelvis pose
    and joint angles at every row the env still shows that episode.

    Rows: the reset state (row 0), then one per policy step until the episode ends. The step that ends it is not
    recorded: the env has already auto-reset that env's state to the next episode. Buffers are allocated once, in
    :meth:`begin` (``max_steps + 1`` rows); per step only one env's row is copied.
    """

    def __init__(self, env_id: int = 0) -> None:
        if isinstance(env_id, bool) or not isinstance(env_id, int) or env_id < 0:
            raise EvalError(f"EpisodeRecorder env_id must be an integer >= 0, got {env_id!r}")
        self.env_id = env_id
        self.count = 0
        """Rows recorded."""
        self.control_dt = math.nan
        """Time between rows, s (the env's policy period)."""
        self.joint_names: tuple[str, ...] = ()
        self.clip = ""
        self._arrays: dict[str, np.ndarray] = {}
        self.on_row: Callable[[dict[str, np.ndarray]], None] | None = None
        """Called with each row as it is recorded (``g1stack eval --view`` draws it live): ``{t, robot_root_pos,
        …}``, the keys of :meth:`arrays`, one row each (copies)."""

    def begin(self, env: TrackingEnv, max_steps: int) -> None:
        """Allocate ``max_steps + 1`` rows and record row 0 (call right after ``env.reset``)."""
        if self.env_id >= env.num_envs:
            raise EvalError(f"EpisodeRecorder env_id {self.env_id} is out of range for {env.num_envs} envs")
        j, rows = env.robot.num_joints, max_steps + 1
        self._arrays = {
            f"{who}_{part}": np.zeros((rows, width))
            for who in ("robot", "reference")
            for part, width in (("root_pos", 3), ("root_quat", 4), ("joint_pos", j))
        }
        self.count = 0
        self.control_dt = float(env.cfg.control_dt)
        self.joint_names = tuple(env.robot.joint_names)
        self.clip = env.reference.clips[int(env.clip_ids[self.env_id])].name
        self._record(env)

    def after_step(self, env: TrackingEnv, running: np.ndarray, done: np.ndarray) -> None:
        """Record this step's row while the env still runs its first episode (``running``, ``done``: (N,) bool,
        ``running`` as it was before this step)."""
        e = self.env_id
        if running[e] and not done[e]:
            self._record(env)

    def _record(self, env: TrackingEnv) -> None:
        e, k = self.env_id, self.count
        if k >= next(iter(self._arrays.values())).shape[0]:
            return  # cannot happen within evaluate's step budget; never overrun the buffers
        for who, state in (("robot", env.robot_state_now), ("reference", env.reference_now)):
            self._arrays[f"{who}_root_pos"][k] = state.root_pos[e]
            self._arrays[f"{who}_root_quat"][k] = state.root_quat[e]
            self._arrays[f"{who}_joint_pos"][k] = state.joint_pos[e]
        self.count = k + 1
        if self.on_row is not None:
            row = {name: array[k].copy() for name, array in self._arrays.items()}
            self.on_row({"t": np.float64(k * self.control_dt), **row})

    def arrays(self) -> dict[str, np.ndarray]:
        """The recorded rows: ``{robot,reference}_{root_pos (T, 3) m, root_quat (T, 4) wxyz, joint_pos (T, J) rad}``
        (robot joint order, :attr:`joint_names`) and ``t`` (T,), s since the reset."""
        out = {k: v[: self.count].copy() for k, v in self._arrays.items()}
        out["t"] = np.arange(self.count) * self.control_dt
        return out

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write :meth:`arrays` with ``joint_names``, ``clip`` and ``control_dt`` to ``path`` (an ``episode.npz``
        that ``g1stack log view`` replays); atomic (a temp file, then a rename)."""
        if self.count == 0:
            raise EvalError("the recorder holds no rows: run evaluate(..., recorder=...) first")
        path = Path(path)
        tmp = path.with_name(f".{path.name}.tmp.npz")
        np.savez_compressed(
            tmp, **self.arrays(), joint_names=np.array(self.joint_names), clip=np.array(self.clip),
            control_dt=np.float64(self.control_dt),
        )  # fmt: skip
        tmp.replace(path)
        return path

    def render(
        self, out_dir: str | os.PathLike[str], *, robot: RobotSpec | None = None, **kwargs: Any
    ) -> dict[str, Any]:
        """Replay the episode into ``out_dir`` with :func:`g1stack.sim.replay.render_trajectory` (its keyword
        arguments pass through), the reference as a translucent ghost; returns its dict plus ``clip``, ``env``."""
        from g1stack.sim.g1_model import build_g1_model
        from g1stack.sim.replay import qpos_from_parts, render_trajectory

        if self.count == 0:
            raise EvalError("the recorder holds no rows: run evaluate(..., recorder=...) first")
        a = self.arrays()
        model = kwargs.pop("model", None)
        if model is None:
            model = build_g1_model(robot)

        def qpos(who: str) -> np.ndarray:
            parts = (a[f"{who}_root_pos"], a[f"{who}_root_quat"], a[f"{who}_joint_pos"])
            return qpos_from_parts(model, *parts, self.joint_names)

        result = render_trajectory(
            qpos("robot"), out_dir, times_s=a["t"], reference_qpos=qpos("reference"), model=model, **kwargs
        )
        return {**result, "clip": self.clip, "env": self.env_id}


def render_or_error(render: Callable[[], dict[str, Any]]) -> dict[str, Any]:
    """``render()``, or ``{"error": message}`` when it fails: a replay must never lose an evaluation's report."""
    from g1stack.sim.errors import RenderError

    try:
        return render()
    except (RenderError, ValueError, OSError) as exc:
        return {"error": f"{type(exc).__name__}: {exc}"}
