"""Every observation term's compiled form against its numpy function, bit for bit, over the whole registry.

A term declares its compiled form next to its numpy function (``ObsTermDef.compiled``, contract/obs_terms.py);
deploy builds its compiled observation (``kernels.observation``) from those declarations. Here every registered term
with a compiled form is fed seeded random valid inputs (``SAMPLERS``: one entry per ObsInputs field) and its raw
values from the kernel (a float64 output: unrounded, no clip, no scale) must equal the numpy function's, batched and
at N = 1, bit for bit. A declared op no kernel implements, a kernel op no term declares, or a term whose compiled
form deploy cannot build from its declaration (an input it cannot place, an input without a sampler) fails.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from g1stack.contract import obs_terms
from g1stack.contract.obs_terms import (
    COMPILED_OPS,
    INPUT_SHAPES,
    OBS_TERMS,
    CompiledForm,
    ObsInputs,
    ObsTermDef,
    TermContext,
    term_spec,
)
from g1stack.contract.policy_spec import ObsSpec
from g1stack.deploy import kernels
from g1stack.deploy.policy_runtime import input_layout, tabulate, tabulated_columns
from g1stack.deploy.policy_runtime.fast_obs import fast_obs_program

pytestmark = pytest.mark.skipif(not kernels.AVAILABLE, reason="numba is not installed")

J, A = 29, 23  # joints ≠ actions, so a term sized by the wrong rule fails
N = 400
CTX = TermContext(J, A, np.random.default_rng(1).normal(0.0, 0.5, J))


def _quat(rng: np.random.Generator, n: int) -> np.ndarray:
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[::2] = q[::2].astype(np.float32)  # half not exactly unit (|q|² − 1 ~ 1e-7), as float32 IMUs and clips are
    return q


Sampler = Callable[[np.random.Generator, int], np.ndarray]

SAMPLERS: dict[str, Sampler] = {
    "joint_pos": lambda rng, n: rng.normal(0.0, 0.8, (n, J)),
    "joint_vel": lambda rng, n: rng.normal(0.0, 4.0, (n, J)),
    "base_quat_wxyz": _quat,
    "base_ang_vel": lambda rng, n: rng.normal(0.0, 2.0, (n, 3)),
    "base_lin_vel": lambda rng, n: rng.normal(0.0, 1.0, (n, 3)),
    "last_action": lambda rng, n: rng.normal(0.0, 1.5, (n, A)).astype(np.float32),  # the raw network output
    "velocity_command": lambda rng, n: rng.uniform(-1.5, 1.5, (n, 3)),
    "phase": lambda rng, n: rng.uniform(0.0, 1.0, n),
    "gait_phase": lambda rng, n: rng.uniform(-np.pi, np.pi, (n, 2)),
    "motion_joint_pos": lambda rng, n: rng.normal(0.0, 0.8, (n, J)),
    "motion_joint_vel": lambda rng, n: rng.normal(0.0, 4.0, (n, J)),
    "motion_anchor_pos_w": lambda rng, n: rng.normal(0.0, 1.0, (n, 3)),
    "motion_anchor_quat_w": _quat,
    "robot_anchor_pos_w": lambda rng, n: rng.normal(0.0, 1.0, (n, 3)),
    "robot_anchor_quat_w": _quat,
}
"""Random valid values of every ObsInputs field, (n, …) in the shapes of INPUT_SHAPES."""

COMPILED = sorted(name for name, term in OBS_TERMS.items() if term.compiled is not None)


def _samples(seed: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {name: SAMPLERS[name](rng, N) for name in INPUT_SHAPES}


def _compiled_raw(term: ObsTermDef, values: dict[str, np.ndarray]) -> np.ndarray:
    """The term's raw values from kernels.observation, one call per sample. Shape: (N, size)."""
    obs = ObsSpec((term_spec(term.name, num_joints=J, num_actions=A),))
    tabulated, width = tabulated_columns(obs, J, A)
    layout = input_layout(J, width)
    places = {name: at for name, at in layout.items() if name in INPUT_SHAPES}
    # The robot anchor in its own slot (the torso's), so it differs from the IMU's; flag bit 2 off: the kernel
    # leaves it as written.
    places["robot_anchor_quat_w"] = layout["torso_anchor_quat_w"]
    motion = 2 * J + 10
    program = fast_obs_program(obs, CTX.default_pos, places, {n: motion + c for n, c in tabulated.items()})
    assert program is not None, (
        f"deploy cannot build term {term.name!r}'s compiled form {term.compiled} from its declaration: an op "
        f"kernels.OBS_OPS lacks, or an input input_layout does not place"
    )
    prog, const, flags = program
    assert flags == 0  # no clip, no scale: the raw value
    size = term.size_for(J, A)
    # Each sample's whole inputs buffer, every placed field at its offset; the motion row goes through the table,
    # the state through the kernel's own gather (index = identity), the rest is left where it is written.
    images = np.zeros((N, 2 * J + 10 + width + 4))
    for name, at in places.items():
        v = values[name].reshape(N, -1)
        images[:, at : at + v.shape[1]] = v
    table = images[:, motion : motion + width].copy()
    tabulate(table, tabulated, CTX, J)
    index, waist = np.arange(J, dtype=np.int64), np.full(3, -1, dtype=np.int64)
    inp, out = np.zeros(images.shape[1]), np.zeros((N, size))
    for i in range(N):
        inp[:] = images[i]
        inp[motion : motion + width] = 0.0  # written by the kernel, from the table row i
        last_action = values["last_action"][i : i + 1].copy()
        q, dq = values["joint_pos"][i].copy(), values["joint_vel"][i].copy()
        quat, gyro = values["base_quat_wxyz"][i].copy(), values["base_ang_vel"][i].copy()
        kernels.observation(q, dq, quat, gyro, 1, index, inp, table, i, last_action, prog, const, flags, waist,
                            out[i : i + 1])  # fmt: skip
    return out


