"""Reading the user's input files: TOML and CSV as UTF-8 with or without a byte-order
mark (spreadsheets and some editors write one), every error naming the file."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any


def read_text(path: str | Path) -> str:
    """The text of ``path`` (UTF-8, a leading BOM dropped). OSError when unreadable,
    ValueError naming the file when it is not UTF-8."""
    path = Path(path)
    if str(path) == "":
        raise ValueError("empty file name")
    data = path.read_bytes()
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise ValueError(f"{path}:{line}: not UTF-8 text (byte {data[exc.start]:#04x} at offset {exc.start})") from None


def read_toml(path: str | Path) -> dict[str, Any]:
    """The tables of a TOML file; a syntax error is a ValueError naming the file."""
    try:
        return tomllib.loads(read_text(path))
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: {exc}") from None
