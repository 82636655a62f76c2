"""``import_policy``: a foreign ONNX file + a declared contract → a g1stack policy file.

1. Read the source once (:mod:`.onnx_file`), and let the stack's module infer what its metadata states.
2. Merge the user's declaration over it. A key both give must agree (a contract never silently overrides what the
   file says); a key neither gives is refused with the stack's evidence for it.
3. Build the PolicySpec (``DeclaredContract.policy_spec``: joint names against the robot variant, sizes, scales),
   check the stack's own rules (holosoma: sorted term order), and check the graph: input and output names and widths
   against the spec, then one inference on a zero observation.
4. Write the graph unchanged with the spec embedded and ``extra.imported_from`` = {stack, file, sha256}.
"""

from __future__ import annotations

import dataclasses
import importlib
import os
import typing
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from g1stack.contract.declared_contract import (
    FORMAT,
    DeclaredContract,
    DeclaredContractError,
    declared_contract_from_mapping,
)
from g1stack.contract.g1_constants import g1_robot_spec
from g1stack.contract.policy_spec import MotionRef, PolicySpec
from g1stack.deploy.errors import PolicyImportError
from g1stack.deploy.importers.onnx_file import SourcePolicy, output_bound, read_source, write_imported
from g1stack.version import __version__

SOURCES: dict[str, str] = {
    "holosoma": "g1stack.deploy.importers.holosoma",
    "mjlab": "g1stack.deploy.importers.mjlab",
    "beyondmimic": "g1stack.deploy.importers.beyondmimic",
    "unitree_rl_lab": "g1stack.deploy.importers.unitree_rl_lab",
}
"""``--from`` name → module with ``infer(source, sidecar) -> mapping``, ``check(declared, source)`` and
``EVIDENCE``. ``sidecar`` is the stack's own description file beside the ONNX (``--stack-config``, e.g.
unitree_rl_lab's ``deploy.yaml``), or None; a stack that needs one refuses without it, one that reads none refuses
one given."""
FROM_CHOICES = (*SOURCES, "yaml")
"""``yaml``: nothing inferred; the declared contract states everything."""


@dataclass(frozen=True)
class ImportResult:
    spec: PolicySpec
    declared: DeclaredContract
    source: SourcePolicy
    path: Path | None
    """Where the imported policy was written (None for a dry run)."""
    notes: tuple[str, ...] = ()
    """What the stack's importer did beyond copying the file's values (e.g. figures taken at full precision)."""


def _conflicts(inferred: Any, declared: Any, path: str = "") -> list[str]:
    if isinstance(inferred, Mapping) and isinstance(declared, Mapping):
        out = []
        for key in inferred:
            if key in declared:
                out += _conflicts(inferred[key], declared[key], f"{path}.{key}" if path else key)
        return out
    if _same(inferred, declared):
        return []
    return [f"{path}: the file says {inferred!r}, the contract {declared!r}"]


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    numbers = all(isinstance(v, int | float) and not isinstance(v, bool) for v in (a, b))
    if numbers:
        return float(a) == float(b)
    return bool(a == b)  # parsed documents: plain values, whose == is a bool


