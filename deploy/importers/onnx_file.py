"""Reading a foreign ONNX file's interface and metadata, and writing it back with a PolicySpec embedded.

Only ``metadata_props`` changes: the graph, its initialisers and its opset are written back as they were parsed, so
the imported policy computes exactly what the source did (the tests compare the two graphs' bytes).
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from g1stack.contract.metadata import policy_spec_to_metadata
from g1stack.contract.policy_spec import PolicySpec
from g1stack.deploy.errors import PolicyImportError

if TYPE_CHECKING:
    import onnx

MAX_SOURCE_BYTES = 256 << 20
"""Largest source file read, bytes (holosoma's tracking exports with baked-in motions are ~3 MB)."""


@dataclass(frozen=True)
class SourcePolicy:
    """A foreign ONNX file as read: its bytes' sha256, graph interface and string metadata."""

    path: Path
    sha256: str
    inputs: dict[str, tuple[int | str, ...]]
    """Graph input name → shape (ints, or the symbolic name of a free dimension)."""
    outputs: dict[str, tuple[int | str, ...]]
    metadata: dict[str, str]
    model: onnx.ModelProto
    """The parsed model."""


def _shape(value_info: onnx.ValueInfoProto) -> tuple[int | str, ...]:
    return tuple(d.dim_value if d.HasField("dim_value") else d.dim_param for d in value_info.type.tensor_type.shape.dim)


def read_source(path: str | os.PathLike[str]) -> SourcePolicy:
    """Parse ``path`` once (the bytes hashed are the bytes parsed); PolicyImportError on anything unreadable."""
    import onnx

    p = Path(path)
    try:
        size = p.stat().st_size
        if size > MAX_SOURCE_BYTES:
            raise PolicyImportError(f"{p}: {size} bytes, more than the {MAX_SOURCE_BYTES} an importable file may have")
        raw = p.read_bytes()
    except OSError as exc:
        raise PolicyImportError(f"{p}: cannot read it ({exc.strerror or exc})") from None
    try:
        model = onnx.load_from_string(raw)
    except Exception as exc:  # onnx raises DecodeError and others for a file that is not a model
        raise PolicyImportError(f"{p}: not an ONNX model ({type(exc).__name__}: {exc})") from None
    initialisers = {i.name for i in model.graph.initializer}
    return SourcePolicy(
        path=p,
        sha256=hashlib.sha256(raw).hexdigest(),
        inputs={i.name: _shape(i) for i in model.graph.input if i.name not in initialisers},
        outputs={o.name: _shape(o) for o in model.graph.output},
        metadata={m.key: m.value for m in model.metadata_props},
        model=model,
    )


_PASS_THROUGH = frozenset({"Identity", "Reshape", "Squeeze", "Unsqueeze", "Flatten", "Cast"})
"""Ops between the bounding op and the graph output that keep its values."""


def output_bound(source: SourcePolicy, output: str) -> str | None:
    """What the graph itself says about the range of ``output``, in words (None when nothing does): the op that
    produces it, looked through reshapes — ``Tanh`` (−1, 1), ``Sigmoid`` (0, 1), ``Clip`` with constant bounds, or
    ``Mul`` of such a value by a constant (a scale baked into the network)."""
    from onnx import numpy_helper

    graph = source.model.graph
    producers = {o: n for n in graph.node for o in n.output}
    constants = {i.name: numpy_helper.to_array(i) for i in graph.initializer}
    for n in graph.node:
        if n.op_type == "Constant" and n.attribute:
            constants[n.output[0]] = numpy_helper.to_array(n.attribute[0].t)

    def scalar(name: str) -> float | None:
        value = constants.get(name)
        return float(value.reshape(-1)[0]) if value is not None and value.size == 1 else None

    def describe(name: str, depth: int = 0) -> str | None:
        node = producers.get(name)
        if node is None or depth > 8:
            return None
        if node.op_type in _PASS_THROUGH:
            return describe(node.input[0], depth + 1)
        if node.op_type == "Tanh":
            return "the graph ends in Tanh, so raw actions lie in (-1, 1)"
        if node.op_type == "Sigmoid":
            return "the graph ends in Sigmoid, so raw actions lie in (0, 1)"
        if node.op_type == "Clip":
            bounds = [scalar(i) if i else None for i in list(node.input[1:3]) + [""] * (3 - len(node.input))][:2]
            if any(b is not None for b in bounds):
                return f"the graph clips its output to [{bounds[0]}, {bounds[1]}]"
        if node.op_type == "Mul" and len(node.input) == 2:
            for value, other in ((node.input[0], node.input[1]), (node.input[1], node.input[0])):
                factor, inner = scalar(value), describe(other, depth + 1)
                if factor is not None and inner is not None:
                    return f"{inner}, then multiplies it by {factor:g} (a scale baked into the network)"
        return None

    return describe(output)


def write_imported(source: SourcePolicy, spec: PolicySpec, out: str | os.PathLike[str]) -> Path:
    """Write ``source``'s graph with ``spec`` as its only metadata into ``out`` (atomically); returns the path.

    The source's own metadata is dropped from the copy (it is the source's; its sha256 is in spec.extra), so deploy
    reads exactly one contract."""
    import onnx

    model = onnx.ModelProto()
    model.CopyFrom(source.model)
    del model.metadata_props[:]
    for key, value in policy_spec_to_metadata(spec).items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    target = Path(out)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(f".{target.name}.tmp")
    try:
        tmp.write_bytes(model.SerializeToString())
        os.replace(tmp, target)
    finally:
        tmp.unlink(missing_ok=True)
    return target
