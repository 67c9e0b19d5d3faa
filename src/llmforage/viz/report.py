"""A sweep's report from its results store: the paper's figure and tables, and what the paper did not show
(issue "The paper's experiment in one command"; spec/llm-foraging.md, "Figure" and "Reported").

``write_report(store, out_dir)`` writes

- ``boxplot.png``: resources per trial, one panel per distribution, grouped by team size, one box per arena
  and policy (viz.plots.boxplot_comparison, the paper's ``fig:boxplot``);
- ``curves.png``: mean deposits over time per cell and policy, with the number of items (saturation);
- ``cells.csv``: per cell and policy the mean, sd, gain and relative improvement over the baseline, win,
  the Mann-Whitney U test with its effect size, the bootstrap interval of the difference, the fraction of
  items collected, times to 50 % and 90 % of the items and the area under the curve, and the nest
  measures (issue 11: deposits per minute, the queue within 1 m, avoidance near the nest);
- ``totals.csv``, ``team_size.csv`` and, for LLM policies, ``llm.csv``;
- ``report.md``: the headline in the paper's form (cells won, mean per-cell relative improvement, mean
  absolute gain, per distribution), the team-size check, the per-cell table, LLM operations, the figures.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

from llmforage.experiments import analysis
from llmforage.experiments.store import ResultsStore
from llmforage.viz.plots import boxplot_comparison, format_table, policy_totals, summary_table
from llmforage.viz.scene import new_figure, order_policies, policy_colours, save_png


def _write_csv(path: Path, rows: list[dict[str, Any]]) -> Path:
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


def _curves_figure(curves: dict, policies: list[str], colours: dict[str, str], path: Path) -> Path:
    keys = list(curves)
    cols = min(6, len(keys))
    rows = math.ceil(len(keys) / cols)
    fig = new_figure(2.6 * cols, 2.1 * rows + 0.5, dpi=110)
    for i, key in enumerate(keys):
        ax = fig.add_subplot(rows, cols, i + 1)
        entry = curves[key]
        for policy in policies:
            if policy in entry["policies"]:
                ax.plot(entry["grid"], entry["policies"][policy], color=colours[policy], lw=1.4, label=policy)
        ax.axhline(entry["items"], color="#777777", lw=0.8, ls="--")
        ax.set_title(key[1], fontsize=7)
        ax.tick_params(labelsize=6)
        ax.set_ylim(0, entry["items"] * 1.05)
    handles, labels = fig.axes[0].get_legend_handles_labels()
    top = 1.0 - 0.55 / fig.get_figheight()
    fig.suptitle("mean deposits over time (dashed: items in the arena)", fontsize=9, y=0.995)
    fig.legend(
        handles, labels, loc="upper center", bbox_to_anchor=(0.5, top + 0.3 / fig.get_figheight()),
        ncol=len(policies), fontsize=8, frameon=False,
    )  # fmt: skip
    fig.tight_layout(rect=(0, 0, 1, top))
    return save_png(fig, path)


def _fmt(value: Any, digits: int = 3) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return ""
    return f"{value:.{digits}g}" if isinstance(value, float) else str(value)


def write_report(store_path: str | Path, out_dir: str | Path, baseline: str | None = None) -> dict[str, Any]:
    """Write the report files; returns their paths and the headline numbers."""
    out = Path(out_dir)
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
    out.mkdir(parents=True, exist_ok=True)
    tidy = [
        {"policy": r["policy"], "distribution": r["distribution"], "robots": r["robots"], "arena": r["arena"],
         "deposited": r["deposited"]}
        for r in rows
    ]  # fmt: skip
    table = summary_table(tidy, baseline=baseline)
    totals = policy_totals(table)
    measures = analysis.cell_measures(rows, baseline)
    by_key = {(m["distribution"], m["robots"], m["arena"], m["policy"]): m for m in measures}
    cells = []
    for entry in table:
        m = by_key[(entry["distribution"], entry["robots"], float(entry["arena"]), entry["policy"])]
        row = {**entry, **{k: v for k, v in m.items() if k not in entry}}
        if entry["policy"] == baseline:  # nothing to compare the baseline with
            row["gain"] = row["rel_improvement"] = None
        cells.append(row)
    team = analysis.team_size_check(rows)
    llm = analysis.llm_operations(metrics, decisions)
    colours = policy_colours(policies)
    files = {
        "boxplot": boxplot_comparison(tidy, out / "boxplot.png", policies=policies),
        "curves": _curves_figure(analysis.mean_curves(rows), policies, colours, out / "curves.png"),
        "cells": _write_csv(out / "cells.csv", cells),
        "totals": _write_csv(out / "totals.csv", totals),
        "team_size": _write_csv(out / "team_size.csv", team),
    }
    if llm:
        files["llm"] = _write_csv(out / "llm.csv", llm)
    files["report"] = out / "report.md"
    files["report"].write_text(
        _markdown(meta, rows, failed, table, totals, cells, team, llm, baseline, files)
    )
    return {"files": {k: str(v) for k, v in files.items()}, "totals": totals, "team_size": team, "llm": llm}


def _markdown(meta, rows, failed, table, totals, cells, team, llm, baseline, files) -> str:
    trials_per = {}
    for r in rows:
        trials_per.setdefault(r["policy"], 0)
        trials_per[r["policy"]] += 1
    lines = [
        f"# {meta.get('experiment', 'experiment')}: results",
        "",
        f"- experiment file sha256 `{meta.get('experiment_sha256', '')[:16]}`, llmforage "
        f"{meta.get('package_version', '?')}, engine `{meta.get('engine', '?')}`, controller "
        f"{meta.get('controller', '?')}, robot {meta.get('robot', '?')}",
        "- trials: " + ", ".join(f"{p} {n}" for p, n in trials_per.items()) + f"; failed: {len(failed)}",
        f"- baseline: {baseline}",
        "",
        "## Headline (the paper's form)",
        "",
    ]
    for t in totals:
        scope = "all cells" if t["scope"] == "all" else t["scope"]
        rel = t["mean_rel_improvement"]
        lines.append(
            f"- {t['policy']} vs {t['baseline']}, {scope}: wins {t['wins']} of {t['cells']} "
            f"({t['ties']} tied, {t['losses']} lost); mean per-cell relative improvement "
            f"{'n/a' if rel is None else f'{100 * rel:+.1f}%'}; mean absolute gain "
            f"{t['mean_gain']:+.1f} resources per trial"
        )
    lines += ["", "## Team size: do deposits rise with the number of robots?", ""]
    for policy in sorted({t["policy"] for t in team}):
        mine = [t for t in team if t["policy"] == policy]
        rising = sum(t["rising"] for t in mine)
        lines.append(f"- {policy}: rising in {rising} of {len(mine)} arena-distribution groups")
        lines += [
            f"  - not rising: {t['distribution']} {t['arena']:g} m: "
            + ", ".join(f"{n} robots {m:.1f}" for n, m in zip(t["robots"], t["means"], strict=True))
            for t in mine
            if not t["rising"]
        ]
    lines += ["", "## Per cell", "", format_table(table, style="markdown"), ""]
    lines += [
        "### Tests against the baseline and saturation",
        "",
        "| cell | policy | Mann-Whitney U | p | effect r | 95% CI of difference | paired | fraction "
        "| t50 s (n) | t90 s (n) | AUC |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c in cells:
        ci = "" if c["diff_ci_low"] is None else f"[{c['diff_ci_low']:+.1f}, {c['diff_ci_high']:+.1f}]"
        lines.append(
            f"| {c['label']} | {c['policy']} | {_fmt(c['u'])} | {_fmt(c['p_value'])} "
            f"| {_fmt(c['effect_size'])} "
            f"| {ci} | {'' if c['paired'] is None else ('yes' if c['paired'] else 'no')} | "
            f"{c['fraction_collected']:.3f} | {_fmt(c['t50_s'], 4)} ({c['t50_reached']}/{c['n']}) | "
            f"{_fmt(c['t90_s'], 4)} ({c['t90_reached']}/{c['n']}) | {c['auc']:.3f} |"
        )
    saturated = sum(1 for c in cells if c["fraction_collected"] > 0.9)
    lines += [
        "",
        f"{saturated} of {len(cells)} cell-policy pairs collected more than 90 % of their items.",
        "",
        "### At the nest",
        "",
        "Robots within 1 m of the nest centre (mean over time, most at once), and within 1 m the fraction of "
        "robot-time with collision avoidance active and the share of all avoidance time spent there.",
        "",
        "| cell | policy | deposits per minute | queue within 1 m | most | avoidance within 1 m "
        "| share of avoidance within 1 m |",
        "|---|---|---|---|---|---|---|",
    ]
    for c in cells:
        lines.append(
            f"| {c['label']} | {c['policy']} | {_fmt(c['nest_deposits_per_min'])} "
            f"| {_fmt(c['nest_queue_1m_mean'])} | {_fmt(c['nest_queue_1m_max'])} "
            f"| {_fmt(c['nest_avoid_frac_1m'])} | {_fmt(c['nest_avoid_share_1m'])} |"
        )
    lines.append("")
    if llm:
        lines += [
            "## LLM operations",
            "",
            "| policy | model | decisions | calls | cached answers | fallbacks | infeasible "
            "| latency mean / p50 / p95 s | tokens in / out | cost USD | latency model |",
            "|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for m in llm:
            fallbacks = ", ".join(f"{k} {v}" for k, v in m["fallbacks"].items() if v) or "none"
            lat = "/".join(_fmt(m[k]) for k in ("latency_mean_s", "latency_p50_s", "latency_p95_s"))
            cost = "unknown" if m["cost_usd"] is None else f"{m['cost_usd']:.4f}"
            lines.append(
                f"| {m['policy']} | {m['backend']} {m['model']} | {m['decisions']} | {m['calls']} | "
                f"{m['cached_answers']} | {m['fallbacks_total']} ({fallbacks}) | {m['infeasible']} | {lat} | "
                f"{m['tokens_in']} / {m['tokens_out']} | {cost} | {m['latency_model']} |"
            )
        lines.append("")
    lines += [
        "## Figures and files",
        "",
        "![box plot](boxplot.png)",
        "",
        "![deposits over time](curves.png)",
        "",
        *(f"- {name}: `{Path(path).name}`" for name, path in files.items() if name != "report"),
        "",
    ]
    return "\n".join(lines)


__all__ = ["write_report"]
