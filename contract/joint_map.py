"""Name-based mapping between two joint orders (policy ↔ backend, Isaac BFS ↔ MuJoCo DFS ↔ SDK slots).

Joints are always matched by name, never by position: a permutation is the most common silent sim-to-real bug.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from g1stack.contract.errors import JointMapError


def _check_names(label: str, names: Sequence[str]) -> tuple[str, ...]:
    out = tuple(names)
    bad = [n for n in out if not isinstance(n, str) or not n]
    if bad:
        raise JointMapError(f"{label} joint names must be non-empty strings, got {bad!r}")
    dupes = sorted({n for n in out if out.count(n) > 1})
    if dupes:
        raise JointMapError(f"duplicate joint names in the {label}: {dupes}")
    return out


class JointMap:
    """Reorders per-joint values from a source joint order to a destination joint order, by name.

    ``src_names`` is the order of the last axis ``apply`` takes, ``dst_names`` the order it returns, and
    ``index[k]`` the source position of destination joint ``k`` (−1 where the source lacks it).
    Build with ``JointMap.between``.
    """

    __slots__ = ("_extra", "_index", "_missing_mask", "_safe_index", "dst_names", "src_names")

    def __init__(self, src_names: tuple[str, ...], dst_names: tuple[str, ...], index: np.ndarray) -> None:
        self.src_names = src_names
        self.dst_names = dst_names
        self._index = np.asarray(index, dtype=np.int64)
        self._index.flags.writeable = False
        self._missing_mask = self._index < 0
        self._missing_mask.flags.writeable = False
        # Missing joints read source column 0 and are then overwritten by the fill value.
        self._safe_index = np.where(self._missing_mask, 0, self._index)
        dst = set(dst_names)
        self._extra = tuple(n for n in src_names if n not in dst)

    @classmethod
    def between(
        cls,
        src_names: Sequence[str],
        dst_names: Sequence[str],
        *,
        allow_missing: bool = False,
        allow_extra: bool = False,
    ) -> JointMap:
        """Map from ``src_names`` order to ``dst_names`` order.

        ``allow_missing``: destination joints absent from the source are allowed (``apply`` then needs ``fill``).
        ``allow_extra``: source joints absent from the destination are allowed (their values are dropped).
        Otherwise both lists must hold the same joints. JointMapError lists every problem by name.
        """
        src = _check_names("source", src_names)
        dst = _check_names("destination", dst_names)
        position = {n: i for i, n in enumerate(src)}
        missing = [n for n in dst if n not in position]
        dst_set = set(dst)
        extra = [n for n in src if n not in dst_set]
        problems = []
        if missing and not allow_missing:
            problems.append(f"destination joints missing from the source: {missing} (allow_missing=True fills them)")
        if extra and not allow_extra:
            problems.append(f"source joints not in the destination: {extra} (allow_extra=True drops them)")
        if problems:
            raise JointMapError("cannot map joints by name: " + "; ".join(problems))
        index = np.array([position.get(n, -1) for n in dst], dtype=np.int64)
        return cls(src, dst, index)

    @property
    def index(self) -> np.ndarray:
        """Source position of each destination joint, −1 if missing. Shape: (len(dst_names),), int64, read-only."""
        return self._index

    @property
    def missing(self) -> tuple[str, ...]:
        """Destination joints the source does not have (filled by ``apply``)."""
        return tuple(n for n, m in zip(self.dst_names, self._missing_mask, strict=True) if m)

    @property
    def extra(self) -> tuple[str, ...]:
        """Source joints the destination does not have (dropped by ``apply``)."""
        return self._extra

    @property
    def is_identity(self) -> bool:
        """True when source and destination are the same order (``apply`` is then a copy)."""
        return self.src_names == self.dst_names

    def inverse(self, *, allow_missing: bool = True, allow_extra: bool = True) -> JointMap:
        """The map from destination order back to source order."""
        return JointMap.between(self.dst_names, self.src_names, allow_missing=allow_missing, allow_extra=allow_extra)

    def apply(
        self, values: np.ndarray, *, fill: float | np.ndarray | None = None, out: np.ndarray | None = None
    ) -> np.ndarray:
        """Reorder the last axis of ``values`` from source to destination order.

        ``fill`` supplies the destination joints the source lacks: a scalar, or an array in destination order whose
        entries at the missing joints are used (e.g. the default pose). Required when any joint is missing.
        Shape: ``(..., len(src_names))`` → ``(..., len(dst_names))``.
        """
        values = np.asarray(values)
        if values.shape[-1:] != (len(self.src_names),):
            raise JointMapError(
                f"values have shape {values.shape}; the last axis must hold the {len(self.src_names)} source joints"
            )
        shape = (*values.shape[:-1], len(self.dst_names))
        if out is None:
            out = np.empty(shape, dtype=values.dtype)
        elif out.shape != shape:
            raise JointMapError(f"out has shape {out.shape}, expected {shape}")
        # mode="clip" avoids np.take's internal buffering; every index is already in range.
        np.take(values, self._safe_index, axis=-1, out=out, mode="clip")
        if self._missing_mask.any():
            if fill is None:
                raise JointMapError(f"joints {list(self.missing)} are missing from the source; pass fill=")
            fill_arr = np.asarray(fill)
            if fill_arr.ndim == 0:
                out[..., self._missing_mask] = fill_arr
            elif fill_arr.shape == (len(self.dst_names),):
                out[..., self._missing_mask] = fill_arr[self._missing_mask]
            else:
                raise JointMapError(
                    f"fill has shape {fill_arr.shape}; give a scalar or one value per destination joint "
                    f"({len(self.dst_names)})"
                )
        return out

    def __repr__(self) -> str:
        return (
            f"JointMap({len(self.src_names)} → {len(self.dst_names)} joints, "
            f"missing={list(self.missing)}, extra={list(self.extra)})"
        )
