"""A declared contract: another stack's policy conventions written once, in YAML, and turned into a PolicySpec.

An ONNX policy from holosoma, mjlab/BeyondMimic or unitree_rl_lab carries some of its conventions in metadata and
leaves the rest to that stack's deploy code. A declared contract states all of them, so that
``g1stack policy import`` can embed a checked PolicySpec and deploy and eval run the policy like their own exports.
Every key is required (``null`` where a value is optional): nothing about a foreign policy is ever assumed, and a
missing key is refused naming it. The schema (``format: g1stack.declared_contract/1``)::

    format: g1stack.declared_contract/1
    source: holosoma                  # the stack it came from (recorded in the policy's extra)
    control_dt: 0.02                  # s, the policy period
    physics_dt: 0.005                 # s, the simulator step it was trained with (control_dt is a multiple)
    onnx: {input: actor_obs, output: action}
    robot:
      variant: g1_29dof               # g1stack robot variant: mode_machine, and the figures listed below
      figures_from_variant: [effort, lower, upper]   # RobotContract figures taken from the variant
      joint_names: [...]              # the policy's joint order (observation columns)
      default_pos: [...]              # rad, joint_names order
      kp: [...]                       # N·m/rad
      kd: [...]                       # N·m·s/rad
      control_figures: variant        # whose default_pos/kp/kd: the variant's (checked) or the policy's own
    action:
      joint_names: [...]              # the network's output columns
      scale: 0.25                     # a number, or one per action joint
      offset: default_pos             # "default_pos" (each joint's), or one number per action joint, rad
      clip: 100.0                     # |raw action| bound before scaling, or null
    observation:
      history_layout: term_major      # or frame_major
      terms:                          # in the order the network reads them
        - {name: last_action, source_name: actions, scale: 1.0, clip: null, history_length: 1}
    gait_clock: {period_s: 1.0, start_phase: [0.0, 3.14159…], stand_phase: [3.14159…, 3.14159…], stand_below: 0.01}
    motion: null                      # or the clip file a g1stack tracking policy reads (MotionRef: id, sha256, fps,
    #                                   num_frames, anchor_body, source); <id>.npz must sit beside the policy
    reference: null                   # or a reference clip baked into the graph (BeyondMimic/mjlab tracking):
    #   time_step_input: time_step        # the (1, 1) input that indexes the clip
    #   outputs: {joint_pos: joint_pos, joint_vel: joint_vel, body_pos_w: body_pos_w, body_quat_w: body_quat_w}
    #   body_names: [pelvis, …]           # the bodies of the body outputs, in order
    #   anchor_body: torso_link
    #   num_frames: 500                   # frames in the clip (the graph clamps later steps to the last)
    #   start_step: 0
    #   pairing: previous_call            # or same_call (contract.onnx_reference)
    #   past_end: hold_last
    #   heading: align_start_yaw          # or none
    commands: {lin_vel_x: [-1.0, 1.0]}   # ranges the policy was trained on (recorded; the safety layer bounds motion)

Term names are g1stack's (``g1stack.contract.obs_terms``); ``source_name`` is the other stack's name for the
same quantity, kept for the reader. stdlib + numpy only.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from g1stack.contract.dataclass_io import FINITE, check_number, from_mapping, to_plain
from g1stack.contract.errors import SpecError
from g1stack.contract.gait_clock import GaitClockSpec
from g1stack.contract.obs_terms import get_term
from g1stack.contract.onnx_reference import OnnxReferenceSpec
from g1stack.contract.policy_spec import ActionSpec, MotionRef, ObsSpec, ObsTermSpec, PolicySpec, RobotContract
from g1stack.contract.robot_spec import RobotSpec

FORMAT = "g1stack.declared_contract/1"
"""The schema this module reads and writes."""

FIGURES = ("effort", "lower", "upper")
"""RobotContract figures a declared contract may take from the robot variant instead of listing them."""


class DeclaredContractError(SpecError):
    """A declared contract is incomplete or inconsistent; ``field`` is its key path."""

    def __init__(self, message: str) -> None:
        field, _, text = message.partition(": ")
        super().__init__(field if text else "", text or message)


def _field_error(field: str, message: str) -> DeclaredContractError:
    return DeclaredContractError(f"{field}: {message}")


def _numbers(value: Any, where: str, count: int | None = None) -> tuple[float, ...]:
    if isinstance(value, bool) or not isinstance(value, list | tuple):
        raise DeclaredContractError(f"{where}: expected a list of numbers, got {value!r}")
    out = []
    for i, v in enumerate(value):
        out.append(check_number(v, FINITE, f"{where}[{i}]", _field_error))
    if count is not None and len(out) != count:
        raise DeclaredContractError(f"{where}: expected {count} values (one per joint), got {len(out)}")
    return tuple(out)


@dataclass(frozen=True)
class DeclaredOnnx:
    input: str
    """Name of the graph input holding the observation, shape (batch, obs dim), float32."""
    output: str
    """Name of the graph output holding the raw actions, shape (batch, num_actions)."""


@dataclass(frozen=True)
class DeclaredRobot:
    variant: str
    """The g1stack robot variant (``g1stack robot info``) the policy drives."""
    figures_from_variant: tuple[str, ...]
    """Which of effort/lower/upper come from that variant; the others are listed below."""
    joint_names: tuple[str, ...]
    default_pos: tuple[float, ...]
    """rad, in joint_names order."""
    kp: tuple[float, ...]
    """N·m/rad, in joint_names order."""
    kd: tuple[float, ...]
    """N·m·s/rad, in joint_names order."""
    effort: tuple[float, ...] | None
    """N·m, or null when taken from the variant."""
    lower: tuple[float, ...] | None
    """rad, or null when taken from the variant."""
    upper: tuple[float, ...] | None
    """rad, or null when taken from the variant."""
    control_figures: str
    """``variant``: default_pos, kp and kd are the variant's (deploy checks them against it); ``policy``: the policy's
    own, trained with other gains (RobotContract.control_figures)."""


@dataclass(frozen=True)
class DeclaredAction:
    joint_names: tuple[str, ...]
    scale: object
    """A number (every joint) or one number per action joint."""
    offset: object
    """``"default_pos"`` or one number per action joint, rad."""
    clip: float | None
    """Bound on |raw action| before scaling, or null."""


@dataclass(frozen=True)
class DeclaredTerm:
    name: str
    """g1stack's term (``g1stack.contract.obs_terms``)."""
    source_name: str
    """The other stack's name for it (documentation; may be the same)."""
    scale: object
    """A number or one per element."""
    clip: float | None
    history_length: int


