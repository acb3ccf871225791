"""Where a sweep's rows go: an append-only journal and the Parquet table built from it.

Every finished task is appended to ``<out stem>.rows.jsonl`` (one JSON object per
line, flushed at once), so a driver that is killed loses no finished row; a line
cut short by the kill is dropped when the journal is read again. The Parquet table
``out`` (one row per grid point done, in grid order) is rewritten from the journal
atomically (temporary file, then rename) every few seconds and at the end; ``--csv``
writes ``<out stem>.csv`` beside it. A rerun reads the journal (and, should the
journal be gone, the table) to learn which keys are done.

JSON keeps every float exactly (shortest round-trip repr), so the table holds the
bits the task computed.
"""

from __future__ import annotations

import importlib
import json
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from .spec import NAMESPACES, GridPoint

META_HEAD = ("index", "key", "task")
META_TAIL = ("error", "warnings", "wall_time_s", "node_id", "node_ip", "rayon_num_threads", "finished_at")
INPUT_TAIL = ("n_sbs", "sbs", "inputs")


def journal_path(out: Path) -> Path:
    return out.with_suffix(".rows.jsonl")


def csv_path(out: Path) -> Path:
    return out.with_suffix(".csv")


def _pyarrow(module: str = "pyarrow") -> Any:
    """``pyarrow`` or one of its modules (pyarrow ships no type information)."""
    try:
        return importlib.import_module(module)
    except ImportError:
        raise ImportError("thz sweep writes Parquet with pyarrow: pip install 'thzcore[sweep]'") from None


