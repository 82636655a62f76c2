"""The onnxruntime side of a policy: the session opened and checked, its metadata read, its buffers bound once.

Everything that touches onnxruntime lives here: the session options (one thread, no spinning), opening the file's
bytes into a session (PolicyLoadError when it is not a usable ONNX model), the g1stack PolicySpec read from its
metadata, the input/output types checked against the contract, the io_binding of the runtime's own buffers, and the
one onnxruntime internal the tick calls (``bound_runner``).

Inference uses ``io_binding`` with the observation and action buffers bound once: measured on the 2-core dev
machine, it costs 4.2 µs per call for the standing policy against 7.2 µs for ``session.run`` (17.4 against 20.5 µs
for a 154→512→256→128→29 ELU MLP), and unlike ``run`` it allocates no output array per call.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import onnxruntime as ort

from g1stack.contract.errors import ContractMismatch, MetadataError
from g1stack.contract.metadata import METADATA_KEY_SPEC, policy_spec_from_metadata
from g1stack.contract.policy_spec import PolicySpec
from g1stack.deploy.errors import PolicyLoadError
from g1stack.deploy.policy_runtime.files import read_capped

MAX_POLICY_BYTES = 64 << 20
"""Largest policy file ``PolicyRuntime.load`` reads by default, bytes (64 MiB: a BeyondMimic-sized MLP is ~1 MiB;
reading a 300 MB file held the interpreter lock for most of a second). ``policy.max_bytes`` in the deploy profile."""

BoundRun = Callable[[object, None], object]
"""Runs a bound session once: ``run(binding, None)`` (the binding, no run options)."""


def session_options() -> ort.SessionOptions:
    """The options of every policy session: one thread, sequential, no busy-waiting, errors-only logging."""
    options = ort.SessionOptions()
    # One thread, sequential: the daemon pins its own thread; an onnxruntime pool would compete with it for the core.
    options.intra_op_num_threads = 1
    options.inter_op_num_threads = 1
    options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    options.add_session_config_entry("session.intra_op.allow_spinning", "0")  # never busy-wait
    options.add_session_config_entry("session.inter_op.allow_spinning", "0")
    options.log_severity_level = 3  # errors only: a warning printed from inside a tick is I/O
    return options


def read_policy_bytes(path: Path, max_bytes: int = MAX_POLICY_BYTES) -> bytes:
    """The policy file's bytes (``files.read_capped``); PolicyLoadError for an empty file."""
    data = read_capped(path, max_bytes)
    if not data:
        raise PolicyLoadError(path, "the file is empty (0 bytes): an interrupted copy or export?")
    return data


