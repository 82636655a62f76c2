"""BeyondMimic (Isaac Lab ``whole_body_tracking``) exports: the metadata format mjlab kept (:mod:`.mjlab`), without
the per-term observation scales, clips and history, which a declared contract supplies
(configs/contracts/beyondmimic_g1_tracking.yaml)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from g1stack.deploy.importers import mjlab
from g1stack.deploy.importers.onnx_file import SourcePolicy

STACK = "beyondmimic"
EVIDENCE = mjlab.EVIDENCE
check = mjlab.check
notes = mjlab.notes


def infer(source: SourcePolicy, sidecar: Path | None = None) -> dict[str, Any]:
    """What a BeyondMimic export states (see :func:`.mjlab.infer`)."""
    return mjlab.infer(source, sidecar, stack=STACK)
