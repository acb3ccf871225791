"""Dataclass fields that carry their documentation, so ``--help`` and the docs read it
from the field itself (``dataclasses.fields(cls)[k].metadata``) rather than from source."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

from ._checks import check_float, check_int


@dataclasses.dataclass(frozen=True)
class Range:
    """The allowed values of a numeric field: one source for its check and its help text."""

    low: float
    high: float
    low_open: bool = False
    high_open: bool = False
    integer: bool = False

    def __str__(self) -> str:
        lo, hi = ("(" if self.low_open else "["), (")" if self.high_open else "]")
        return f"{lo}{self.low:g}, {self.high:g}{hi}"

    def check(self, name: str, value: Any) -> None:
        """ValueError (TypeError for a wrong type) unless ``value`` lies in the range."""
        if self.integer:
            check_int(name, value, int(self.low), int(self.high))
        else:
            check_float(name, value, self.low, self.high, self.low_open, self.high_open)


def param(
    default: Any,
    doc: str,
    *,
    allowed: Range | None = None,
    per_antenna: bool = False,
    none_text: str | None = None,
    choices: Sequence[str] | None = None,
) -> Any:
    """A dataclass field with ``default`` and its one-line ``doc``.

    ``allowed``: the range a Python-side check enforces (fields the core validates state
    their range in ``doc``); ``per_antenna``: takes one value or one per UAV antenna (``20`` or ``20,20,24``);
    ``none_text``: the word that means ``None`` on the command line and in TOML files;
    ``choices``: the allowed strings of a text field.
    """
    meta: dict[str, Any] = {"doc": doc, "per_antenna": per_antenna}
    if allowed is not None:
        meta["allowed"] = allowed
    if none_text is not None:
        meta["none_text"] = none_text
    if choices is not None:
        meta["choices"] = tuple(choices)
    return dataclasses.field(default=default, metadata=meta)


def doc_of(field: dataclasses.Field[Any]) -> str:
    """The field's documentation (its name when it has none), with its range when it has one."""
    doc = str(field.metadata.get("doc", field.name))
    allowed = field.metadata.get("allowed")
    return doc if allowed is None else f"{doc}, {allowed}"


def check_fields(obj: Any) -> None:
    """Checks every field of the dataclass instance ``obj`` that has an allowed range."""
    for f in dataclasses.fields(obj):
        allowed = f.metadata.get("allowed")
        if allowed is not None:
            allowed.check(f.name, getattr(obj, f.name))
