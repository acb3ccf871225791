"""Checks of task parameters, used as ``Annotated`` metadata in a task's signature.

Each check turns a value read from a spec (TOML numbers, strings, arrays) into the
canonical Python value the task receives and its inputs hash is computed from, or
raises ``ValueError`` naming the parameter and its allowed range (``TypeError`` for
a value of the wrong kind). ``describe()`` is the allowed range as shown by
``thz sweep --list-tasks``.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Protocol

from .._checks import check_choice, check_float, check_int


class Check(Protocol):
    def __call__(self, name: str, value: Any) -> Any: ...

    def describe(self) -> str: ...


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


@dataclasses.dataclass(frozen=True)
class Count:
    """An integer in ``[low, high]``; a float with an integer value (TOML ``1e5``) is accepted."""

    low: int
    high: int

    def __call__(self, name: str, value: Any) -> int:
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        return check_int(name, value, self.low, self.high)

    def describe(self) -> str:
        return f"integer in [{self.low}, {self.high}]"


@dataclasses.dataclass(frozen=True)
class Real:
    """A finite float in ``[low, high]`` (``(low, ...`` when ``low_open``)."""

    low: float
    high: float
    low_open: bool = False

    def __call__(self, name: str, value: Any) -> float:
        return check_float(name, value, self.low, self.high, low_open=self.low_open)

    def describe(self) -> str:
        return f"{'(' if self.low_open else '['}{self.low:g}, {self.high:g}]"


@dataclasses.dataclass(frozen=True)
class Choice:
    """One of a fixed set of strings."""

    choices: tuple[str, ...]

    def __call__(self, name: str, value: Any) -> str:
        if not isinstance(value, str):
            raise TypeError(f"{name} must be a string, got {value!r}")
        return str(check_choice(name, value, self.choices))

    def describe(self) -> str:
        return "one of " + ", ".join(repr(c) for c in self.choices)


@dataclasses.dataclass(frozen=True)
class Flag:
    """A TOML boolean."""

    def __call__(self, name: str, value: Any) -> bool:
        if not isinstance(value, bool):
            raise TypeError(f"{name} must be true or false, got {value!r}")
        return value

    def describe(self) -> str:
        return "true or false"


@dataclasses.dataclass(frozen=True)
class Point:
    """``dims`` finite coordinates in m, as a list of floats."""

    dims: int = 3

    def __call__(self, name: str, value: Any) -> list[float]:
        if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) or len(value) != self.dims:
            raise ValueError(f"{name} = {value!r} is out of range: allowed {self.describe()}")
        out = []
        for v in value:
            if not _is_number(v) or not math.isfinite(float(v)):
                raise ValueError(f"{name} = {value!r} is out of range: allowed {self.describe()}")
            out.append(float(v))
        return out

    def describe(self) -> str:
        return f"{self.dims} finite coordinates [{', '.join('xyz'[: self.dims])}] in m"


@dataclasses.dataclass(frozen=True)
class Maybe:
    """``inner``, or absent: TOML has no null, so the default ``None`` means "not given"."""

    inner: Any

    def __call__(self, name: str, value: Any) -> Any:
        return None if value is None else self.inner(name, value)

    def describe(self) -> str:
        return str(self.inner.describe())


@dataclasses.dataclass(frozen=True)
class Counts:
    """A non-empty list of distinct integers, each in ``[low, high]`` (returned sorted)."""

    low: int
    high: int

    def __call__(self, name: str, value: Any) -> list[int]:
        if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) or not value:
            raise ValueError(f"{name} = {value!r} is out of range: allowed {self.describe()}")
        item = Count(self.low, self.high)
        out = sorted({item(f"{name}[{k}]", v) for k, v in enumerate(value)})
        return out

    def describe(self) -> str:
        return f"non-empty list of integers in [{self.low}, {self.high}]"


@dataclasses.dataclass(frozen=True)
class PilotFile:
    """A trained pilot: ``"default"`` (the shipped one), a run directory of ``thz train
    --variant full`` or a pilot ``.npz`` file. The canonical value is ``SOURCE@sha256:HEX``,
    the file's digest, so that a row's key changes when the weights do (a retrained pilot at
    the same path is computed again, not skipped on resume)."""

    def __call__(self, name: str, value: Any) -> str:
        if not isinstance(value, str) or not value:
            raise TypeError(f"{name} must be a non-empty string, got {value!r}")
        from ..pilot import resolve

        source, _, pinned = value.partition(PILOT_DIGEST)
        try:
            path = resolve(source)
        except ValueError as exc:
            raise ValueError(f"{name}: {exc}") from None
        digest = file_digest(path)
        if pinned and pinned != digest:
            raise ValueError(f"{name}: {path} has SHA-256 {digest}, not the pinned {pinned}")
        return f"{source}{PILOT_DIGEST}{digest}"

    def describe(self) -> str:
        return "'default', a `thz train --variant full` run directory or a pilot .npz file"

    def rebase(self, value: Any, base_dir: Path) -> Any:
        """``value`` with a relative path made absolute against ``base_dir`` (a spec file's
        directory, as its ``out``); ``"default"``, absolute paths and non-strings unchanged."""
        if not isinstance(value, str) or not value:
            return value
        source, sep, pinned = value.partition(PILOT_DIGEST)
        if source == "default" or Path(source).is_absolute():
            return value
        return f"{(base_dir / source).resolve()}{sep}{pinned}"


PILOT_DIGEST = "@sha256:"


@functools.lru_cache(maxsize=64)
def _digest(path: Path, inode: int, mtime_ns: int, size: int) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def file_digest(path: Path) -> str:
    """SHA-256 of the file at ``path``, read once per version of the file (its path, inode, size
    and modification time): a grid of many points on one pilot hashes it once, not per point."""
    path = Path(path).resolve()
    st = path.stat()
    return _digest(path, st.st_ino, st.st_mtime_ns, st.st_size)
