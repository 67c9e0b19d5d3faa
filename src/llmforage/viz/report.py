"""A sweep's report from its results store: the paper's figure and tables, and what the paper did not show
(the paper's experiment in one command; docs/llm-foraging.md, "Experiment protocol").

The numbers come from ``experiments.report.read_report``; this module draws them and writes them up.
``write_report(store, out_dir)`` writes

- ``boxplot.png``: resources per trial, one panel per distribution, grouped by team size, one box per arena
  and policy (viz.plots.boxplot_comparison, the paper's ``fig:boxplot``);
- ``curves.png``: mean deposits over time per cell and policy, with the number of items (saturation);
- ``cells.csv``: per cell and policy the mean, sd, gain and relative improvement over the baseline, win,
  the Mann-Whitney U test with its effect size, the bootstrap interval of the difference, the fraction of
  items collected, times to 50 % and 90 % of the items and the area under the curve, and the nest
  measures (deposits per minute, the queue within 1 m, avoidance near the nest);
- ``totals.csv``, ``team_size.csv`` and, for LLM policies, ``llm.csv``;
- with a per-configuration GA in the store, ``transfer.csv`` and ``transfer_totals.csv``: each other
  policy's mean deposits over the oracle's, per cell and averaged; ``relative.csv`` and
  ``relative_totals.csv``: every policy's relative improvement against each baseline in turn
  (docs/llm-foraging.md, "Baselines and transfer");
- ``report.md``: the headline in the paper's form (cells won, mean per-cell relative improvement, mean
  absolute gain, per distribution), the transfer table, the relative improvement against each baseline
  (a policy-by-baseline summary, and the paper's per-cell table for every policy that is no baseline), the
  team-size check, the per-cell table, LLM operations, the figures.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from llmforage.experiments.report import SweepReport, read_report, write_tables
from llmforage.viz.plots import boxplot_comparison, format_table
from llmforage.viz.scene import new_figure, policy_colours, save_png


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


def _cell_order(rows) -> list[tuple]:
    from llmforage.experiments.summary import distribution_key, sort_key

    keys = dict.fromkeys((r["distribution"], r["robots"], r["arena"]) for r in rows)
    return sorted(keys, key=lambda c: (distribution_key(c[0]), sort_key(c[1]), sort_key(c[2])))


def _pct(value: float | None) -> str:
    return "" if value is None else f"{100 * value:+.1f}%"


def _grid_table(
    rows, columns: list[str], column_key: str, value_key: str, text, totals, total_key: str, extra=None
) -> list[str]:
    """A markdown table: one row per cell (distribution, robots, arena), one column per ``columns`` entry
    (rows matched on ``column_key``), the cell ``text(row[value_key])``; then a mean row per scope from
    ``totals`` (matched on ``column_key`` and ``scope``, value ``total_key``).  ``extra``: (title, cell ->
    text), a column before the others."""
    head = ["distribution", "robots", "arena", *([extra[0]] if extra else []), *columns]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    by = {(r["distribution"], r["robots"], r["arena"], r[column_key]): r for r in rows}
    for cell in _cell_order(rows):
        values = [text(by[(*cell, c)][value_key]) if (*cell, c) in by else "" for c in columns]
        first = [extra[1](cell)] if extra else []
        lines.append("| " + " | ".join([cell[0], str(cell[1]), f"{cell[2]:g}", *first, *values]) + " |")
    by_scope = {(t[column_key], t["scope"]): t for t in totals}
    scopes = dict.fromkeys(t["scope"] for t in totals if t["scope"] != "all")
    for scope in [*scopes, "all"]:
        values = [text(by_scope[(c, scope)][total_key]) if (c, scope) in by_scope else "" for c in columns]
        label = "**mean, all cells**" if scope == "all" else f"mean, {scope}"
        lines.append("| " + " | ".join([label, "", "", *([""] if extra else []), *values]) + " |")
    return lines


def _transfer_lines(report: SweepReport) -> list[str]:
    if report.oracle is None:
        return []
    policies = [*report.compared, *(b for b in report.baselines if b != report.oracle)]
    oracle_means = {(r["distribution"], r["robots"], r["arena"]): r["oracle_mean"] for r in report.transfer}
    return [
        f"## Transfer: mean deposits relative to the per-configuration GA ({report.oracle})",
        "",
        f"Each cell: a policy's mean deposits over {report.oracle}'s in that cell (1.00: as good as a GA "
        "tuned for that very cell; 1 - ratio is what the policy gives up there, for the GA-CPFAs the cost "
        "of training on one cell).  Mean rows: the mean of the per-cell ratios (`transfer_totals.csv` "
        "also has the pooled ratio, total deposits over the oracle's).",
        "",
        *_grid_table(
            report.transfer, policies, "policy", "ratio", lambda v: _fmt_ratio(v),
            report.transfer_totals, "mean_ratio",
            extra=(f"{report.oracle} mean", lambda cell: _fmt_num(oracle_means.get(cell))),
        ),
        "",
    ]  # fmt: skip


def _fmt_ratio(value: float | None) -> str:
    return "" if value is None else f"{value:.2f}"


def _fmt_num(value: float | None) -> str:
    return "" if value is None else f"{value:.1f}"


def _relative_lines(report: SweepReport) -> list[str]:
    if not report.relative:
        return []
    baselines = list(report.baselines)
    ordered = [*report.compared, *baselines, *([report.oracle] if report.oracle else [])]
    policies = [p for p in dict.fromkeys(ordered) if any(r["policy"] == p for r in report.relative)]
    totals = {(t["policy"], t["baseline"], t["scope"]): t for t in report.relative_totals}
    scopes = list(dict.fromkeys(t["scope"] for t in report.relative_totals if t["scope"] != "all"))
    lines = [
        "## Relative improvement against each baseline",
        "",
        "The paper's measure, (policy mean - baseline mean) / baseline mean per cell, averaged over the "
        "cells, with each baseline in turn (rows: the policy, columns: the baseline; in brackets the cells "
        "it wins).  How much of an improvement the choice of baseline alone explains.",
        "",
    ]
    for scope in ["all", *scopes]:
        lines += [
            f"### {'All cells' if scope == 'all' else scope}",
            "",
            "| policy | " + " | ".join(f"vs {b}" for b in baselines) + " |",
            "|" + "---|" * (len(baselines) + 1),
        ]
        for policy in policies:
            cells = []
            for b in baselines:
                t = totals.get((policy, b, scope))
                won = "" if t is None else f" ({t['wins']}/{t['cells']})"
                cells.append("" if t is None else (_pct(t["mean_rel_improvement"]) or "n/a") + won)
            lines.append(f"| {policy} | " + " | ".join(cells) + " |")
        lines.append("")
    for policy in report.compared:
        mine = [r for r in report.relative if r["policy"] == policy]
        if not mine:
            continue
        lines += [
            f"### {policy} against each baseline, per cell (the paper's table)",
            "",
            *_grid_table(
                mine, baselines, "baseline", "rel_improvement", lambda v: _pct(v) or "n/a",
                [t for t in report.relative_totals if t["policy"] == policy], "mean_rel_improvement",
            ),
            "",
        ]  # fmt: skip
    return lines


def write_report(store_path: str | Path, out_dir: str | Path, baseline: str | None = None) -> dict[str, Any]:
    """Write the report files; returns their paths and the headline numbers."""
    report = read_report(store_path, baseline)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    colours = policy_colours(report.policies)
    files = {
        "boxplot": boxplot_comparison(report.tidy, out / "boxplot.png", policies=report.policies),
        "curves": _curves_figure(report.curves, report.policies, colours, out / "curves.png"),
        **write_tables(report, out),
    }
    files["report"] = out / "report.md"
    files["report"].write_text(_markdown(report, files))
    return {
        "files": {k: str(v) for k, v in files.items()},
        "totals": report.totals,
        "team_size": report.team,
        "llm": report.llm,
        "oracle": report.oracle,
        "transfer_totals": report.transfer_totals,
        "relative_totals": report.relative_totals,
    }


def _markdown(report: SweepReport, files: dict[str, Path]) -> str:
    meta, rows, failed, baseline = report.meta, report.rows, report.failed, report.baseline
    table, totals, cells, team, llm = report.table, report.totals, report.cells, report.team, report.llm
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
            f"{_pct(rel) or 'n/a'}; mean absolute gain "
            f"{t['mean_gain']:+.1f} resources per trial"
        )
    lines += ["", *_transfer_lines(report), *_relative_lines(report)]
    lines += ["## Team size: do deposits rise with the number of robots?", ""]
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
