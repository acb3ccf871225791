"""Optional dependencies: a missing one is reported in one line naming the extra that installs it."""

from __future__ import annotations

import importlib
from types import ModuleType


class MissingExtra(ImportError):
    """An optional dependency is not installed; the message names the extra to install."""


def require(module: str, extra: str) -> ModuleType:
    """``module``, imported; MissingExtra naming ``extra`` when it (not one of its own imports) is missing."""
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as exc:
        top = module.split(".")[0]
        if exc.name not in (top, module):
            raise  # the module is there but something it imports is broken: not ours to rename
        raise MissingExtra(
            f"{top} is not installed; it comes with the '{extra}' extra: pip install 'thzcore[{extra}]'"
        ) from None
