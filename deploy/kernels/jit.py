"""How every deploy kernel is compiled: numba's ``njit`` with one set of options, a pass-through where numba is
missing, and the one scalar helper the kernels share (:func:`clip`, np.clip's float rule).

Options (:data:`JIT_OPTIONS`): ``cache=True`` (the machine code is cached next to each kernel's file, in
``deploy/kernels/__pycache__``: the first import on a machine compiles for a few seconds, later ones load in
milliseconds), ``nogil=True``, ``fastmath=False`` (no reassociation, no fused multiply-add: the kernels compute the
same float64 operations in the same order as the numpy references they replace).

numba's cache is invalidated only by a change to the file that defines the cached kernel, not to the files of the
kernels it calls: after editing :func:`clip` (or ``contract.rotations`` / ``contract.obs_terms``, whose float
functions the observation compiles), delete ``deploy/kernels/__pycache__`` so its callers are compiled again.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Final, TypedDict, TypeVar, cast

try:
    from numba import njit

    AVAILABLE = True
    """numba imported: the compiled paths are used."""
except ImportError:  # pragma: no cover - numba is a declared dependency; keep deploy importable without it
    AVAILABLE = False

_F = TypeVar("_F", bound=Callable[..., object])


class JitOptions(TypedDict):
    """The options every kernel is compiled with (numba's ``njit`` keywords)."""

    cache: bool
    nogil: bool
    fastmath: bool


JIT_OPTIONS: Final[JitOptions] = {"cache": True, "nogil": True, "fastmath": False}
"""Cached machine code, the GIL released, no fast-math (see the module docstring)."""


def kernel(fn: _F) -> _F:
    """Compile ``fn`` with :data:`JIT_OPTIONS` (compiled lazily, on its first call or in ``warm_up``); ``fn``
    itself where numba is missing. Typed as ``fn``: a numba dispatcher is called with ``fn``'s arguments."""
    if not AVAILABLE:  # pragma: no cover
        return fn
    return cast(_F, njit(**JIT_OPTIONS)(fn))


def inline_kernel(fn: _F) -> _F:
    """:func:`kernel` with ``inline="always"``: numba inlines ``fn`` into the kernels that call it (a call between
    compiled functions costs ~1 µs a tick where the body is a few flops)."""
    if not AVAILABLE:  # pragma: no cover
        return fn
    return cast(_F, njit(inline="always", **JIT_OPTIONS)(fn))


@kernel
def clip(x: float, lo: float, hi: float) -> float:
    """np.clip's float rule: min(max(x, lo), hi) with NaN propagating and ``a > b ? a : b`` (so clip(−0.0, 0.0, …)
    is 0.0, as numpy returns)."""
    if not math.isnan(x):
        x = x if x > lo else lo
    if not math.isnan(x):
        x = x if x < hi else hi
    return x
