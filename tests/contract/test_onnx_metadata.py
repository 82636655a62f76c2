"""The PolicySpec survives a real ONNX file: written with onnx, read back through onnxruntime, bit-exactly."""

from __future__ import annotations

import dataclasses
import struct
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
from onnx import TensorProto, helper

from g1stack.contract import (
    METADATA_KEY_SPEC,
    ObsBuilder,
    PolicySpec,
    RobotSpec,
    check_policy_matches,
    policy_spec_from_metadata,
    policy_spec_to_metadata,
)


def _identity_model(spec: PolicySpec, width: int) -> onnx.ModelProto:
    """obs (batch, width) → actions (batch, width) via Identity; only its I/O names and metadata matter here."""
    graph = helper.make_graph(
        [helper.make_node("Identity", [spec.onnx_input_name], [spec.onnx_output_name])],
        "identity_policy",
        [helper.make_tensor_value_info(spec.onnx_input_name, TensorProto.FLOAT, ["batch", width])],
        [helper.make_tensor_value_info(spec.onnx_output_name, TensorProto.FLOAT, ["batch", width])],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8  # readable by every onnxruntime this project supports
    for key, value in policy_spec_to_metadata(spec).items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.checker.check_model(model)
    return model


def _float_bits(spec: PolicySpec) -> list[bytes]:
    """Every float of the spec, packed as float64, in field order."""
    found: list[bytes] = []

    def walk(value: object) -> None:
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            for f in dataclasses.fields(value):
                if not f.name.startswith("_"):
                    walk(getattr(value, f.name))
        elif isinstance(value, float):
            found.append(struct.pack("<d", value))
        elif isinstance(value, (list, tuple)):
            for v in value:
                walk(v)
        elif isinstance(value, dict):
            for v in value.values():
                walk(v)

    walk(spec)
    return found


def test_policy_spec_round_trips_through_an_onnx_file(bm_policy: PolicySpec, g1: RobotSpec, tmp_path: Path) -> None:
    # An awkward float32-origin scale and a negative zero, to prove nothing is re-rounded on the way.
    terms = list(bm_policy.obs.terms)
    terms[5] = dataclasses.replace(terms[5], scale=float(np.float32(0.25 / 3.0)))
    action = dataclasses.replace(bm_policy.action, offset=(-0.0, *bm_policy.action.offset[1:]))
    spec = dataclasses.replace(bm_policy, obs=dataclasses.replace(bm_policy.obs, terms=tuple(terms)), action=action)

    path = tmp_path / "policy.onnx"
    onnx.save(_identity_model(spec, spec.obs.dim), path)
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    props = session.get_modelmeta().custom_metadata_map
    assert METADATA_KEY_SPEC in props

    back = policy_spec_from_metadata(props)
    assert back == spec
    assert _float_bits(back) == _float_bits(spec)
    assert len(_float_bits(spec)) > 29 * 6

    # The same file also answers the deploy-time I/O check, and runs with an observation built from the spec.
    inputs = {i.name: i.shape for i in session.get_inputs()}
    outputs = {o.name: o.shape for o in session.get_outputs()}
    check_policy_matches(back, g1, control_dt=0.02, onnx_inputs=inputs, onnx_outputs=outputs | {"actions": ["b", 29]})
    obs = ObsBuilder.from_policy(back, 1).out
    (result,) = session.run([back.onnx_output_name], {back.onnx_input_name: obs})
    assert result.shape == (1, 160)
