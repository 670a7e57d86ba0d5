"""Output files: the series CSV (appended in whole rows), JSON and text written atomically.

Rows are written one line at a time, flushed and fsync'ed, so a crash leaves a readable file of
complete rows; whole files (summary.json, config.toml) are written to a temporary name and
renamed over the old one.
"""
from __future__ import annotations

import json
import os
from typing import Iterable, Sequence


def write_text_atomic(path: str, text: str) -> None:
    """Write text to path via a temporary file and os.replace (never a half-written file)."""
    tmp = f"{path}.tmp{os.getpid()}"
    with open(tmp, "w", encoding="utf-8") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def write_json_atomic(path: str, obj) -> None:
    """JSON (indented, NaN written as null) via :func:`write_text_atomic`."""
    write_text_atomic(path, json.dumps(_clean(obj), indent=2, allow_nan=False) + "\n")


def _clean(o):
    if isinstance(o, dict):
        return {k: _clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_clean(v) for v in o]
    if isinstance(o, float) and (o != o or o in (float("inf"), float("-inf"))):
        return None
    if hasattr(o, "item"):  # numpy scalar
        return _clean(o.item())
    return o


class SeriesWriter:
    """Appends rows to a CSV with a fixed header; every row is flushed and fsync'ed."""

    def __init__(self, path: str, columns: Sequence[str]):
        self.path, self.columns = path, list(columns)
        self._fh = open(path, "w", encoding="utf-8")
        self._write(",".join(self.columns))

    def _write(self, line: str) -> None:
        self._fh.write(line + "\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def rows(self, rows: Iterable[Sequence[float]]) -> None:
        """Append rows (each as many numbers as columns)."""
        lines = [",".join(repr(float(v)) for v in r) for r in rows]
        if lines:
            self._fh.write("\n".join(lines) + "\n")
            self._fh.flush()
            os.fsync(self._fh.fileno())

    def close(self) -> None:
        self._fh.close()


def read_series(path: str) -> dict:
    """Read a series CSV into {column: list of floats}."""
    with open(path, encoding="utf-8") as fh:
        header = fh.readline().strip().split(",")
        cols = {c: [] for c in header}
        for line in fh:
            if line.strip():
                for c, v in zip(header, line.strip().split(",")):
                    cols[c].append(float(v))
    return cols
