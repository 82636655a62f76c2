"""PolicyRuntime: one loaded, checked, warmed-up policy, run one tick at a time without allocating.

Loading (``PolicyRuntime.load``) refuses to arm on anything that does not fit, before a single command is built:
the file and its metadata (``session``), the contract against the robot (``contract.compat``) and the backend
(``fit``), and the reference motion (``motion_table``, ``graph_reference``). Then every kernel is compiled and the
session warmed up with dummy runs, so the first real tick pays no lazy initialisation.

One tick (``step``), every array preallocated at load::

    RobotState (backend order) → JointMap → ObsInputs (policy order) → ObsBuilder (the contract's term functions,
    the same code training used; N = 1, no noise) → float32 obs → onnxruntime (io_binding into a bound output)
    → finite flags → ActionSpec.decode → backend order (undriven joints: default pose, robot gains) → JointCommand

For history-1 policies made of terms that declare a compiled form deploy can feed (``fast_obs``) the observation,
and the decode, run as one compiled call each (``deploy.kernels``, bit for bit the ObsBuilder's and
ActionSpec.decode's results); other policies use the ObsBuilder. The inputs buffer both paths read is laid out by
``layout``.

The class is one unit on purpose: every buffer it allocates at load is a view the tick reuses, so construction and
the tick read best side by side (about 600 lines, the measured cost of each copy written beside it).
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np
import onnxruntime as ort

from g1stack.contract.compat import collect_mismatches, raise_first
from g1stack.contract.errors import ContractMismatch
from g1stack.contract.gait_clock import GaitClock
from g1stack.contract.joint_map import JointMap
from g1stack.contract.obs_builder import ObsBuilder
from g1stack.contract.obs_terms import ObsInputs
from g1stack.contract.policy_spec import PolicySpec
from g1stack.contract.robot_spec import RobotSpec
from g1stack.contract.torso_kinematics import torso_quat_w_floats
from g1stack.deploy import kernels
from g1stack.deploy.errors import PolicyLoadError
from g1stack.deploy.policy_runtime.fast_obs import FLAG_TORSO_ANCHOR, FastObsProgram, fast_obs_program
from g1stack.deploy.policy_runtime.fit import (
    IMU_INPUTS,
    TORSO_BODIES,
    WAIST_JOINTS,
    anchor_body_of,
    backend_joint_mismatches,
    obs_input_mismatches,
)
from g1stack.deploy.policy_runtime.graph_reference import graph_reference, time_step_dtype
from g1stack.deploy.policy_runtime.layout import InputsLayout, input_layout, tabulated_columns
from g1stack.deploy.policy_runtime.motion_table import (
    MotionReference,
    align_heading,
    build_motion_table,
    load_motion,
)
from g1stack.deploy.policy_runtime.session import (
    MAX_POLICY_BYTES,
    bind_io,
    bound_runner,
    io_type_mismatches,
    open_session,
    read_policy_bytes,
    read_spec,
)
from g1stack.hw_drivers.types import JointCommand, RobotState

DEFAULT_WARMUP_RUNS = 20
"""Dummy inference runs at load: onnxruntime allocates its arena and picks kernels on the first calls."""


class StageTimings:
    """Wall time of each stage of the latest ``step``, s (``time.perf_counter`` differences)."""

    __slots__ = ("decode_s", "inference_s", "obs_s")

    def __init__(self) -> None:
        self.obs_s = 0.0
        """State → observation: input mapping and the ObsBuilder, s."""
        self.inference_s = 0.0
        """onnxruntime, s."""
        self.decode_s = 0.0
        """Finite flags, ActionSpec.decode and the mapping to backend order, s."""

    @property
    def total_s(self) -> float:
        return self.obs_s + self.inference_s + self.decode_s

    def as_dict(self) -> dict[str, float]:
        return {"obs_s": self.obs_s, "inference_s": self.inference_s, "decode_s": self.decode_s}


class PolicyRuntime:
    """One loaded, checked, warmed-up policy. Build with ``PolicyRuntime.load``; then ``reset`` and ``step``.

    Every buffer is allocated at load. The arrays exposed (``obs``, ``raw_action``, ``targets``, ``command``,
    ``inputs``) are the runtime's own and are overwritten by the next ``step``: copy what you keep.
    """

    def __init__(
        self,
        *,
        spec: PolicySpec,
        session: ort.InferenceSession,
        path: Path,
        sha256: str,
        robot: RobotSpec,
        backend_joint_names: tuple[str, ...],
        motion: MotionReference | None,
        warmup: int,
    ) -> None:
        """Use ``PolicyRuntime.load``: this constructor assumes every contract check has passed."""
        self.spec = spec
        """The policy's contract, from its metadata."""
        self.path = path
        """The ONNX file."""
        self.sha256 = sha256
        """SHA-256 of the ONNX file's bytes (for logs and session snapshots)."""
        self.robot = robot
        self.backend_joint_names = backend_joint_names
        """Joint order of the RobotStates ``step`` reads and of the JointCommand it returns."""
        self.motion = motion
        """The reference clip of a tracking policy, None otherwise."""
        self.session = session
        """The onnxruntime session (one thread, CPU); exposed for benchmarks."""
        self.inference_mode = "io_binding"
        """How inference is called: io_binding with buffers bound once (see the module docstring)."""

        j, a = spec.robot.num_joints, spec.action.num_actions
        self._to_policy = JointMap.between(backend_joint_names, spec.robot.joint_names, allow_extra=True)
        # No missing joints: every entry is a valid backend column. A writable copy: the kernels take one type.
        self._policy_index = np.array(self._to_policy.index, dtype=np.int64)
        # Backend order = policy order (the usual case): a plain copy, a third of a take's cost.
        self._same_order = bool(np.array_equal(self._policy_index, np.arange(len(backend_joint_names))))
        self._builder = ObsBuilder.from_policy(spec, num_envs=1)  # no rng: deploy never adds noise
        required = self._builder.required_inputs()
        self._needs_imu = bool(required & IMU_INPUTS) or "robot_anchor_quat_w" in required
        # A torso anchor: its orientation is the IMU's composed with the waist joints (read from the state, in
        # backend order; a joint the backend lacks is locked at 0 on that variant).
        self._anchor_from_waist = anchor_body_of(spec) in TORSO_BODIES
        self._waist_index = [backend_joint_names.index(n) if n in backend_joint_names else -1 for n in WAIST_JOINTS]

        # ObsInputs arrays, (1, …): float64 state, float32 last action (the raw network output, widened exactly).
        # The float64 ones are views of one buffer laid out by input_layout, the layout the compiled observation
        # (kernels.observation) fills in one call.
        # motion row: joint_pos, joint_vel, anchor pos 3, anchor quat 4, phase, then the tabulated terms' values
        tabulated, width = tabulated_columns(spec.obs, j, a)
        inputs_layout = InputsLayout(j, width)
        layout = input_layout(j, width)
        # The last 4: the robot anchor's orientation when it is the torso (computed from the IMU and the waist joints).
        self._inputs_f64 = np.zeros(inputs_layout.size)
        buf = self._inputs_f64[None, :]
        ctx = self._builder.ctx

        def view(name: str) -> np.ndarray:
            start = layout[name]
            return buf[:, start] if name == "phase" else buf[:, start : start + ctx.shape_of(name, 1)[1]]

        self._q = view("joint_pos")
        self._dq = view("joint_vel")
        self._quat = view("base_quat_wxyz")
        self._quat[0, 0] = 1.0
        self._gyro = view("base_ang_vel")
        self._last_action = np.zeros((1, a), dtype=np.float32)
        self._velocity_command = view("velocity_command")
        # Reference motion inputs: column views of one (1, W) row, refilled each tick by one copy of a row of
        # _motion_table (see below) instead of one copy per field.
        self._motion_row = buf[:, inputs_layout.motion : inputs_layout.motion + width]
        self._motion_q = view("motion_joint_pos")
        self._motion_dq = view("motion_joint_vel")
        self._motion_anchor_pos = view("motion_anchor_pos_w")
        self._motion_anchor_quat = view("motion_anchor_quat_w")
        self._motion_anchor_quat[0, 0] = 1.0
        self._phase = view("phase")  # (1,)
        available = {
            "joint_pos": self._q,
            "joint_vel": self._dq,
            "base_quat_wxyz": self._quat,
            "base_ang_vel": self._gyro,
            "last_action": self._last_action,
            "velocity_command": self._velocity_command,
            "phase": self._phase,
            "motion_joint_pos": self._motion_q,
            "motion_joint_vel": self._motion_dq,
            "motion_anchor_pos_w": self._motion_anchor_pos,
            "motion_anchor_quat_w": self._motion_anchor_quat,
            "robot_anchor_quat_w": self._quat,  # a pelvis anchor: the IMU orientation
        }
        self._robot_anchor_quat = self._quat
        """The robot anchor's orientation the anchor terms read, (1, 4): the IMU's, or the torso's (own buffer)."""
        if self._anchor_from_waist:
            self._robot_anchor_quat = buf[:, layout["torso_anchor_quat_w"] :]
            self._robot_anchor_quat[0, 0] = 1.0
            available["robot_anchor_quat_w"] = self._robot_anchor_quat
        self._anchor_row = self._robot_anchor_quat[0]
        # The gait clock of a walking policy: stepped before each observation, under that tick's command.
        self._gait = GaitClock(spec.gait_clock, spec.control_dt) if spec.gait_clock is not None else None
        if self._gait is not None:
            available["gait_phase"] = self._gait.phase
        self.inputs = ObsInputs(**{name: available[name] for name in sorted(required)})
        """The ObsInputs the latest observation was built from (policy joint order, N = 1)."""
        # Per motion tick k, the whole row the inputs read (motion_table.build_motion_table: the tabulated terms'
        # values computed by the contract's own term functions). The orientation columns are heading-aligned at reset
        # (_motion_quat_table is a view of them).
        self._motion_table: np.ndarray | None = None
        self._motion_quat_table: np.ndarray | None = None
        if motion is not None:
            self._motion_table, self._motion_quat_table = build_motion_table(motion, j, width, tabulated, ctx)
        self._no_table = np.zeros((0, width))
        # A torso anchor compiles too where the kernel sees every waist angle the ObsBuilder path would read: each
        # waist joint is a policy joint (a column of q) or absent from the backend (locked at 0).
        waist_in_policy = [spec.robot.joint_names.index(n) if n in spec.robot.joint_names else -1 for n in WAIST_JOINTS]
        compiles = all(
            i >= 0 or n not in backend_joint_names for i, n in zip(waist_in_policy, WAIST_JOINTS, strict=True)
        )
        self._waist_columns = np.array(waist_in_policy, dtype=np.int64)
        places = dict(layout)
        if self._anchor_from_waist:
            places["robot_anchor_quat_w"] = layout["torso_anchor_quat_w"]
        else:
            places["robot_anchor_quat_w"] = layout["base_quat_wxyz"]
        # The tabulated terms' columns in the inputs buffer (motion tables exist only with a motion).
        tab_places = {n: inputs_layout.motion + c for n, c in tabulated.items()} if motion is not None else {}
        program = fast_obs_program(spec.obs, spec.robot.default_pos_array, places, tab_places)
        self._fast_obs: FastObsProgram | None
        if self._anchor_from_waist:
            program = program if compiles else None
            self._fast_obs = None if program is None else (program[0], program[1], program[2] | FLAG_TORSO_ANCHOR)
        else:
            self._fast_obs = program
        # self._fast_obs: (prog, const, flags) of kernels.observation for this policy's terms; None: the ObsBuilder.

        # Row views of the (1, …) inputs, made once: indexing [0] every tick costs ~0.15 µs each.
        self._q_row, self._dq_row = self._q[0], self._dq[0]
        self._quat_row, self._gyro_row = self._quat[0], self._gyro[0]
        self._velocity_row = self._velocity_command[0]

        # Inference buffers, bound once: onnxruntime reads obs and writes raw_action in place.
        self._obs = np.zeros((1, spec.obs.dim), dtype=np.float32)
        self._builder_out = self._builder.out  # the array compute always returns
        self._raw = np.zeros((1, a), dtype=np.float32)
        # A graph reference: the time step is fed each tick from a bound (1, 1) buffer, and the reference outputs
        # land in bound buffers (``graph_outputs``) instead of arrays allocated per call.
        ref = spec.onnx_reference
        self._time_step: np.ndarray | None = None
        self._time_step_base = 0
        if ref is not None:
            self._time_step = np.full((1, 1), ref.start_step, dtype=time_step_dtype(session, ref.time_step_input))
            self._time_step_base = ref.time_step_fed(0)
        self._binding, graph_outputs = bind_io(session, spec, self._obs, self._raw, self._time_step)
        self.graph_outputs: dict[str, np.ndarray] = graph_outputs
        """A graph-reference policy's reference outputs of the latest call, by output name (empty otherwise)."""
        self._align_heading = ref is None or ref.heading == "align_start_yaw"
        # onnxruntime's C++ call behind run_with_iobinding (session.bound_runner).
        self._run_bound, self._bound = bound_runner(session, self._binding)
        # Finite flags: isfinite into a mask read back as bytes (all 1 = all finite), ~0.1 µs for the comparison
        # against ~0.3 µs for np.count_nonzero.
        self._obs_ok = np.zeros((1, spec.obs.dim), dtype=bool)
        self._raw_ok = np.zeros((1, a), dtype=bool)
        self._obs_all_ok, self._raw_all_ok = np.ones_like(self._obs_ok).tobytes(), np.ones_like(self._raw_ok).tobytes()

        # Decoded targets live in the first A slots of an extended vector whose tail holds the backend's default
        # pose, so one np.take puts every backend joint in place: driven joints read their target, the others
        # their default.
        nb = len(backend_joint_names)
        to_backend = JointMap.between(spec.action.joint_names, backend_joint_names, allow_missing=True)
        driven = to_backend.index >= 0
        self._ext = np.zeros(a + nb)
        self._ext[a:] = [robot.joint(n).default_pos for n in backend_joint_names]
        self._ext_index = np.where(driven, to_backend.index, a + np.arange(nb)).astype(np.int64)
        self._targets = self._ext[None, :a]  # a (1, A) view: ActionSpec.decode writes straight into it
        # ActionSpec.decode without a clip: the same three steps (widen the float32 action into the targets, × scale,
        # + offset) on 1-D views, without decode's checks and 2-D operands (~2 µs of the tick).
        self._decode_fast = spec.action.clip is None
        self._action_scale = np.array(spec.action.scale, dtype=np.float64)
        self._action_offset = np.array(spec.action.offset, dtype=np.float64)
        self._raw_row, self._targets_row = self._raw[0], self._ext[:a]  # 1-D: cheapest ufunc operands
        self._affine = np.stack([self._action_scale * np.ones(a), self._action_offset * np.ones(a)])  # (2, A)
        action_index = {n: i for i, n in enumerate(spec.action.joint_names)}
        self._kp = np.array(
            [spec.action.kp[action_index[n]] if n in action_index else robot.joint(n).kp for n in backend_joint_names]
        )
        self._kd = np.array(
            [spec.action.kd[action_index[n]] if n in action_index else robot.joint(n).kd for n in backend_joint_names]
        )
        self.driven = driven.copy()
        """Per backend joint: True where the policy drives it (else default pose, robot gains). Shape: (nb,)."""
        # The command's fields are the rows of one (5, nb) block (q, dq, kp, kd, tau): dq, kp, kd and tau are
        # refreshed by one copy per tick, and SafetyLayer.filter copies the whole command in one call.
        self._cmd_block = np.zeros((5, nb))
        self._cmd_fixed = np.stack([np.zeros(nb), self._kp, self._kd, np.zeros(nb)])
        self._cmd_rows = tuple(self._cmd_block)
        self._cmd_tail = self._cmd_block[1:]
        self.command = JointCommand(tuple(backend_joint_names), *self._cmd_rows)
        """The latest command, backend order (the runtime's own buffer)."""
        self._fill_command()
        # Compiled decode (kernels.decode): the same three steps, the finite flags and the command block in one call.
        self._fast_decode = kernels.AVAILABLE and self._decode_fast

        self.obs_finite = True
        """False when the latest observation held NaN or infinity (the safety layer acts on it)."""
        self.action_finite = True
        """False when the latest raw action held NaN or infinity."""
        self.timings = StageTimings()
        """Per-stage wall times of the latest step."""
        self.tick = 0
        """Steps since the last reset (the motion time index of the next step)."""
        self._needs_reset = True
        # Every kernel compiled (or loaded from numba's cache) now, never inside a tick: the safety screen, the
        # blackbox row and the LowCmd encode run in every tick whatever this policy's observation is (a policy on the
        # ObsBuilder path once spent 0.9 s of its first STAND tick loading them, and the writer's watchdog damped).
        kernels.warm_up()
        self._warm_up(warmup)

    # -- construction ----------------------------------------------------------------------------------------------

    @classmethod
    def load(
        cls,
        onnx_path: str | Path,
        *,
        backend_joint_names: Sequence[str],
        backend_provides: Iterable[str],
        robot: RobotSpec,
        control_dt: float | None,
        motion_dir: str | Path | None = None,
        warmup: int = DEFAULT_WARMUP_RUNS,
        max_bytes: int = MAX_POLICY_BYTES,
        expected_sha256: str | None = None,
    ) -> PolicyRuntime:
        """Load, check and warm up a policy for a backend; refuse on any mismatch.

        backend_joint_names: the backend's joint order (``backend.joint_names``).
        backend_provides: ObsInputs fields the backend measures (``backend.provides``).
        robot: the robot being driven; the policy's robot section must match it (joints by name, any order).
        control_dt: the period the daemon will run at, s; None skips that check (offline tools only).
        motion_dir: where to look for ``<MotionRef.id>.npz``; default: the ONNX file's folder.
        warmup: dummy inference runs before the runtime is returned.
        max_bytes: largest policy file read, bytes (PolicyLoadError beyond it, before it is read).
        expected_sha256: the SHA-256 (64 hex digits) the deploy profile pins the policy to; another file is refused
            (ContractMismatch ``policy.sha256``) before onnxruntime parses it. None: any file.

        Raises PolicyLoadError (file or metadata unreadable) or ContractMismatch (first problem; its message
        counts and names the others).
        """
        path = Path(onnx_path)
        data = read_policy_bytes(path, max_bytes)
        digest = hashlib.sha256(data).hexdigest()  # of the bytes parsed below: no window between check and use
        if expected_sha256 is not None and digest != expected_sha256.lower():
            raise ContractMismatch(
                "policy.sha256", f"the deploy profile expects sha256 {expected_sha256.lower()}, {path} has {digest}"
            )
        session = open_session(data, path)
        spec = read_spec(session, path)
        names = tuple(backend_joint_names)
        provides = frozenset(backend_provides)

        problems = collect_mismatches(
            spec,
            robot,
            control_dt=control_dt,
            onnx_inputs={i.name: i.shape for i in session.get_inputs()},
            onnx_outputs={o.name: o.shape for o in session.get_outputs()},
            allow_reorder=True,  # joints are mapped by name
        )
        problems += io_type_mismatches(spec, session)
        problems += backend_joint_mismatches(spec, robot, names)

        motion: MotionReference | None = None
        graph_problems = [p for p in problems if p.field.startswith(("onnx_", "obs"))]
        if spec.onnx_reference is not None and not graph_problems:
            try:
                motion = graph_reference(session, spec, path, digest)
            except ContractMismatch as exc:
                problems.append(exc)
        if spec.motion is not None:
            folder = path.parent if motion_dir is None else Path(motion_dir)
            try:
                # MotionRef.id is a plain file stem (contract.policy_spec): the clip is always inside ``folder``.
                motion = load_motion(
                    folder / f"{spec.motion.id}.npz", spec.motion, spec.robot.joint_names, spec.control_dt
                )
            except ContractMismatch as exc:
                problems.append(exc)
        problems += obs_input_mismatches(spec, provides, motion)
        raise_first(problems)
        return cls(
            spec=spec,
            session=session,
            path=path,
            sha256=digest,
            robot=robot,
            backend_joint_names=names,
            motion=motion,
            warmup=warmup,
        )

    def _warm_up(self, runs: int) -> None:
        try:
            for _ in range(runs):
                self._session_run()
        except Exception as exc:
            # A model that loads but cannot run on the contract's shapes (e.g. a hidden layer of the wrong width).
            shape = f"(1, {self.spec.obs.dim})"
            reason = f"the model fails to run on a {shape} observation ({type(exc).__name__}: {exc})"
            raise PolicyLoadError(self.path, reason) from None
        self._raw.fill(0.0)

    def _session_run(self) -> None:
        self._run_bound(self._bound, None)

    def time_inference(self, runs: int) -> np.ndarray:
        """Wall time of ``runs`` inference calls on the current observation buffer, s (for the admission check at
        load, ``deploy.admission``; never on the tick). Shape: (runs,)."""
        out = np.empty(int(runs))
        clock = time.perf_counter
        for i in range(out.size):
            t0 = clock()
            self._session_run()
            out[i] = clock() - t0
        self._raw.fill(0.0)
        return out

    # -- per tick --------------------------------------------------------------------------------------------------

    @property
    def obs(self) -> np.ndarray:
        """The latest observation fed to the network. Shape: (1, obs.dim), float32."""
        return self._obs

    @property
    def raw_action(self) -> np.ndarray:
        """The latest raw network output (before clip and scale). Shape: (1, num_actions), float32."""
        return self._raw

    @property
    def targets(self) -> np.ndarray:
        """The latest decoded joint targets, policy action order, rad. Shape: (1, num_actions), float64."""
        return self._targets

    @property
    def velocity_command(self) -> np.ndarray:
        """The commanded (vx m/s, vy m/s, yaw rate rad/s) the observation reads. Shape: (3,)."""
        row: np.ndarray = self._velocity_command[0]
        return row

    @property
    def motion_frame(self) -> int:
        """Row of the resampled motion the next step reads (−1 without a motion)."""
        if self.motion is None:
            return -1
        return min(self.tick, self.motion.num_ticks - 1)

    @property
    def motion_finished(self) -> bool:
        """True once the latest step read the clip's last row (later steps hold it)."""
        return self.motion is not None and self.tick >= self.motion.num_ticks

    def _check_state(self, state: RobotState) -> None:
        names = state.joint_names
        if names is not self.backend_joint_names and names != self.backend_joint_names:
            raise ValueError(
                f"the RobotState is for joints {names[:3]}…, the runtime was loaded for {self.backend_joint_names[:3]}…"
            )

    def _fill_inputs(self, state: RobotState) -> None:
        # Copies are ``dst[...] = src`` (numpy's assignment fast path, ~0.1 µs, against ~0.35 µs for np.copyto).
        if self._same_order:
            self._q_row[...] = state.q
            self._dq_row[...] = state.dq
        else:
            # JointMap.index with ndarray.take: what JointMap.apply does for a map without missing joints, minus
            # its checks and np.take's Python wrapper (a few µs per call at 29 joints).
            state.q.take(self._policy_index, out=self._q_row, mode="clip")
            state.dq.take(self._policy_index, out=self._dq_row, mode="clip")
        if self._needs_imu:
            if state.has_imu:
                self._quat_row[...] = state.imu_quat
                self._gyro_row[...] = state.imu_gyro
            else:
                # No IMU data: NaN rather than the identity the state holds, so the safety layer sees it.
                self._quat.fill(np.nan)
                self._gyro.fill(np.nan)
            if self._anchor_from_waist:
                q = state.q
                waist = [float(q[i]) if i >= 0 else 0.0 for i in self._waist_index]
                self._anchor_row[...] = torso_quat_w_floats(self._quat_row.tolist(), waist)
        table = self._motion_table
        if table is not None:
            tick, last = self.tick, table.shape[0] - 1
            self._motion_row[0] = table[tick if tick < last else last]

    def _fill_command(self) -> None:
        cmd = self.command
        rows = self._cmd_rows
        if cmd.q is rows[0] and cmd.dq is rows[1] and cmd.kp is rows[2] and cmd.kd is rows[3] and cmd.tau is rows[4]:
            self._ext.take(self._ext_index, out=rows[0], mode="clip")
            self._cmd_tail[...] = self._cmd_fixed  # dq = 0, kp, kd, tau = 0 in one copy
            return
        # Someone replaced a field of the command: refresh it field by field.
        self._ext.take(self._ext_index, out=cmd.q, mode="clip")
        np.copyto(cmd.kp, self._kp)
        np.copyto(cmd.kd, self._kd)
        cmd.dq.fill(0.0)
        cmd.tau.fill(0.0)

    def reset(self, state: RobotState) -> None:
        """Start an episode from ``state``: zero last_action and the velocity command, rewind the motion to its first
        row, align the reference heading with the robot's (tracking policies with anchor orientation), and fill the
        observation history with the current frame (ObsBuilder.reset). Allocates; call it before arming, not per tick.
        """
        self._check_state(state)
        self.tick = 0
        self._last_action.fill(0.0)
        self._velocity_command.fill(0.0)
        self._raw.fill(0.0)
        if self._gait is not None:
            self._gait.reset()
        self._fill_inputs(state)
        table = self._motion_quat_table
        if table is not None and self.motion is not None and self.motion.anchor_quat_w is not None:
            # The IMU's heading is arbitrary; training started every episode with the robot on the reference.
            align_heading(table, self.motion.anchor_quat_w, self._robot_anchor_quat, self._align_heading)
            np.copyto(self._motion_anchor_quat[0], table[0])
        self._builder.reset(inputs=self.inputs)
        ref, time_step = self.spec.onnx_reference, self._time_step
        if ref is not None and time_step is not None and ref.pairing == "previous_call":
            # The priming call: its outputs are the reference of the first tick, as the exporters' deploy does.
            time_step[0, 0] = ref.start_step
            self._session_run()
            self._raw.fill(0.0)
        self._needs_reset = False

    def step(self, state: RobotState, velocity_command: np.ndarray | None = None) -> JointCommand:
        """One policy tick: observation, inference, decode, backend order. Returns ``self.command`` (its own buffer).

        velocity_command: (vx m/s, vy m/s, yaw rate rad/s); None keeps the last one given (zeros after reset).
        The first step after load calls ``reset(state)`` itself. NaN/Inf are never hidden: they flow into
        ``obs_finite`` / ``action_finite`` and the command, for the safety layer to act on.
        """
        t0 = time.perf_counter()
        self._check_state(state)
        if self._needs_reset:
            self.reset(state)
        if velocity_command is not None:
            self._velocity_row[...] = velocity_command
        if self._gait is not None:
            self._gait.step(self._velocity_command)
        fast = self._fast_obs
        if fast is not None:
            # One compiled call: inputs from the state, motion row, every term, clip, scale, float32 (bit for bit
            # the ObsBuilder's result: tests/deploy/test_kernels.py).
            imu = (1 if state.has_imu else 0) if self._needs_imu else -1
            table = self._motion_table if self._motion_table is not None else self._no_table
            kernels.observation(state.q, state.dq, state.imu_quat, state.imu_gyro, imu, self._policy_index,
                                self._inputs_f64, table, self.tick, self._last_action, fast[0], fast[1], fast[2],
                                self._waist_columns, self._obs)  # fmt: skip
        else:
            self._fill_inputs(state)
            self._builder.compute(self.inputs)
            self._obs[...] = self._builder_out  # a copy: obs stays what the network last read, even after reset()
        t1 = time.perf_counter()
        if self._time_step is not None:
            self._time_step[0, 0] = self._time_step_base + self.tick
        self._session_run()
        t2 = time.perf_counter()
        raw = self._raw
        cmd, rows = self.command, self._cmd_rows
        if self._fast_decode and (
            cmd.q is rows[0] and cmd.dq is rows[1] and cmd.kp is rows[2] and cmd.kd is rows[3] and cmd.tau is rows[4]
        ):
            bits = kernels.decode(self._obs, raw, self._last_action, self._ext, self._affine, self._ext_index,
                                  self._cmd_block, self._cmd_fixed)  # fmt: skip
            self.obs_finite, self.action_finite = (bits & 1) != 0, (bits & 2) != 0
            self.tick += 1
            t3 = time.perf_counter()
            timings = self.timings
            timings.obs_s, timings.inference_s, timings.decode_s = t1 - t0, t2 - t1, t3 - t2
            return cmd
        np.isfinite(self._obs, out=self._obs_ok)
        self.obs_finite = self._obs_ok.tobytes() == self._obs_all_ok
        np.isfinite(raw, out=self._raw_ok)
        self.action_finite = self._raw_ok.tobytes() == self._raw_all_ok
        if self._decode_fast:
            targets = self._targets_row
            targets[...] = self._raw_row
            np.multiply(targets, self._action_scale, out=targets)
            np.add(targets, self._action_offset, out=targets)
        else:
            self.spec.action.decode(raw, out=self._targets)
        self._last_action[...] = raw
        self._fill_command()
        self.tick += 1
        t3 = time.perf_counter()
        timings = self.timings
        timings.obs_s, timings.inference_s, timings.decode_s = t1 - t0, t2 - t1, t3 - t2
        return self.command

    @property
    def reads_velocity_command(self) -> bool:
        """Whether any observation term reads the commanded base velocity (``set-command --velocity`` applies)."""
        return "velocity_command" in self._builder.required_inputs()

    def summary(self) -> dict[str, object]:
        """What was loaded, JSON-ready (for the session log)."""
        return {
            "path": str(self.path),
            "sha256": self.sha256,
            "variant": self.spec.robot.variant,
            "control_dt": self.spec.control_dt,
            "obs_dim": self.spec.obs.dim,
            "obs_terms": list(self.spec.obs.term_names),
            "num_actions": self.spec.action.num_actions,
            "undriven_joints": [n for n, d in zip(self.backend_joint_names, self.driven, strict=True) if not d],
            "motion": None
            if self.motion is None
            else {"id": self.motion.ref.id, "path": str(self.motion.path), "num_ticks": self.motion.num_ticks},
            "inference_mode": self.inference_mode,
            "g1stack_version": self.spec.g1stack_version,
        }
