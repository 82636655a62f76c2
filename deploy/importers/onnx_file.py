"""Reading a foreign ONNX file's interface and metadata, and writing it back with a PolicySpec embedded.

Only ``metadata_props`` changes: the graph, its initialisers and its opset are written back as they were parsed, so
the imported policy computes exactly what the source did (the tests compare the two graphs' bytes).
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path

from g1stack.contract.metadata import policy_spec_to_metadata
from g1stack.contract.policy_spec import PolicySpec
from g1stack.deploy.errors import PolicyImportError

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
    model: object
    """The parsed onnx.ModelProto."""


def _shape(value_info) -> tuple[int | str, ...]:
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
