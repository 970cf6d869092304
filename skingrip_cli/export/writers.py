"""Table writers: CSV (the csv module, streamed) and Parquet (pyarrow, optional), and sidecars.

A column is described once (``Column``) and the description serves both the file's types and its
JSON sidecar (BIDS-style: ``Description``, ``Units``, ``Levels``).
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Sequence

from skingrip_cli.errors import UsageError

FORMATS = ("csv", "parquet")
PARQUET_HINT = "pip install skingrip-cli[parquet]"


@dataclass(frozen=True)
class Column:
    name: str
    type: str  # string | integer | number | boolean
    description: str
    units: str | None = None
    levels: dict | None = None

    def sidecar(self) -> dict:
        d: dict[str, Any] = {"Description": self.description, "DataType": self.type}
        if self.units:
            d["Units"] = self.units
        if self.levels:
            d["Levels"] = {str(k): v for k, v in self.levels.items()}
        return d


def require_pyarrow():
    """pyarrow, or a UsageError saying how to get it (``--format parquet`` without the extra)."""
    try:
        import pyarrow  # noqa: F401
        import pyarrow.parquet  # noqa: F401
    except ImportError:
        raise UsageError(f"--format parquet needs pyarrow, which is not installed: {PARQUET_HINT}") from None
    return pyarrow


def check_format(fmt: str) -> str:
    if fmt not in FORMATS:
        raise UsageError(f"unknown --format {fmt!r}: choose csv or parquet (or redcap, for REDCap's import files)")
    if fmt == "parquet":
        require_pyarrow()
    return fmt


def _csv_cell(value):
    if value is True:
        return "true"
    if value is False:
        return "false"
    if isinstance(value, float) and not math.isfinite(value):
        return "" if math.isnan(value) else repr(value)
    return value


def write_table(path: Path, columns: list[Column], rows: Iterable[dict], fmt: str) -> int:
    """Write rows (dicts keyed by column name) as ``path`` + .csv/.parquet. Returns the row count."""
    names = [c.name for c in columns]
    if fmt == "csv":
        n = 0
        with open(path.with_suffix(".csv"), "w", newline="", encoding="utf-8") as f:
            w = csv.writer(f, lineterminator="\n")
            w.writerow(names)
            for r in rows:
                w.writerow([_csv_cell(r.get(k)) for k in names])
                n += 1
        return n
    rows = list(rows)
    write_parquet(path.with_suffix(".parquet"), columns, [[r.get(k) for k in names] for r in rows])
    return len(rows)


def stream_csv(path: Path, header: list[str], cursor) -> None:
    """Rows straight from a sqlite cursor into a CSV file (no per-cell Python work)."""
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(header)
        w.writerows(cursor)


_ARROW = {"string": "string", "integer": "int64", "number": "float64", "boolean": "bool_"}


def write_parquet(path: Path, columns: list[Column], rows: list) -> None:
    pa = require_pyarrow()
    import pyarrow.parquet as pq

    fields = [pa.field(c.name, getattr(pa, _ARROW[c.type])()) for c in columns]
    cols: list[Sequence[Any]] = list(zip(*rows)) if rows else [[] for _ in columns]
    arrays = []
    for c, f, values in zip(columns, fields, cols):
        vals = list(values)
        if c.type == "boolean":
            vals = [None if v is None else bool(v) for v in vals]
        elif c.type == "integer":
            vals = [None if v is None else int(v) for v in vals]
        elif c.type == "number":
            vals = [None if v is None else float(v) for v in vals]
        elif c.type == "string":
            vals = [None if v is None else str(v) for v in vals]
        arrays.append(pa.array(vals, type=f.type))
    pq.write_table(pa.Table.from_arrays(arrays, schema=pa.schema(fields)), str(path))


def write_json(path: Path, doc) -> None:
    path.write_text(json.dumps(doc, indent=2, ensure_ascii=False, allow_nan=False) + "\n", encoding="utf-8")


def table_sidecar(description: str, columns: list[Column], extra: dict | None = None) -> dict:
    doc: dict[str, Any] = {"Description": description, "Columns": [c.name for c in columns]}
    if extra:
        doc.update(extra)
    for c in columns:
        doc[c.name] = c.sidecar()
    return doc