def _assert_bits(kind: str, name: str, got: np.ndarray, want: np.ndarray) -> None:
    assert got.dtype == want.dtype == np.float64 and got.shape == want.shape
    same = got.view(np.uint64) == want.view(np.uint64)
    if not same.all():
        row, col = np.argwhere(~same)[0]
        raise AssertionError(
            f"term {name!r}: the {kind} differs from the numpy function in {int((~same).sum())} of {same.size} "
            f"values, first at sample {row} element {col}: {got[row, col]!r} against {want[row, col]!r}"
        )


def _check_term(term: ObsTermDef, seed: int) -> None:
    missing = sorted(set(term.requires) - set(SAMPLERS))
    assert not missing, f"term {term.name!r} reads {missing}: add a sampler for each to SAMPLERS"
    values = _samples(seed)
    size = term.size_for(J, A)
    batched = np.zeros((N, size))
    term.fn(ObsInputs(**{name: values[name] for name in term.requires}), CTX, batched)
    single = np.zeros((N, size))
    for i in range(N):  # N = 1, deploy's ObsBuilder path (the *_floats fast paths)
        term.fn(ObsInputs(**{name: values[name][i : i + 1] for name in term.requires}), CTX, single[i : i + 1])
    _assert_bits("numpy function at N = 1", term.name, single, batched)
    _assert_bits("compiled form", term.name, _compiled_raw(term, values), batched)


# -- the registry --------------------------------------------------------------------------------------------------


def test_every_input_has_a_sampler() -> None:
    assert set(SAMPLERS) == set(INPUT_SHAPES)


def test_every_op_has_a_kernel_and_every_kernel_a_term() -> None:
    assert set(kernels.OBS_OPS) == set(COMPILED_OPS), "an op declared in contract without a kernel, or vice versa"
    declared = {term.compiled.op for term in OBS_TERMS.values() if term.compiled is not None}
    assert declared == set(COMPILED_OPS), f"ops no registered term declares: {sorted(set(COMPILED_OPS) - declared)}"
    # Every opcode kernels.observation implements is reached by some registered term's program.
    used = set()
    for name in COMPILED:
        obs = ObsSpec((term_spec(name, num_joints=J, num_actions=A),))
        tabulated, width = tabulated_columns(obs, J, A)
        places = dict(input_layout(J, width), robot_anchor_quat_w=2 * J)
        program = fast_obs_program(obs, CTX.default_pos, places, {n: 2 * J + 10 + c for n, c in tabulated.items()})
        assert program is not None, name
        used |= set(program[0][:, 0].tolist())
    assert used == set(kernels.OBS_OPCODES), f"opcodes no term reaches: {sorted(set(kernels.OBS_OPCODES) - used)}"


@pytest.mark.parametrize("name", COMPILED)
def test_compiled_form_equals_the_numpy_function_bit_for_bit(name: str) -> None:
    _check_term(OBS_TERMS[name], seed=sum(map(ord, name)))


# -- the test has teeth --------------------------------------------------------------------------------------------


def test_a_compiled_form_deploy_cannot_build_fails(monkeypatch: pytest.MonkeyPatch) -> None:
    # base_lin_vel has no place in deploy's inputs buffer (no estimator fills it).
    term = ObsTermDef("lin_vel_copy", OBS_TERMS["base_lin_vel"].fn, 3, ("base_lin_vel",), "m/s", "test",
                      compiled=CompiledForm("copy", ("base_lin_vel",)))  # fmt: skip
    monkeypatch.setitem(obs_terms._REGISTRY, term.name, term)
    with pytest.raises(AssertionError, match="cannot build term 'lin_vel_copy'"):
        _check_term(term, seed=0)


def test_a_compiled_form_that_computes_something_else_fails(monkeypatch: pytest.MonkeyPatch) -> None:
    # joint_pos − default_pos declared as a plain copy of joint_pos.
    base = OBS_TERMS["joint_pos_rel"]
    term = ObsTermDef("wrong_rel", base.fn, "num_joints", ("joint_pos",), "rad", "test",
                      compiled=CompiledForm("copy", ("joint_pos",)))  # fmt: skip
    monkeypatch.setitem(obs_terms._REGISTRY, term.name, term)
    with pytest.raises(AssertionError, match="'wrong_rel': the compiled form differs"):
        _check_term(term, seed=0)


def test_a_declaration_names_a_known_op_and_the_terms_inputs() -> None:
    fn = OBS_TERMS["joint_vel"].fn
    with pytest.raises(ValueError, match="compiled op 'fused' not in"):
        ObsTermDef("x", fn, "num_joints", ("joint_vel",), "rad/s", "x", compiled=CompiledForm("fused", ("joint_vel",)))
    with pytest.raises(ValueError, match="compiled form reads"):
        ObsTermDef("x", fn, "num_joints", ("joint_vel",), "rad/s", "x", compiled=CompiledForm("copy", ("joint_pos",)))
    with pytest.raises(ValueError, match="a tabulated op reads only"):
        ObsTermDef(
            "x", fn, "num_joints", ("joint_vel",), "rad/s", "x", compiled=CompiledForm("tabulated", ("joint_vel",))
        )
    with pytest.raises(TypeError):
        ObsTermDef("x", fn, "num_joints", ("joint_vel",), "rad/s", "x")  # type: ignore[call-arg]  # compiled= is required
