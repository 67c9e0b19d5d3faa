"""A sweep's report as numbers, read from its results store: what ``viz.report`` draws and writes up.

:func:`read_report` reads the finished and failed trials, the LLM metrics and decisions of a store and
computes every number of the report: the per-cell summary against the baseline
(``experiments.summary``), the tests, saturation and nest measures, the team-size check, the LLM
operations and the mean deposit curves (``experiments.analysis``).  :func:`write_tables` writes its tables
as CSV (``cells.csv``, ``totals.csv``, ``team_size.csv`` and, for LLM policies, ``llm.csv``).  Nothing
here draws; the figures and ``report.md`` are ``viz.report.write_report``'s.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from llmforage.experiments import analysis
from llmforage.experiments.store import ResultsStore
from llmforage.experiments.summary import order_policies, policy_totals, summary_table


@dataclass(frozen=True)
class SweepReport:
    """Every number of a sweep's report.

    ``rows``/``failed``: the store's finished and failed trial rows; ``tidy``: one dict per finished trial
    with the keys ``experiments.summary`` reads; ``table``: ``summary_table``; ``totals``: ``policy_totals``;
    ``cells``: the table's rows with ``analysis.cell_measures`` merged in (no gain for the baseline);
    ``team``: ``analysis.team_size_check``; ``llm``: ``analysis.llm_operations`` (empty without LLM
    policies); ``curves``: ``analysis.mean_curves``.
    """

    meta: dict[str, Any]
    baseline: str
    policies: list[str]
    rows: list[dict[str, Any]]
    failed: list[dict[str, Any]]
    tidy: list[dict[str, Any]]
    table: list[dict[str, Any]]
    totals: list[dict[str, Any]]
    cells: list[dict[str, Any]]
    team: list[dict[str, Any]]
    llm: list[dict[str, Any]]
    curves: dict[tuple, dict[str, Any]]


def read_report(store_path: str | Path, baseline: str | None = None) -> SweepReport:
    """The report of the store at ``store_path`` against ``baseline`` (default: the experiment's own).

    Raises ``ValueError`` when the store holds no finished trial or the baseline has none.
    """
    with ResultsStore.open_existing(store_path) as store:
        meta = store.meta()
        rows = store.trial_rows()
        failed = store.trial_rows(status="failed")
        metrics = store.llm_metrics()
        decisions = store.decisions() if metrics else []
    if not rows:
        raise ValueError(f"{store_path}: no finished trials to report")
    baseline = baseline or meta.get("baseline")
    policies = order_policies(sorted({r["policy"] for r in rows}))
    if baseline not in policies:
        raise ValueError(f"baseline {baseline!r} has no trials; policies: {policies}")
    tidy = [
        {"policy": r["policy"], "distribution": r["distribution"], "robots": r["robots"], "arena": r["arena"],
         "deposited": r["deposited"]}
        for r in rows
    ]  # fmt: skip
    table = summary_table(tidy, baseline=baseline)
    measures = analysis.cell_measures(rows, baseline)
    by_key = {(m["distribution"], m["robots"], m["arena"], m["policy"]): m for m in measures}
    cells = []
    for entry in table:
        m = by_key[(entry["distribution"], entry["robots"], float(entry["arena"]), entry["policy"])]
        row = {**entry, **{k: v for k, v in m.items() if k not in entry}}
        if entry["policy"] == baseline:  # nothing to compare the baseline with
            row["gain"] = row["rel_improvement"] = None
        cells.append(row)
    return SweepReport(
        meta=meta,
        baseline=baseline,
        policies=policies,
        rows=rows,
        failed=failed,
        tidy=tidy,
        table=table,
        totals=policy_totals(table),
        cells=cells,
        team=analysis.team_size_check(rows),
        llm=analysis.llm_operations(metrics, decisions),
        curves=analysis.mean_curves(rows),
    )


def write_csv(path: Path, rows: list[dict[str, Any]]) -> Path:
    """``rows`` as CSV with the union of their keys (first seen first); non-finite floats and None empty."""
    keys: list[str] = []
    for row in rows:
        keys += [k for k in row if k not in keys]
    with path.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=keys)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: _csv_value(row.get(k)) for k in keys})
    return path


def _csv_value(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return ""
    if isinstance(value, list | dict):
        return str(value)
    return "" if value is None else value


def write_tables(report: SweepReport, out_dir: str | Path) -> dict[str, Path]:
    """Write the report's tables as CSV under ``out_dir`` (made if missing); returns name -> path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = {
        "cells": write_csv(out / "cells.csv", report.cells),
        "totals": write_csv(out / "totals.csv", report.totals),
        "team_size": write_csv(out / "team_size.csv", report.team),
    }
    if report.llm:
        files["llm"] = write_csv(out / "llm.csv", report.llm)
    return files


__all__ = ["SweepReport", "read_report", "write_csv", "write_tables"]