class ResultStore:
    """The finished rows of one output path, keyed by the inputs hash."""

    def __init__(self, out: Path):
        self.out = Path(out)
        self.journal = journal_path(self.out)
        self.records: dict[str, dict[str, Any]] = {}
        self._fh: Any = None
        self._read()

    # -- reading ------------------------------------------------------------------------------

    def _read(self) -> None:
        if self.journal.exists():
            data = self.journal.read_bytes()
            good = 0  # bytes up to the last complete line
            for line in data.splitlines(keepends=True):
                if not line.endswith(b"\n"):
                    break  # cut short by a kill: that task is not finished
                try:
                    rec = json.loads(line)
                except json.JSONDecodeError:
                    break
                self.records[rec["key"]] = rec
                good += len(line)
            if good != len(data):
                with open(self.journal, "r+b") as fh:
                    fh.truncate(good)
        elif self.out.exists():
            self._read_table()

    def _read_table(self) -> None:
        """Rows of an earlier table whose journal is gone (a table copied elsewhere, say)."""
        pq, pa = _pyarrow("pyarrow.parquet"), _pyarrow()
        try:
            table = pq.read_table(self.out)
        except (OSError, pa.ArrowException) as exc:
            raise ValueError(f"{self.out}: not a sweep table, and a sweep would overwrite it ({exc})") from None
        if not {"key", "inputs", *META_TAIL} <= set(table.column_names):
            raise ValueError(f"{self.out}: a Parquet table, but not a sweep's (no key/inputs columns); not overwritten")
        rows = table.to_pylist()
        for row in rows:
            outputs = {
                k: v
                for k, v in row.items()
                if k not in META_HEAD + META_TAIL + INPUT_TAIL and k.split(".", 1)[0] not in NAMESPACES
            }
            if row.get("error") is not None:
                outputs = {}
            rec = {k: row.get(k) for k in ("key",) + META_TAIL}
            rec["outputs"] = {k: v for k, v in outputs.items() if v is not None}
            rec["inputs"] = json.loads(row["inputs"])
            self.records[row["key"]] = rec

    def done(self, key: str) -> bool:
        """Whether ``key`` has a finished row without an error (a failed row runs again)."""
        rec = self.records.get(key)
        return rec is not None and rec.get("error") is None

    # -- writing ------------------------------------------------------------------------------

    def append(self, record: Mapping[str, Any], inputs: Mapping[str, Any]) -> None:
        """Adds one finished task; on disk before this returns (as far as a process kill goes)."""
        rec = {**record, "inputs": inputs}
        if self._fh is None:
            self.out.parent.mkdir(parents=True, exist_ok=True)
            self._fh = open(self.journal, "a", encoding="utf-8")
        self._fh.write(json.dumps(rec, separators=(",", ":")) + "\n")
        self._fh.flush()
        self.records[rec["key"]] = rec

    def close(self) -> None:
        if self._fh is not None:
            os.fsync(self._fh.fileno())
            self._fh.close()
            self._fh = None

    # -- the table ------------------------------------------------------------------------------

    def rows(self, points: Iterable[GridPoint]) -> list[dict[str, Any]]:
        """One row per grid point that has a record, in grid order."""
        out = []
        for p in points:
            rec = self.records.get(p.job.key)
            if rec is None:
                continue
            row: dict[str, Any] = {"index": p.index, "key": p.job.key, "task": p.job.task}
            row.update(p.given)
            row.update(
                {
                    "n_sbs": len(p.job.sbs),
                    "sbs": p.job.sbs,
                    "inputs": json.dumps(p.inputs, sort_keys=True, separators=(",", ":")),
                }
            )
            row.update(rec.get("outputs") or {})
            row.update({k: rec.get(k) for k in META_TAIL})
            out.append(row)
        return out

    def table(self, points: Iterable[GridPoint]) -> Any:
        """The rows of ``points`` as a ``pyarrow.Table``."""
        pa = _pyarrow()
        rows = self.rows(points)
        names: list[str] = []
        seen: set[str] = set()
        for row in rows:
            for k in row:
                if k not in seen and k not in META_TAIL:
                    seen.add(k)
                    names.append(k)
        names += list(META_TAIL)
        columns = {}
        for name in names:
            values = [row.get(name) for row in rows]
            columns[name] = _column(pa, name, values)
        if not rows:
            return pa.table({n: pa.array([], type=pa.int64() if n == "index" else pa.string()) for n in META_HEAD})
        return pa.table(columns)

    def write(self, points: list[GridPoint], csv: bool = False) -> Any:
        """Writes the Parquet table (and CSV) atomically; returns the table."""
        pq = _pyarrow("pyarrow.parquet")
        tbl = self.table(points)
        self.out.parent.mkdir(parents=True, exist_ok=True)
        if self._fh is not None:
            self._fh.flush()
            os.fsync(self._fh.fileno())
        tmp = self.out.with_name(self.out.name + ".tmp")
        pq.write_table(tbl, tmp)
        os.replace(tmp, self.out)
        if csv:
            write_csv(tbl, csv_path(self.out))
        return tbl


_TYPES = {
    "index": "int64",
    "wall_time_s": "float64",
    "rayon_num_threads": "int64",
    "n_sbs": "int64",
}


def _column(pa: Any, name: str, values: list[Any]) -> Any:
    """An Arrow column; a column whose values mix kinds (a scalar here, a list there)
    is stored as JSON text rather than refused."""
    if name in _TYPES:
        return pa.array(values, type=getattr(pa, _TYPES[name])())
    if all(v is None for v in values):
        return pa.array(values, type=pa.string())
    try:
        return pa.array(values)
    except (pa.ArrowInvalid, pa.ArrowTypeError, TypeError, OverflowError):
        return pa.array([None if v is None else json.dumps(v) for v in values], type=pa.string())


def write_csv(table: Any, path: Path) -> Path:
    """The table as CSV; list columns as JSON text."""
    pa, pacsv = _pyarrow(), _pyarrow("pyarrow.csv")
    cols = {}
    for name in table.column_names:
        col = table.column(name)
        if pa.types.is_nested(col.type):
            col = pa.array([None if v is None else json.dumps(v) for v in col.to_pylist()], type=pa.string())
        cols[name] = col
    tmp = path.with_name(path.name + ".tmp")
    pacsv.write_csv(pa.table(cols), tmp)
    os.replace(tmp, path)
    return path
