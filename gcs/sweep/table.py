"""The results table: one row per run (id, seed, parameters, metrics, error), CSV and Parquet.

Why: a sweep's product is a table the user loads into pandas, polars or a spreadsheet. CSV is
always written; floats are written with `repr` (shortest round-trip form), so reading the CSV
back gives the exact floats the runs produced. Parquet is written when pyarrow is installed.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from gcs.sweep.flight import RunResult
from gcs.sweep.metrics import METRIC_NAMES


def columns(results: Sequence[RunResult]) -> list[str]:
    """Column names: run_id, seed, every parameter (first-seen order), metrics, error."""
    params: list[str] = []
    for r in results:
        for name, _ in r.params:
            if name not in params:
                params.append(name)
    return ["run_id", "seed", *params, *METRIC_NAMES, "error"]


def rows(results: Sequence[RunResult]) -> list[dict[str, Any]]:
    """One dict per run with every column (a parameter a run lacks is None)."""
    cols = columns(results)
    out = []
    for r in results:
        row: dict[str, Any] = dict.fromkeys(cols)
        row["run_id"], row["seed"], row["error"] = r.run_id, r.seed, r.error
        row.update(dict(r.params))
        row.update(r.metrics)
        out.append(row)
    return out


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return "nan" if math.isnan(value) else repr(value)
    return str(value)


def write_csv(results: Sequence[RunResult], path: str | Path) -> Path:
    """Write `runs.csv`-style output to `path`; returns the path."""
    p = Path(path)
    cols = columns(results)
    with p.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for row in rows(results):
            w.writerow([_cell(row[c]) for c in cols])
    return p


def parquet_available() -> bool:
    """True when pyarrow can be imported."""
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        return False
    return True


def write_parquet(results: Sequence[RunResult], path: str | Path) -> Path:
    """Write the table as Parquet (needs pyarrow: `pip install 'quadsitl[sweep]'`)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    cols = columns(results)
    data = rows(results)
    table = pa.table({c: [row[c] for row in data] for c in cols})
    p = Path(path)
    pq.write_table(table, p)
    return p