@dataclass(frozen=True)
class DeclaredObservation:
    history_layout: str
    terms: tuple[DeclaredTerm, ...]


@dataclass(frozen=True)
class DeclaredGaitClock:
    period_s: float
    start_phase: tuple[float, ...]
    stand_phase: tuple[float, ...]
    stand_below: float


@dataclass(frozen=True)
class DeclaredMotion:
    """The reference-motion file a tracking policy reads (``contract.policy_spec.MotionRef``)."""

    id: str
    sha256: str
    fps: float
    num_frames: int
    anchor_body: str
    source: str

    def spec(self) -> MotionRef:
        try:
            return MotionRef(self.id, self.sha256, self.fps, self.num_frames, self.anchor_body, self.source)
        except SpecError as exc:
            raise DeclaredContractError(f"motion.{exc.field}: {exc.message}") from None


@dataclass(frozen=True)
class DeclaredReferenceOutputs:
    joint_pos: str
    joint_vel: str
    body_pos_w: str
    body_quat_w: str


@dataclass(frozen=True)
class DeclaredReference:
    """A reference clip baked into the graph (``contract.onnx_reference`` says what each key means)."""

    time_step_input: str
    outputs: DeclaredReferenceOutputs
    body_names: tuple[str, ...]
    anchor_body: str
    num_frames: int
    start_step: int
    pairing: str
    past_end: str
    heading: str

    def spec(self) -> OnnxReferenceSpec:
        try:
            return OnnxReferenceSpec(
                time_step_input=self.time_step_input,
                joint_pos_output=self.outputs.joint_pos,
                joint_vel_output=self.outputs.joint_vel,
                body_pos_output=self.outputs.body_pos_w,
                body_quat_output=self.outputs.body_quat_w,
                body_names=self.body_names,
                anchor_body=self.anchor_body,
                num_frames=self.num_frames,
                start_step=self.start_step,
                pairing=self.pairing,
                past_end=self.past_end,
                heading=self.heading,
            )
        except SpecError as exc:
            raise DeclaredContractError(
                f"{exc.field.replace('onnx_reference', 'reference', 1)}: {exc.message}"
            ) from None


