"""The sweep's table: one row per flight, its swept values and every summary key, as
DIR/results.parquet (pyarrow) and DIR/results.csv.

Columns: `flight` (the id: DIR/flights/<id>/), the swept values by their axis keys
(`seed`, `gains.pitch_kp`, `faults.udp.delay_s`, ...), then the summary's keys; a nested
section of the summary (`wire`, `failsafe`, ...) is flattened with dots
(`wire.lockstep.ticks`), `config` is kept whole as a JSON string. Lists stay lists in the
parquet file and are JSON in the CSV.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from .spec import Flight


def flatten(summary: dict, prefix: str = "") -> dict:
    out = {}
    for key, value in summary.items():
        name = f"{prefix}{key}"
        if key == "config" and not prefix:
            out[name] = json.dumps(value, sort_keys=True)
        elif isinstance(value, dict):
            out.update(flatten(value, f"{name}."))
        else:
            out[name] = value
    return out


def rows(flights: list[Flight], summaries: dict[str, dict]) -> list[dict]:
    out = []
    for f in flights:
        if f.id in summaries:
            out.append({"flight": f.id, **f.values, **flatten(summaries[f.id])})
    return out


def write_tables(table: list[dict], out: Path) -> tuple[Path, Path]:
    columns = list(dict.fromkeys(k for row in table for k in row))
    full = [{c: row.get(c) for c in columns} for row in table]
    pq.write_table(pa.Table.from_pylist(full), out / "results.parquet")
    with (out / "results.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns)
        w.writeheader()
        for row in full:
            w.writerow({c: json.dumps(v) if isinstance(v, (list, dict)) else v
                        for c, v in row.items()})
    return out / "results.parquet", out / "results.csv"
