"""Which files a policy argument names: an ONNX file, a run folder, an export folder or a shipped policy."""

from __future__ import annotations

import os
from pathlib import Path

from g1stack.train.eval.errors import EvalError
from g1stack.train.training import CONFIG_FILE, EXPORT_DIR, POLICY_FILE


def resolve_policy(path: str | os.PathLike[str]) -> tuple[Path, Path | None]:
    """``(policy.onnx, config.yaml or None)`` for an ONNX file, a run folder or a shipped policy's name.

    A run folder gives ``<run>/export/policy.onnx`` and ``<run>/config.yaml``; an export folder its
    ``policy.onnx``; an ONNX file inside ``<run>/export/`` also picks up that run's config.yaml.
    """
    p = Path(path).expanduser()
    if p.is_dir():
        for candidate in (p / EXPORT_DIR / POLICY_FILE, p / POLICY_FILE):
            if candidate.is_file():
                onnx = candidate
                break
        else:
            raise EvalError(
                f"{p}: no {EXPORT_DIR}/{POLICY_FILE} in this folder; export the run first "
                f"(g1stack export {p}) or pass the ONNX file"
            )
    elif p.is_file():
        onnx = p
    else:
        from g1stack.presets import PresetNotFound
        from g1stack.presets import resolve_policy as resolve_shipped

        try:
            onnx = resolve_shipped(path)  # a policy that ships with g1stack, by name
        except PresetNotFound as exc:
            raise EvalError(str(exc)) from None
    run_dir = onnx.parent.parent if onnx.parent.name == EXPORT_DIR else (p if p.is_dir() else None)
    config = run_dir / CONFIG_FILE if run_dir is not None else None
    return onnx.resolve(), (config.resolve() if config is not None and config.is_file() else None)
