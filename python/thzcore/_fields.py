"""Dataclass fields that carry their documentation, so ``--help`` and the docs read it
from the field itself (``dataclasses.fields(cls)[k].metadata``) rather than from source."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any


def param(
    default: Any,
    doc: str,
    *,
    per_antenna: bool = False,
    none_text: str | None = None,
    choices: Sequence[str] | None = None,
) -> Any:
    """A dataclass field with ``default`` and its one-line ``doc``.

    ``per_antenna``: takes one value or one per UAV antenna (``20`` or ``20,20,24``);
    ``none_text``: the word that means ``None`` on the command line and in TOML files;
    ``choices``: the allowed strings of a text field.
    """
    meta: dict[str, Any] = {"doc": doc, "per_antenna": per_antenna}
    if none_text is not None:
        meta["none_text"] = none_text
    if choices is not None:
        meta["choices"] = tuple(choices)
    return dataclasses.field(default=default, metadata=meta)


def doc_of(field: dataclasses.Field[Any]) -> str:
    """The field's documentation (its name when it has none)."""
    return str(field.metadata.get("doc", field.name))