def open_session(data: bytes, path: Path) -> ort.InferenceSession:
    """An onnxruntime CPU session of the model ``data`` (read from ``path``); PolicyLoadError when it cannot load."""
    try:
        return ort.InferenceSession(data, sess_options=session_options(), providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime raises its own Exception subclasses (InvalidProtobuf, Fail, InvalidGraph…)
        detail = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        kind = type(exc).__name__
        why = (
            "the file is corrupt, truncated or not an ONNX model"
            if kind in ("InvalidProtobuf", "NoModel")
            else "the graph is invalid"
        )
        raise PolicyLoadError(
            path, f"onnxruntime cannot load it ({kind}: {detail[:300]}); {why} ({len(data)} bytes)"
        ) from None


def read_spec(session: ort.InferenceSession, path: Path) -> PolicySpec:
    """The g1stack PolicySpec in the session's model metadata; PolicyLoadError when absent or unreadable."""
    props = dict(session.get_modelmeta().custom_metadata_map)
    if METADATA_KEY_SPEC not in props:
        raise PolicyLoadError(
            path,
            f"no g1stack PolicySpec in the ONNX metadata: was it exported by g1stack? "
            f"(metadata keys present: {sorted(props)})",
        )
    try:
        return policy_spec_from_metadata(props)
    except MetadataError as exc:
        raise PolicyLoadError(path, f"its g1stack PolicySpec metadata is unreadable: {exc}") from None


def read_policy_spec(path: str | Path) -> PolicySpec:
    """The PolicySpec inside an ONNX policy, without checking it against anything (for ``info``-style commands).

    PolicyLoadError when the file or its metadata cannot be read.
    """
    path = Path(path)
    return read_spec(open_session(read_policy_bytes(path), path), path)


def io_type_mismatches(spec: PolicySpec, session: ort.InferenceSession) -> list[ContractMismatch]:
    """The contract's observation input and action output against the graph's: float32, batch 1 (or dynamic)."""
    out = []
    for kind, values, name, field in (
        ("input", session.get_inputs(), spec.onnx_input_name, "obs"),
        ("output", session.get_outputs(), spec.onnx_output_name, "action"),
    ):
        for v in values:
            if v.name != name:
                continue
            if v.type != "tensor(float)":
                out.append(ContractMismatch(field, f"ONNX {kind} {name!r} is {v.type}, the contract says float32"))
            batch = v.shape[0] if v.shape else None
            if isinstance(batch, int) and batch != 1:
                out.append(
                    ContractMismatch(field, f"ONNX {kind} {name!r} has a fixed batch of {batch}; deploy runs batch 1")
                )
    return out


def bind_io(
    session: ort.InferenceSession,
    spec: PolicySpec,
    obs: np.ndarray,
    raw: np.ndarray,
    time_step: np.ndarray | None,
) -> tuple[ort.IOBinding, dict[str, np.ndarray]]:
    """Bind the runtime's buffers once: onnxruntime reads ``obs`` (1, obs.dim) float32 and writes ``raw``
    (1, num_actions) float32 in place.

    A graph reference (``spec.onnx_reference``): ``time_step`` (1, 1) is bound as its time-step input, and its
    reference outputs land in bound float32 buffers, returned by output name (joint outputs (1, J), body outputs
    (1, B, 3) and (1, B, 4)) instead of arrays allocated per call. Returns (binding, those buffers; empty otherwise).
    """
    binding = session.io_binding()
    binding.bind_ortvalue_input(spec.onnx_input_name, ort.OrtValue.ortvalue_from_numpy(obs))
    binding.bind_ortvalue_output(spec.onnx_output_name, ort.OrtValue.ortvalue_from_numpy(raw))
    outputs: dict[str, np.ndarray] = {}
    ref = spec.onnx_reference
    if ref is not None and time_step is not None:
        binding.bind_ortvalue_input(ref.time_step_input, ort.OrtValue.ortvalue_from_numpy(time_step))
        j, b = spec.robot.num_joints, len(ref.body_names)
        for name, shape in (
            (ref.joint_pos_output, (1, j)),
            (ref.joint_vel_output, (1, j)),
            (ref.body_pos_output, (1, b, 3)),
            (ref.body_quat_output, (1, b, 4)),
        ):
            outputs[name] = np.zeros(shape, dtype=np.float32)
            binding.bind_ortvalue_output(name, ort.OrtValue.ortvalue_from_numpy(outputs[name]))
    return binding, outputs


def bound_runner(session: ort.InferenceSession, binding: ort.IOBinding) -> tuple[BoundRun, object]:
    """The cheapest call that runs ``session`` on ``binding``, and the binding object it takes: ``run(bound, None)``.

    The C++ call behind InferenceSession.run_with_iobinding: its Python wrapper only adds WebGPU graph-capture
    checks, which do not apply to the CPU provider (~1 µs per tick). The public method where an onnxruntime version
    lacks these internals.
    """
    sess, bound = getattr(session, "_sess", None), getattr(binding, "_iobinding", None)
    if sess is not None and bound is not None and callable(getattr(sess, "run_with_iobinding", None)):
        run: BoundRun = sess.run_with_iobinding
        return run, bound
    else:  # pragma: no cover - other onnxruntime versions
        return (lambda bound_binding, _options: session.run_with_iobinding(bound_binding)), binding
