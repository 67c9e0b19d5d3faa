"""Export a results store to Parquet, one file per table, for analysis in pandas, polars or DuckDB
(docs/design.md, "Results").  Columns keep the store's types; JSON fields (deposit times, profiles, metrics,
cached answers) stay JSON text.
"""

from __future__ import annotations

from pathlib import Path

from llmforage.experiments.store import ResultsStore

TABLES = ("meta", "cells", "tasks", "trials", "decisions", "llm_metrics", "llm_cache")


def export_parquet(store_path: str | Path, out_dir: str | Path) -> dict[str, Path]:
    """Write ``<table>.parquet`` for every table; returns table -> path."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = {}
    with ResultsStore.open_existing(store_path) as store:
        for name in TABLES:
            cur = store.db.execute(f"SELECT * FROM {name}")
            columns = [d[0] for d in cur.description]
            rows = cur.fetchall()
            data = {c: [row[i] for row in rows] for i, c in enumerate(columns)}
            path = out / f"{name}.parquet"
            pq.write_table(pa.table(data), path)
            written[name] = path
    return written
