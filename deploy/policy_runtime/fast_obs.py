"""The compiled observation's program: a policy's terms turned into rows ``deploy.kernels.observation`` executes.

Each term that declares a compiled form (``ObsTermDef.compiled``: an op of ``contract.obs_terms.COMPILED_OPS`` on
named inputs) becomes one program row; the inputs are found at their ``layout.input_layout`` offsets. The kernel's
result is bit for bit the ObsBuilder's (tests/deploy/test_obs_compiled.py walks the whole term registry); a policy
with a term the kernel cannot run gets no program, and the ObsBuilder runs instead.
"""

from __future__ import annotations

import numpy as np

from g1stack.contract.obs_terms import OBS_TERMS
from g1stack.contract.policy_spec import ObsSpec
from g1stack.deploy import kernels

PROGRAM_ROW = ("opcode", "frame column", "size", "src", "aux")
"""The columns of one program row (int64), in order."""

FLAG_CLIP = 1
"""Program flag: some term is clipped."""
FLAG_SCALE = 2
"""Program flag: some element's scale is not 1."""
FLAG_TORSO_ANCHOR = 4
"""Program flag (set by the runtime): the last 4 inputs get the torso orientation, from the IMU and the waist."""

FastObsProgram = tuple[np.ndarray, np.ndarray, int]
"""(prog (T, 5) int64, const float64, flags) of ``kernels.observation``."""


def fast_obs_program(
    obs: ObsSpec, default_pos: np.ndarray, places: dict[str, int], tabulated: dict[str, int]
) -> FastObsProgram | None:
    """The compiled observation's program for ``obs``, built from its terms' declarations (``ObsTermDef.compiled``),
    or None where it does not apply (the ObsBuilder runs then).

    It applies to one frame of history (``max_history_length == 1``: the frame is the observation) made of terms
    with a compiled form whose op the kernel implements (``kernels.OBS_OPS``) and whose inputs sit in ``places``
    (``input_layout`` offsets, ``robot_anchor_quat_w`` included) or, for a tabulated term, in ``tabulated`` (offsets
    of its columns in the inputs buffer). Returns (prog (T, 5) int64 rows (opcode, frame column, size, src, aux),
    const float64 [default_pos J | scale F | lo F | hi F], flags: bit 0 any clip, bit 1 any scale ≠ 1), the same
    per-element clip and scale the ObsBuilder applies.
    """
    if not kernels.AVAILABLE or obs.max_history_length != 1:
        return None
    rows = []
    for term, cols in zip(obs.terms, obs.frame_slices(), strict=True):
        known = OBS_TERMS.get(term.name)
        form = None if known is None else known.compiled
        opcode = None if form is None else kernels.OBS_OPS.get(form.op)
        if form is None or opcode is None:
            return None
        src: list[int | None]
        if form.op == "tabulated":
            src = [tabulated.get(term.name)]
        elif form.op == "copy" and form.reads == ("last_action",):
            opcode, src = kernels.OBS_COPY_F32, [0]  # its own float32 array
        else:
            src = [places.get(name) for name in form.reads]
        if None in src:
            return None
        rows.append((opcode, cols.start, cols.stop - cols.start, src[0], src[1] if len(src) > 1 else 0))
    scale = np.concatenate([t.scale_array() for t in obs.terms])
    lo = np.concatenate([np.full(t.size, -np.inf if t.clip is None else -t.clip) for t in obs.terms])
    const = np.concatenate([np.asarray(default_pos, dtype=np.float64), scale, lo, -lo])
    flags = (FLAG_CLIP if any(t.clip is not None for t in obs.terms) else 0) | (
        FLAG_SCALE if bool(np.any(scale != 1.0)) else 0
    )
    return np.array(rows, dtype=np.int64).reshape(-1, len(PROGRAM_ROW)), const, flags
