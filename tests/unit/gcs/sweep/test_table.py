"""The results table: CSV floats read back exactly; Parquet holds the same values."""

import csv
import math

import pyarrow.parquet as pq

from gcs.sweep.flight import RunResult
from gcs.sweep.metrics import METRIC_NAMES
from gcs.sweep.table import columns, write_csv, write_parquet


def _result(run_id: int, energy: float, crash: bool, error: str = "") -> RunResult:
    metrics = {name: math.nan for name in METRIC_NAMES}
    metrics.update(crash=crash, crash_reason="tilt" if crash else "", energy_j=energy)
    return RunResult(run_id, 7, (("airframe", "iris"), ("ATC_RAT_RLL_P", 0.1)), metrics, error)


RESULTS = [_result(0, 0.1 + 0.2, False), _result(1, 1 / 3, True, "t=0 s: arm refused")]


def test_columns_are_ids_params_metrics_error():
    assert columns(RESULTS) == ["run_id", "seed", "airframe", "ATC_RAT_RLL_P",
                                *METRIC_NAMES, "error"]  # fmt: skip


def test_csv_floats_round_trip_exactly(tmp_path):
    path = write_csv(RESULTS, tmp_path / "runs.csv")
    with path.open() as f:
        rows = list(csv.DictReader(f))
    assert [float(r["energy_j"]) for r in rows] == [0.1 + 0.2, 1 / 3]
    assert [r["crash"] for r in rows] == ["false", "true"]
    assert rows[0]["overshoot_pct"] == "nan" and rows[1]["error"] == "t=0 s: arm refused"
    assert rows[0]["airframe"] == "iris" and float(rows[0]["ATC_RAT_RLL_P"]) == 0.1


def test_parquet_holds_the_same_table(tmp_path):
    table = pq.read_table(write_parquet(RESULTS, tmp_path / "runs.parquet")).to_pydict()
    assert table["energy_j"] == [0.1 + 0.2, 1 / 3]
    assert table["crash"] == [False, True] and table["run_id"] == [0, 1]
    assert table["crash_reason"] == ["", "tilt"]
