"""PolicySpec ↔ JSON ↔ ONNX metadata: bit-exact round trips and a precise error for every kind of bad metadata."""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import re
import struct
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from g1stack.contract import (
    CONTRACT_VERSION,
    METADATA_KEY_SPEC,
    METADATA_KEY_VERSION,
    ActionSpec,
    MetadataError,
    MotionRef,
    ObsSpec,
    ObsTermSpec,
    PolicySpec,
    RobotContract,
    RobotSpec,
    policy_spec_from_dict,
    policy_spec_from_json,
    policy_spec_from_metadata,
    policy_spec_to_dict,
    policy_spec_to_json,
    policy_spec_to_metadata,
)


def bits(value: Any) -> Any:
    """A structure equal for two values only if they are identical bit for bit (floats by hex, -0.0 ≠ 0.0)."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return (type(value).__name__, {f.name: bits(getattr(value, f.name)) for f in dataclasses.fields(value)})
    if isinstance(value, float):
        return ("float", struct.pack("<d", value))
    if isinstance(value, np.ndarray):
        return ("ndarray", value.dtype.str, value.shape, value.tobytes())
    if isinstance(value, dict):
        return ("dict", [(k, bits(v)) for k, v in value.items()])
    if isinstance(value, (list, tuple)):
        return (type(value).__name__, [bits(v) for v in value])
    return (type(value).__name__, value)


# -- round trips -------------------------------------------------------------------------------------------------


def test_metadata_keys_and_document_shape(bm_policy: PolicySpec) -> None:
    props = policy_spec_to_metadata(bm_policy)
    assert set(props) == {METADATA_KEY_SPEC, METADATA_KEY_VERSION}
    assert props[METADATA_KEY_VERSION] == str(CONTRACT_VERSION) == "2"
    doc = json.loads(props[METADATA_KEY_SPEC])
    assert next(iter(doc)) == "contract_version"
    assert doc["robot"]["joint_names"][3] == "left_knee_joint"
    assert doc["obs"]["terms"][0] == {
        "name": "motion_joint_pos",
        "size": 29,
        "scale": 1.0,
        "clip": None,
        "noise": 0.0,
        "history_length": 1,
    }
    assert doc["motion"]["sha256"] == "0123456789abcdef" * 4
    assert doc["extra"] == {"command_names": ["motion"], "run": {"iteration": 30000, "lr": 0.001}}


def test_round_trip_is_bit_exact_for_the_g1_figures(bm_policy: PolicySpec) -> None:
    back = policy_spec_from_metadata(policy_spec_to_metadata(bm_policy))
    assert back == bm_policy
    assert bits(back) == bits(bm_policy)
    # The derived gains (kp = J·ω²) carry ~16 significant digits that 3-decimal CSV metadata would lose.
    assert back.robot.kp[3] == bm_policy.robot.kp[3]
    assert f"{back.robot.kp[3]:.3f}" != repr(back.robot.kp[3])


def test_float32_origin_values_and_signed_zero_survive(
    policy_factory: Callable[..., PolicySpec], g1: RobotSpec
) -> None:
    f32 = np.float32(0.1)  # 0.100000001490116119384765625 exactly
    action = ActionSpec.from_robot_spec(g1)
    action = dataclasses.replace(action, scale=(f32, *action.scale[1:]), offset=(-0.0, *action.offset[1:]))
    spec = policy_factory(g1, action=action)
    back = policy_spec_from_json(policy_spec_to_json(spec))
    assert back.action.scale[0] == float(f32)
    assert np.float32(back.action.scale[0]) == f32
    assert math.copysign(1.0, back.action.offset[0]) == -1.0
    assert bits(back) == bits(spec)


def test_json_is_deterministic_and_ascii(bm_policy: PolicySpec) -> None:
    spec = dataclasses.replace(bm_policy, extra={"note": "Gelenk München ✓"})
    text = policy_spec_to_json(spec)
    assert text == policy_spec_to_json(policy_spec_from_json(text))
    assert text.isascii()
    assert policy_spec_from_json(text).extra["note"] == "Gelenk München ✓"


# Arbitrary finite float64 values, float32-origin values among them; -0.0 and subnormals included.
finite = st.one_of(
    st.floats(allow_nan=False, allow_infinity=False),
    st.floats(allow_nan=False, allow_infinity=False, width=32),
)
nonneg = finite.map(abs)
positive = finite.map(abs).filter(lambda x: x > 0.0)
names = st.text(min_size=1, max_size=6)
motion_ids = st.text(
    st.characters(exclude_categories=("Cc", "Cs"), exclude_characters="/\\"), min_size=1, max_size=6
).filter(lambda s: not s.startswith("."))
"""Plain file stems, the only motion ids a PolicySpec accepts (no folders, no leading '.', no control characters)."""
json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | finite | st.text(max_size=6),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=4), inner, max_size=3),
    max_leaves=8,
)


@st.composite
def policy_specs(draw: st.DrawFn) -> PolicySpec:
    joints = draw(st.lists(names, min_size=1, max_size=5, unique=True))
    n = len(joints)
    lows_highs = [sorted(draw(st.lists(finite, min_size=2, max_size=2, unique=True))) for _ in range(n)]
    robot = RobotContract(
        variant=draw(names),
        mode_machine=draw(st.integers(0, 2**31)),
        joint_names=tuple(joints),
        default_pos=tuple(draw(finite) for _ in range(n)),
        kp=tuple(draw(nonneg) for _ in range(n)),
        kd=tuple(draw(nonneg) for _ in range(n)),
        effort=tuple(draw(nonneg) for _ in range(n)),
        lower=tuple(lo for lo, _ in lows_highs),
        upper=tuple(hi for _, hi in lows_highs),
    )
    frame_major = draw(st.booleans())
    common_history = draw(st.integers(1, 3))
    terms = []
    for name in draw(st.lists(names, min_size=1, max_size=4, unique=True)):
        size = draw(st.integers(1, 4))
        per_element = draw(st.booleans())
        terms.append(
            ObsTermSpec(
                name=name,
                size=size,
                scale=tuple(draw(finite) for _ in range(size)) if per_element else draw(finite),
                clip=draw(st.none() | positive),
                noise=draw(nonneg),
                history_length=common_history if frame_major else draw(st.integers(1, 3)),
            )
        )
    obs = ObsSpec(tuple(terms), history_layout="frame_major" if frame_major else "term_major")
    action_joints = draw(st.permutations(joints))[: draw(st.integers(1, n))]
    a = len(action_joints)
    action = ActionSpec(
        joint_names=tuple(action_joints),
        scale=tuple(draw(finite) for _ in range(a)),
        offset=tuple(draw(finite) for _ in range(a)),
        kp=tuple(draw(nonneg) for _ in range(a)),
        kd=tuple(draw(nonneg) for _ in range(a)),
        clip=draw(st.none() | positive),
    )
    motion = draw(
        st.none()
        | st.builds(
            MotionRef,
            id=motion_ids,
            sha256=st.text("0123456789abcdef", min_size=64, max_size=64),
            fps=positive,
            num_frames=st.integers(1, 10**6),
            anchor_body=st.text(max_size=6),
            source=st.text(max_size=6),
        )
    )
    physics_dt = draw(st.floats(1e-5, 0.1))
    return PolicySpec(
        robot=robot,
        obs=obs,
        action=action,
        control_dt=physics_dt * draw(st.integers(1, 10)),
        physics_dt=physics_dt,
        g1stack_version=draw(names),
        motion=motion,
        onnx_input_name=draw(names),
        onnx_output_name=draw(names),
        extra=draw(st.dictionaries(st.text(max_size=4), json_values, max_size=3)),
    )


@settings(max_examples=150, deadline=None)
@given(spec=policy_specs())
def test_round_trip_through_metadata_is_bit_exact(spec: PolicySpec) -> None:
    props = policy_spec_to_metadata(spec)
    assert all(isinstance(v, str) for v in props.values())
    back = policy_spec_from_metadata(props)
    assert bits(back) == bits(spec)
    assert policy_spec_to_metadata(back) == props


# -- errors ------------------------------------------------------------------------------------------------------


@pytest.fixture
def doc(bm_policy: PolicySpec) -> dict[str, Any]:
    return copy.deepcopy(policy_spec_to_dict(bm_policy))


def _fails(doc: dict[str, Any]) -> MetadataError:
    with pytest.raises(MetadataError) as info:
        policy_spec_from_json(json.dumps(doc))
    return info.value


def test_malformed_json_names_line_and_column(bm_policy: PolicySpec) -> None:
    text = json.dumps(policy_spec_to_dict(bm_policy), indent=1)
    broken = text.replace('"kp": [', '"kp": [,', 1)
    line = broken[: broken.index('"kp": [,')].count("\n") + 1
    props = {METADATA_KEY_VERSION: "1", METADATA_KEY_SPEC: broken}
    with pytest.raises(MetadataError, match=rf"'g1stack.policy_spec' is not valid JSON: .* at line {line}, column \d+"):
        policy_spec_from_metadata(props)
    with pytest.raises(MetadataError, match="is not valid JSON: Expecting value at line 1, column 1"):
        policy_spec_from_json("")


@pytest.mark.parametrize(
    ("path", "field"),
    [
        (("robot", "kp"), "robot.kp"),
        (("control_dt",), "control_dt"),
        (("obs", "terms", 1, "noise"), "obs.terms[1].noise"),
        (("action", "target_type"), "action.target_type"),
        (("motion", "sha256"), "motion.sha256"),
        (("extra",), "extra"),
        (("contract_version",), "contract_version"),
    ],
)
def test_missing_key_names_the_dotted_field(doc: dict[str, Any], path: tuple, field: str) -> None:
    parent = doc
    for key in path[:-1]:
        parent = parent[key]
    del parent[path[-1]]
    err = _fails(doc)
    assert err.field == field
    assert str(err) == f"{field}: missing"


def _assert_fails_at(doc: dict[str, Any], path: tuple, value: Any, field: str, match: str) -> None:
    """``doc`` with ``value`` written at ``path`` (keys, indices) fails naming ``field``, ``match`` in its message."""
    parent = doc
    for key in path[:-1]:
        parent = parent[key]
    parent[path[-1]] = value
    err = _fails(doc)
    assert err.field == field
    assert match in err.message


@pytest.mark.parametrize(
    ("path", "value", "field", "match"),
    [
        (("robot", "kp", 3), "99.1", "robot.kp[3]", 'expected a number, got a string "99.1"'),
        (("robot", "mode_machine"), 5.0, "robot.mode_machine", "expected an integer, got a number 5.0"),
        (("robot", "joint_names", 0), 7, "robot.joint_names[0]", "expected a string, got an integer 7"),
        (("obs", "terms", 2, "size"), True, "obs.terms[2].size", "expected an integer, got a boolean true"),
        (("obs", "terms"), {}, "obs.terms", "expected an array, got an object"),
        (("action", "clip"), "none", "action.clip", "expected a number"),
        (("motion",), [], "motion", "expected a JSON object, got an array"),
        (("extra",), None, "extra", "expected a JSON object, got null"),
        (("physics_dt",), None, "physics_dt", "expected a number, got null"),
    ],
)
def test_wrong_type_names_the_field(doc: dict[str, Any], path: tuple, value: Any, field: str, match: str) -> None:
    _assert_fails_at(doc, path, value, field, match)


@pytest.mark.parametrize(
    ("path", "value", "field", "match"),
    [
        (("obs", "terms", 0, "size"), 0, "obs.terms[0].size", "must be >= 1, got 0"),
        (("obs", "terms", 4, "scale"), [1.0, 2.0], "obs.terms[4].scale", "must have 3 values, got 2"),
        (("obs", "history_layout"), "time_major", "obs.history_layout", "unknown layout"),
        (("action", "target_type"), "velocity", "action.target_type", "unknown target type 'velocity'"),
        (("action", "joint_names", 0), "tail_joint", "action.joint_names", "not in robot.joint_names"),
        (("control_dt",), 0.021, "control_dt", "integer multiple of the physics timestep"),
        (("motion", "fps"), -50.0, "motion.fps", "must be > 0"),
        (("robot", "lower", 0), 9.0, "robot.lower", "lower 9.0 must be below upper"),
    ],
)
def test_invalid_values_name_the_field(doc: dict[str, Any], path: tuple, value: Any, field: str, match: str) -> None:
    _assert_fails_at(doc, path, value, field, match)


def test_unknown_keys_are_refused_with_their_path(doc: dict[str, Any]) -> None:
    typo = copy.deepcopy(doc)
    typo["robot"]["kpp"] = typo["robot"]["kp"]
    err = _fails(typo)
    assert err.field == "robot.kpp"
    assert "unknown key" in err.message
    assert "'kp'" in err.message
    top = copy.deepcopy(doc)
    top["action_scale"] = 0.25
    assert _fails(top).field == "action_scale"
    term = copy.deepcopy(doc)
    term["obs"]["terms"][5]["bias"] = 0.0
    assert _fails(term).field == "obs.terms[5].bias"


def test_non_finite_numbers_in_json_are_refused_by_field(bm_policy: PolicySpec) -> None:
    text = policy_spec_to_json(bm_policy).replace('"control_dt":0.02', '"control_dt":NaN')
    with pytest.raises(MetadataError, match="must be finite, got nan") as info:
        policy_spec_from_json(text)
    assert info.value.field == "control_dt"
    text = policy_spec_to_json(bm_policy).replace('"lr":0.001', '"lr":Infinity')
    with pytest.raises(MetadataError, match="must be a finite number, got inf") as info:
        policy_spec_from_json(text)
    assert info.value.field == "extra.run.lr"


def test_duplicate_keys_are_refused(bm_policy: PolicySpec) -> None:
    text = policy_spec_to_json(bm_policy).replace('"physics_dt":0.005', '"physics_dt":0.005,"physics_dt":0.002')
    with pytest.raises(MetadataError, match="duplicate key 'physics_dt'"):
        policy_spec_from_json(text)


def test_a_document_that_is_not_an_object() -> None:
    with pytest.raises(MetadataError, match="expected a JSON object, got an array"):
        policy_spec_from_json("[1, 2]")
    with pytest.raises(MetadataError, match="must be a JSON string, got bytes"):
        policy_spec_from_json(b"{}")  # type: ignore[arg-type]


def test_newer_version_says_upgrade(doc: dict[str, Any], bm_policy: PolicySpec) -> None:
    newer = {**doc, "contract_version": CONTRACT_VERSION + 1, "a_field_from_the_future": {}}
    expected = r"policy was written by a newer g1stack \(contract v3, this is v2\); upgrade g1stack"
    with pytest.raises(MetadataError, match=expected) as info:
        policy_spec_from_dict(newer)
    assert info.value.field == "contract_version"
    # The version key is read before the JSON, so even a document this code cannot parse says "upgrade".
    with pytest.raises(MetadataError, match=expected):
        policy_spec_from_metadata({METADATA_KEY_VERSION: "3", METADATA_KEY_SPEC: "{not json for v2"})


def test_version_key_problems(bm_policy: PolicySpec) -> None:
    props = policy_spec_to_metadata(bm_policy)
    with pytest.raises(MetadataError, match="expected a decimal integer string, got 'one'") as info:
        policy_spec_from_metadata({**props, METADATA_KEY_VERSION: "one"})
    assert info.value.field == METADATA_KEY_VERSION
    doc = json.loads(props[METADATA_KEY_SPEC])
    doc["contract_version"] = 0
    with pytest.raises(MetadataError, match="must be >= 1, got 0"):
        policy_spec_from_metadata({METADATA_KEY_SPEC: json.dumps(doc)})
    # The version key is optional (the JSON carries it too), and must agree when present.
    assert policy_spec_from_metadata({METADATA_KEY_SPEC: props[METADATA_KEY_SPEC]}) == bm_policy


def test_missing_policy_key_lists_what_is_there() -> None:
    with pytest.raises(MetadataError, match=r"carries no g1stack policy contract .*\['joint_names', 'run_path'\]") as e:
        policy_spec_from_metadata({"run_path": "x/y", "joint_names": "a,b"})
    assert e.value.field == METADATA_KEY_SPEC


def test_writing_refuses_non_finite_values_naming_the_field(bm_policy: PolicySpec) -> None:
    # Construction already refuses NaN; bypass it to check the writer's own guard.
    spec = copy.copy(bm_policy)
    object.__setattr__(spec, "physics_dt", math.inf)
    with pytest.raises(MetadataError, match="must be finite, got inf") as info:
        policy_spec_to_metadata(spec)
    assert info.value.field == "physics_dt"
    robot = copy.copy(bm_policy.robot)
    object.__setattr__(robot, "kd", (*robot.kd[:2], math.nan, *robot.kd[3:]))
    spec = copy.copy(bm_policy)
    object.__setattr__(spec, "robot", robot)
    with pytest.raises(MetadataError) as info:
        policy_spec_to_json(spec)
    assert info.value.field == "robot.kd[2]"


def test_the_example_in_the_docs_is_a_valid_document() -> None:
    text = (Path(__file__).resolve().parents[2] / "docs" / "contract.md").read_text(encoding="utf-8")
    example = re.search(r"```json\n(.*?)```", text, re.DOTALL)
    assert example is not None
    spec = policy_spec_from_json(example.group(1))
    assert spec.robot.joint_names == ("left_hip_pitch_joint", "left_knee_joint")
    assert spec.obs.dim == 12
    assert policy_spec_from_json(policy_spec_to_json(spec)) == spec
