"""Old import paths of moved modules, kept for one release: each warns with DeprecationWarning and hands out the
module at its new path (the same module object, so classes, registries and ``isinstance`` agree).

A moved module keeps a one-line shim at its old path (``moved_module``); a moved package keeps an ``__init__.py``
that calls ``moved_package``, which also answers every ``old.package.submodule`` import (``python -m`` included)
with the new submodule. The warning names the importing line, so pyproject's ``error::DeprecationWarning:g1stack.*``
turns an old path used inside the tree into an error, while a user's script sees an ordinary warning.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import importlib.util
import sys
import warnings
from types import CodeType, ModuleType

_REMOVAL = "will be removed in the next release"


def _warn(old: str, new: str) -> None:
    """Warn, attributing the warning to the first frame outside the import machinery, this module and ``old``."""
    frame, level = sys._getframe(1), 2  # level 2: the frame that called _warn
    while (caller := frame.f_back) is not None:
        name = frame.f_globals.get("__name__", "")
        if "importlib" in frame.f_code.co_filename and "_bootstrap" in frame.f_code.co_filename:
            frame = caller  # warnings skips these frames itself: not counted
            continue
        if name not in (__name__, old, "importlib") and not name.startswith(old + "."):
            break
        frame, level = caller, level + 1
    warnings.warn(f"{old} has moved to {new}; {old} {_REMOVAL}", DeprecationWarning, stacklevel=level)


def moved_module(old: str, new: str) -> None:
    """Called by the shim at ``old``: warn and make ``import old`` give the module at ``new``."""
    _warn(old, new)
    sys.modules[old] = importlib.import_module(new)


class _AliasFinder(importlib.abc.MetaPathFinder, importlib.abc.InspectLoader):
    """Finds ``old.X`` for a moved package and loads it as the already imported (or newly imported) ``new.X``."""

    def __init__(self, old: str, new: str) -> None:
        self.old, self.new = old, new

    def _target(self, fullname: str) -> str:
        return self.new + fullname[len(self.old) :]

    def find_spec(
        self, fullname: str, path: object = None, target: object = None
    ) -> importlib.machinery.ModuleSpec | None:
        if not fullname.startswith(self.old + "."):
            return None
        spec = importlib.util.find_spec(self._target(fullname))
        if spec is None:
            return None
        return importlib.machinery.ModuleSpec(fullname, self, is_package=spec.submodule_search_locations is not None)

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType:
        return importlib.import_module(self._target(spec.name))

    def exec_module(self, module: ModuleType) -> None:
        return None  # already executed under its new name

    def get_code(self, fullname: str) -> CodeType | None:
        """For ``python -m old.X``: run the code of ``new.X``."""
        target = self._target(fullname)
        spec = importlib.util.find_spec(target)
        if spec is None or not isinstance(spec.loader, importlib.abc.InspectLoader):
            return None
        return spec.loader.get_code(target)

    def get_source(self, fullname: str) -> str | None:
        return None


def moved_package(old: str, new: str) -> ModuleType:
    """Called by ``old/__init__.py``: warn, answer ``old.X`` imports with ``new.X``, and return the new package."""
    _warn(old, new)
    if not any(isinstance(f, _AliasFinder) and f.old == old for f in sys.meta_path):
        sys.meta_path.insert(0, _AliasFinder(old, new))
    return importlib.import_module(new)