@dataclass(frozen=True)
class DeclaredContract:
    """The whole declaration (see the module text); build the PolicySpec with :meth:`policy_spec`."""

    format: str
    source: str
    control_dt: float
    physics_dt: float
    onnx: DeclaredOnnx
    robot: DeclaredRobot
    action: DeclaredAction
    observation: DeclaredObservation
    gait_clock: DeclaredGaitClock | None
    motion: DeclaredMotion | None
    reference: DeclaredReference | None
    commands: dict[str, Any]

    def __post_init__(self) -> None:
        if self.format != FORMAT:
            raise DeclaredContractError(f"format: expected {FORMAT!r}, got {self.format!r}")
        bad = [f for f in self.robot.figures_from_variant if f not in FIGURES]
        if bad:
            raise DeclaredContractError(f"robot.figures_from_variant: {bad} are not among {list(FIGURES)}")
        for figure in FIGURES:
            listed = getattr(self.robot, figure) is not None
            from_variant = figure in self.robot.figures_from_variant
            if listed == from_variant:
                raise DeclaredContractError(
                    f"robot.{figure}: list it, or name it in robot.figures_from_variant (exactly one of the two)"
                )
        for t in self.observation.terms:
            try:
                get_term(t.name)
            except KeyError as exc:
                raise DeclaredContractError(f"observation.terms: {exc.args[0]}") from None
        if self.reference is not None:
            self.reference.spec()  # checked now, naming the key
        if self.motion is not None:
            self.motion.spec()
            if self.reference is not None:
                raise DeclaredContractError(
                    "motion: a policy reads its clip from a file (motion) or its graph (reference)"
                )

    def policy_spec(self, robot: RobotSpec, *, g1stack_version: str, extra: dict[str, Any] | None = None) -> PolicySpec:
        """The PolicySpec this declaration describes, checked; ``robot`` is the declared variant's RobotSpec."""
        r = self.robot
        if robot.variant != r.variant:
            raise DeclaredContractError(f"robot.variant: declared {r.variant!r}, given the spec of {robot.variant!r}")
        j = len(r.joint_names)
        figures: dict[str, tuple[float, ...]] = {}
        for figure in FIGURES:
            value = getattr(r, figure)
            if value is None:
                missing = [n for n in r.joint_names if n not in robot.joint_names]
                if missing:
                    raise DeclaredContractError(f"robot.joint_names: {missing} are not joints of {robot.variant!r}")
                attr = {"effort": "effort", "lower": "lower", "upper": "upper"}[figure]
                by_name = dict(zip(robot.joint_names, getattr(robot, attr), strict=True))
                value = tuple(float(by_name[n]) for n in r.joint_names)
            figures[figure] = _numbers(value, f"robot.{figure}", j)
        contract = RobotContract(
            variant=robot.variant,
            mode_machine=robot.mode_machine,
            joint_names=r.joint_names,
            default_pos=_numbers(r.default_pos, "robot.default_pos", j),
            kp=_numbers(r.kp, "robot.kp", j),
            kd=_numbers(r.kd, "robot.kd", j),
            control_figures=r.control_figures,
            **figures,
        )
        a = self.action
        n = len(a.joint_names)
        unknown = [name for name in a.joint_names if name not in r.joint_names]
        if unknown:
            raise DeclaredContractError(f"action.joint_names: {unknown} are not in robot.joint_names")
        index = [r.joint_names.index(name) for name in a.joint_names]
        if isinstance(a.scale, int | float) and not isinstance(a.scale, bool):
            scale = (float(a.scale),) * n
        else:
            scale = _numbers(a.scale, "action.scale", n)
        if a.offset == "default_pos":
            offset = tuple(contract.default_pos[i] for i in index)
        elif isinstance(a.offset, str):
            raise DeclaredContractError(f"action.offset: expected 'default_pos' or a list, got {a.offset!r}")
        else:
            offset = _numbers(a.offset, "action.offset", n)
        action = ActionSpec(
            joint_names=a.joint_names,
            scale=scale,
            offset=offset,
            kp=tuple(contract.kp[i] for i in index),
            kd=tuple(contract.kd[i] for i in index),
            clip=a.clip,
        )
        terms = []
        for i, t in enumerate(self.observation.terms):
            size = get_term(t.name).size_for(j, n)
            if isinstance(t.scale, int | float) and not isinstance(t.scale, bool):
                term_scale: float | tuple[float, ...] = float(t.scale)
            else:
                term_scale = _numbers(t.scale, f"observation.terms[{i}].scale", size)
            terms.append(ObsTermSpec(t.name, size, term_scale, t.clip, 0.0, t.history_length))
        obs = ObsSpec(tuple(terms), history_layout=self.observation.history_layout)
        clock = None
        if self.gait_clock is not None:
            g = self.gait_clock
            clock = GaitClockSpec(g.period_s, g.start_phase, g.stand_phase, g.stand_below)
        merged = {"declared_contract": {"source": self.source, "commands": self.commands}} | (extra or {})
        return PolicySpec(
            robot=contract,
            obs=obs,
            action=action,
            control_dt=self.control_dt,
            physics_dt=self.physics_dt,
            g1stack_version=g1stack_version,
            onnx_input_name=self.onnx.input,
            onnx_output_name=self.onnx.output,
            extra=merged,
            gait_clock=clock,
            onnx_reference=None if self.reference is None else self.reference.spec(),
            motion=None if self.motion is None else self.motion.spec(),
        )