def _merge(inferred: Mapping[str, Any], declared: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(inferred)
    for key, value in declared.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def _missing_keys(cls: type, data: Any, path: str = "") -> list[str]:
    """Key paths of ``cls``'s schema that ``data`` lacks (descending into nested dataclass sections)."""
    if not isinstance(data, Mapping):
        return []
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        key = f"{path}.{f.name}" if path else f.name
        if f.name not in data:
            out.append(key)
            continue
        inner = hints[f.name]
        args = [a for a in typing.get_args(inner) if a is not type(None)] or [inner]
        nested = next((a for a in args if isinstance(a, type) and dataclasses.is_dataclass(a)), None)
        if nested is not None and data[f.name] is not None:
            out += _missing_keys(nested, data[f.name], key)
    return out


def _evidence(evidence: Mapping[str, str], key: str) -> str:
    for k in (key, key.rsplit(".", 1)[0], key.split(".", 1)[0]):
        if k in evidence:
            return f" ({evidence[k]})"
    return ""


def declare(
    source: SourcePolicy, stack: str, contract: Mapping[str, Any] | None, sidecar: Path | None = None
) -> DeclaredContract:
    """The full declaration of ``source``: what ``stack`` infers from it (and from ``sidecar``), completed by
    ``contract``."""
    if stack not in FROM_CHOICES:
        raise PolicyImportError(f"--from {stack!r}: known sources are {', '.join(FROM_CHOICES)}")
    module = importlib.import_module(SOURCES[stack]) if stack in SOURCES else None
    inferred: dict[str, Any] = {"format": FORMAT}
    if module is not None:
        inferred |= module.infer(source, sidecar)
    elif sidecar is not None:
        raise PolicyImportError(f"--stack-config {sidecar}: --from yaml reads no stack file; the contract says it all")
    user = dict(contract or {})
    clash = _conflicts(inferred, user)
    if clash:
        raise PolicyImportError(f"the declared contract contradicts the source file: {'; '.join(clash)}")
    merged = _merge(inferred, user)
    missing = _missing_keys(DeclaredContract, merged)
    if missing:
        evidence = dict(getattr(module, "EVIDENCE", {}))
        outputs = list(source.outputs)
        output = merged.get("onnx", {}).get("output") if isinstance(merged.get("onnx"), Mapping) else None
        bound = output_bound(source, output or outputs[0]) if (output or len(outputs) == 1) else None
        for key in ("action.scale", "action.clip"):
            if bound is not None:
                evidence[key] = f"{evidence[key]}; {bound}" if key in evidence else bound
        lines = [f"  {key}{_evidence(evidence, key)}" for key in missing]
        raise PolicyImportError(
            f"{source.path.name}: {len(missing)} conventions are neither in the file nor declared; declare them in "
            "a contract (--contract FILE.yaml, docs/deploy/import.md):\n" + "\n".join(lines)
        )
    try:
        declared = declared_contract_from_mapping(merged, "contract")
    except DeclaredContractError as exc:
        raise PolicyImportError(str(exc)) from None
    if module is not None:
        module.check(declared, source)
    return declared


def _check_graph(source: SourcePolicy, spec: PolicySpec) -> None:
    import onnxruntime as ort

    want_in, want_out = spec.onnx_input_name, spec.onnx_output_name
    if want_in not in source.inputs:
        raise PolicyImportError(f"onnx.input: the graph has no input {want_in!r} (inputs: {sorted(source.inputs)})")
    if want_out not in source.outputs:
        raise PolicyImportError(
            f"onnx.output: the graph has no output {want_out!r} (outputs: {sorted(source.outputs)})"
        )
    reference = spec.onnx_reference
    fed = {want_in} | ({reference.time_step_input} if reference is not None else set())
    extra_inputs = sorted(set(source.inputs) - fed)
    if extra_inputs:
        raise PolicyImportError(f"the graph has inputs deploy would not feed: {extra_inputs}")
    for label, shape, width in (
        ("observation", source.inputs[want_in], spec.obs.dim),
        ("action", source.outputs[want_out], spec.action.num_actions),
    ):
        if not shape or shape[-1] != width:
            raise PolicyImportError(
                f"{label}: the declared contract gives {width} values, the graph's {label} is {list(shape)} wide"
            )
    session = ort.InferenceSession(source.model.SerializeToString(), providers=["CPUExecutionProvider"])
    if reference is not None:
        from g1stack.contract.errors import ContractMismatch
        from g1stack.deploy.policy_runtime import graph_reference, time_step_dtype

        # The whole clip read back as deploy will read it: refuses a wrong frame count or a bad anchor pose now.
        try:
            graph_reference(session, spec, source.path, source.sha256)
        except ContractMismatch as exc:
            raise PolicyImportError(str(exc)) from None
    feed = {want_in: np.zeros((1, spec.obs.dim), dtype=np.float32)}
    if reference is not None:
        # graph_reference above refused a time step of any other type
        feed[reference.time_step_input] = np.zeros((1, 1), dtype=time_step_dtype(session, reference.time_step_input))
    (raw,) = session.run([want_out], feed)
    if not np.all(np.isfinite(raw)):
        raise PolicyImportError("the graph returns non-finite actions for a zero observation")


def import_policy(
    source_path: str | os.PathLike[str],
    *,
    stack: str,
    contract: Mapping[str, Any] | None,
    out: str | os.PathLike[str] | None,
    sidecar: str | os.PathLike[str] | None = None,
) -> ImportResult:
    """Import ``source_path`` as declared (see the module text); ``out`` None checks without writing."""
    source = read_source(source_path)
    declared = declare(source, stack, contract, None if sidecar is None else Path(sidecar))
    try:
        robot = g1_robot_spec(declared.robot.variant)
    except (KeyError, ValueError) as exc:
        raise PolicyImportError(f"robot.variant: {exc}") from None
    module = importlib.import_module(SOURCES[stack]) if stack in SOURCES else None
    notes = tuple(module.notes(source)) if module is not None and hasattr(module, "notes") else ()
    origin = {"stack": declared.source, "file": source.path.name, "sha256": source.sha256}
    provenance = {"imported_from": origin | ({"notes": list(notes)} if notes else {})}
    try:
        spec = declared.policy_spec(robot, g1stack_version=__version__, extra=provenance)
    except ValueError as exc:
        raise PolicyImportError(str(exc)) from None
    _check_graph(source, spec)
    path = write_imported(source, spec, out) if out is not None else None
    if path is not None and spec.motion is not None:
        notes += (_place_motion(spec.motion, source.path.parent, path.parent),)
    return ImportResult(spec=spec, declared=declared, source=source, path=path, notes=notes)


def _place_motion(ref: MotionRef, source_dir: Path, out_dir: Path) -> str:
    """Put the declared clip beside the imported policy, where deploy looks for it; say what was done."""
    import hashlib
    import shutil

    name = f"{ref.id}.npz"
    target = out_dir / name
    for candidate in (target, source_dir / name):
        if candidate.is_file() and hashlib.sha256(candidate.read_bytes()).hexdigest() == ref.sha256:
            if candidate != target:
                shutil.copyfile(candidate, target)
                return f"motion: copied {name} (sha256 {ref.sha256[:12]}…) beside the policy"
            return f"motion: {name} (sha256 {ref.sha256[:12]}…) is beside the policy"
    return f"motion: no {name} with sha256 {ref.sha256[:12]}… found; put it in {out_dir} before deploying"
