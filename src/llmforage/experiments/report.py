"""A sweep's report as numbers, read from its results store: what ``viz.report`` draws and writes up.

:func:`read_report` reads the finished and failed trials, the LLM metrics and decisions of a store and
computes every number of the report: the per-cell summary against the baseline
(``experiments.summary``), the tests, saturation and nest measures, the team-size check, the LLM
operations and the mean deposit curves (``experiments.analysis``).  :func:`write_tables` writes its tables
as CSV (``cells.csv``, ``totals.csv``, ``team_size.csv``, for LLM policies ``llm.csv``, with a
per-configuration oracle ``transfer.csv`` and ``transfer_totals.csv``, and ``relative.csv`` and
``relative_totals.csv``: every policy against each baseline).  Nothing
here draws; the figures and ``report.md`` are ``viz.report.write_report``'s.
"""

from __future__ import annotations

import csv
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from llmforage.config.experiment import policy_roles
from llmforage.experiments import analysis
from llmforage.experiments.store import ResultsStore
from llmforage.experiments.summary import (
    order_policies,
    policy_totals,
    relative_tables,
    relative_totals,
    summary_table,
    transfer_table,
    transfer_totals,
)


@dataclass(frozen=True)
class SweepReport:
    """Every number of a sweep's report.

    ``rows``/``failed``: the store's finished and failed trial rows; ``tidy``: one dict per finished trial
    with the keys ``experiments.summary`` reads; ``table``: ``summary_table``; ``totals``: ``policy_totals``;
    ``cells``: the table's rows with ``analysis.cell_measures`` merged in (no gain for the baseline);
    ``team``: ``analysis.team_size_check``; ``llm``: ``analysis.llm_operations`` (empty without LLM
    policies); ``curves``: ``analysis.mean_curves``.

    Baselines and transfer (docs/llm-foraging.md, "Baselines and transfer"): ``oracle`` (the
    per-configuration GA, or None), ``baselines`` (the policies the relative tables compare with) and
    ``compared`` (the policies that are neither: LLM-Foraging, a learned policy, ...), each in the order of
    the experiment file the store holds (:func:`store_roles`); ``transfer``/``transfer_totals``:
    ``summary.transfer_table``/``transfer_totals`` against the oracle (empty without one);
    ``relative``/``relative_totals``: ``summary.relative_tables``/``relative_totals`` against each baseline.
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
    oracle: str | None = None
    baselines: list[str] = field(default_factory=list)
    compared: list[str] = field(default_factory=list)
    transfer: list[dict[str, Any]] = field(default_factory=list)
    transfer_totals: list[dict[str, Any]] = field(default_factory=list)
    relative: list[dict[str, Any]] = field(default_factory=list)
    relative_totals: list[dict[str, Any]] = field(default_factory=list)


def store_roles(
    meta: dict[str, Any], policies: list[str], baseline: str
) -> tuple[str | None, list[str], list[str]]:
    """The oracle, the baselines and the policies other than those, in the order of the experiment file
    the store holds (``config.experiment.policy_roles``: its ``oracle``/``baselines`` keys, else by policy
    kind), kept to ``policies`` (those with trials; any the file lacks last).  A store without its file:
    no oracle, ``baseline`` as the only baseline."""
    try:
        data = tomllib.loads(meta.get("experiment_toml") or "")
    except tomllib.TOMLDecodeError:
        data = {}
    entries = [p for p in data.get("policies") or [] if isinstance(p, dict)]
    exp = data.get("experiment") or {}
    pairs = [(str(p.get("name")), str(p.get("kind"))) for p in entries]
    oracle, baselines = policy_roles(pairs, exp.get("oracle"), exp.get("baselines"))
    if not entries:
        baselines = [baseline]
    order = [*(name for name, _ in pairs if name in policies), *(p for p in policies if p not in dict(pairs))]
    oracle = oracle if oracle in policies else None
    baselines = [b for b in baselines if b in policies]
    return oracle, baselines, [p for p in order if p not in baselines and p != oracle]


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
    oracle, baselines, compared = store_roles(meta, policies, baseline)
    transfer = transfer_table(tidy, oracle) if oracle is not None else []
    relative = relative_tables(tidy, baselines)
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
        oracle=oracle,
        baselines=baselines,
        compared=compared,
        transfer=transfer,
        transfer_totals=transfer_totals(transfer),
        relative=relative,
        relative_totals=relative_totals(relative),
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
    for name in ("transfer", "transfer_totals", "relative", "relative_totals"):
        rows = getattr(report, name)
        if rows:
            files[name] = write_csv(out / f"{name}.csv", rows)
    return files


__all__ = ["SweepReport", "read_report", "write_csv", "write_tables"]