def declared_contract_from_mapping(data: Any, where: str = "") -> DeclaredContract:
    """Read a declaration (a parsed YAML mapping); DeclaredContractError naming the key on any problem."""
    return from_mapping(DeclaredContract, data, where, error=DeclaredContractError)


def declared_contract_to_mapping(contract: DeclaredContract) -> dict[str, Any]:
    """Plain values of a declaration, in schema order, ready for ``yaml.safe_dump(sort_keys=False)``."""
    plain: dict[str, Any] = to_plain(contract)  # a dataclass's plain form is a dict
    return plain


def declare_from_policy_spec(spec: PolicySpec, *, source: str) -> DeclaredContract:
    """The declaration of an existing PolicySpec (our own exports): every figure listed, none from the variant,
    so that importing it back gives the same spec (the round trip the tests run)."""
    r, a = spec.robot, spec.action
    clock = spec.gait_clock
    return DeclaredContract(
        format=FORMAT,
        source=source,
        control_dt=spec.control_dt,
        physics_dt=spec.physics_dt,
        onnx=DeclaredOnnx(spec.onnx_input_name, spec.onnx_output_name),
        robot=DeclaredRobot(
            variant=r.variant,
            figures_from_variant=(),
            joint_names=r.joint_names,
            default_pos=r.default_pos,
            kp=r.kp,
            kd=r.kd,
            effort=r.effort,
            lower=r.lower,
            upper=r.upper,
            control_figures=r.control_figures,
        ),
        action=DeclaredAction(joint_names=a.joint_names, scale=list(a.scale), offset=list(a.offset), clip=a.clip),
        observation=DeclaredObservation(
            history_layout=spec.obs.history_layout,
            terms=tuple(
                DeclaredTerm(
                    name=t.name,
                    source_name=t.name,
                    scale=list(t.scale) if isinstance(t.scale, tuple) else t.scale,
                    clip=t.clip,
                    history_length=t.history_length,
                )
                for t in spec.obs.terms
            ),
        ),
        gait_clock=None
        if clock is None
        else DeclaredGaitClock(clock.period_s, clock.start_phase, clock.stand_phase, clock.stand_below),
        motion=None if spec.motion is None else DeclaredMotion(*dataclasses.astuple(spec.motion)),
        reference=None if spec.onnx_reference is None else _declared_reference(spec.onnx_reference),
        commands=dict(spec.extra.get("declared_contract", {}).get("commands", {})),
    )


def _declared_reference(r: OnnxReferenceSpec) -> DeclaredReference:
    return DeclaredReference(
        time_step_input=r.time_step_input,
        outputs=DeclaredReferenceOutputs(r.joint_pos_output, r.joint_vel_output, r.body_pos_output, r.body_quat_output),
        body_names=r.body_names,
        anchor_body=r.anchor_body,
        num_frames=r.num_frames,
        start_step=r.start_step,
        pairing=r.pairing,
        past_end=r.past_end,
        heading=r.heading,
    )
