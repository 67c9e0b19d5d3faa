"""The paper's comparison figure, and the summary table as text.

``boxplot_comparison`` mirrors the paper's ``fig:boxplot`` (docs/llm-foraging.md, "Experiment protocol"):
resources deposited per trial, one panel per distribution (clustered, powerlaw, random), boxes grouped by team
size (4, 6, 8, 10) with one sub-position per arena (6×6, 8×8, 10×10 m) holding one box per policy;
LLM-Foraging blue, GA-CPFA orange, rules green.  A single configuration (the demo) gets a plain box plot per
policy.

``format_table`` prints ``experiments.summary.summary_table`` (the numbers behind the paper's Sec. 6 text)
and its ``policy_totals`` as plain text, markdown or a rich table.

Input rows are tidy dicts, one per trial: ``policy``, ``distribution``, ``robots``, ``arena``, ``deposited``.
"""

from __future__ import annotations

import io
import math
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.patches import Patch

from llmforage.experiments.summary import (
    Cell,
    check_rows,
    distribution_key,
    grouped,
    policies_of,
    policy_totals,
    sort_key,
)
from llmforage.viz.scene import new_figure, policy_colours, save_png


def _arena_text(arena: Any) -> str:
    try:
        a = float(arena)
    except (TypeError, ValueError):
        return str(arena)
    return f"{a:g}×{a:g}"


# --- figure ----------------------------------------------------------------------------------------


def _style_boxes(parts: dict, colour: str) -> None:
    for box in parts["boxes"]:
        box.set_facecolor(colour)
        box.set_alpha(0.8)
        box.set_edgecolor("#333333")
    for median in parts["medians"]:
        median.set_color("#111111")
    for flier in parts["fliers"]:
        flier.set_markeredgecolor(colour)


def _box(ax, values: list[float], position: float, width: float, colour: str) -> None:
    parts = ax.boxplot(
        [values],
        positions=[position],
        widths=width,
        patch_artist=True,
        manage_ticks=False,
        flierprops={"marker": "o", "markersize": 3, "markerfacecolor": "none"},
    )
    _style_boxes(parts, colour)


def _legend(fig, policies: list[str], colours: dict[str, str], labels: dict[str, str]) -> None:
    handles = [
        Patch(facecolor=colours[p], edgecolor="#333333", alpha=0.8, label=labels.get(p, p)) for p in policies
    ]
    fig.legend(handles=handles, loc="upper center", ncol=len(handles), frameon=False, fontsize=10)


def _single_cell(
    cell: Cell, by_policy: dict[str, list[float]], policies, colours, labels, title, dpi
) -> object:
    fig = new_figure(max(3.5, 1.4 * len(policies) + 1.5), 4.2, dpi)
    ax = fig.add_axes((0.18, 0.14, 0.77, 0.72))
    jitter = np.random.default_rng(0)  # fixed: the same rows always give the same picture
    for i, policy in enumerate(policies):
        values = by_policy.get(policy, [])
        if not values:
            continue
        _box(ax, values, i, 0.6, colours[policy])
        xs = i + jitter.uniform(-0.12, 0.12, len(values))
        ax.scatter(xs, values, s=12, color="#222222", zorder=3, linewidths=0)
    ticks = [f"{labels.get(p, p)}\nn = {len(by_policy.get(p, []))}" for p in policies]
    ax.set_xticks(range(len(policies)), ticks)
    ax.set_xlim(-0.6, len(policies) - 0.4)
    ax.set_ylabel("resources deposited per trial")
    ax.set_ylim(bottom=0)
    dist, robots, arena = cell
    fig.suptitle(title or f"{dist} · {robots} robots · {_arena_text(arena)} m", fontsize=11)
    ax.grid(axis="y", alpha=0.3)
    return fig


def _grid(cells, policies, colours, labels, title, dpi) -> object:
    dists = sorted({c[0] for c in cells}, key=distribution_key)
    teams = sorted({c[1] for c in cells}, key=sort_key)
    arenas = sorted({c[2] for c in cells}, key=sort_key)
    n_pol, n_ar = len(policies), len(arenas)
    group_width = n_ar + 0.6  # 0.6 of a sub-position between team-size groups
    width = 0.8 / n_pol
    panel_w = max(3.2, 0.2 * n_pol * n_ar * len(teams) + 0.8)
    fig = new_figure(panel_w * len(dists), 4.6, dpi)
    for d, dist in enumerate(dists):
        left = d / len(dists)
        ax = fig.add_axes((left + 0.06 / len(dists) + 0.02, 0.2, 0.9 / len(dists) - 0.04, 0.66))
        sub_pos, sub_lab = [], []
        for g, team in enumerate(teams):
            for a, arena in enumerate(arenas):
                centre = g * group_width + a
                sub_pos.append(centre)
                sub_lab.append(_arena_text(arena))
                for p, policy in enumerate(policies):
                    values = cells.get((dist, team, arena), {}).get(policy, [])
                    if values:
                        _box(ax, values, centre + (p - (n_pol - 1) / 2) * width, 0.9 * width, colours[policy])
            if g:
                ax.axvline(g * group_width - 0.8, color="#bbbbbb", lw=0.8, ls=":")
            ax.text(
                g * group_width + (n_ar - 1) / 2,
                -0.16,
                f"{team} robots",
                transform=ax.get_xaxis_transform(),
                ha="center",
                va="top",
                fontsize=9,
            )
        ax.set_xticks(sub_pos, sub_lab, fontsize=7, rotation=0 if n_ar * len(teams) <= 12 else 45)
        ax.set_xlim(-0.7, (len(teams) - 1) * group_width + n_ar - 0.3)
        ax.set_title(dist, fontsize=11)
        ax.set_ylim(bottom=0)  # counts: a zero baseline keeps box heights comparable across panels
        ax.grid(axis="y", alpha=0.3)
        if d == 0:
            ax.set_ylabel("resources deposited per trial")
    _legend(fig, policies, colours, labels)
    if title:
        fig.suptitle(title, y=0.995, va="top", fontsize=11)
    return fig


def boxplot_comparison(
    rows: Iterable[Mapping[str, Any]],
    path: str | Path,
    policies: list[str] | None = None,
    colours: dict[str, str] | None = None,
    labels: dict[str, str] | None = None,
    title: str | None = None,
    dpi: float = 150.0,
) -> Path:
    """Write the box-plot comparison of ``rows`` (one per trial) as a PNG and return its path.

    ``policies`` fixes which policies appear and their order (default: LLM first, then the GA baseline, rules,
    the rest); ``colours`` and ``labels`` override a policy's colour or legend text.
    """
    rows = check_rows(rows)
    policies = policies_of(rows, policies)
    cols = policy_colours(policies, colours)
    labels = dict(labels or {})
    cells = grouped(rows)
    if len(cells) == 1:
        ((cell, by_policy),) = cells.items()
        fig = _single_cell(cell, by_policy, policies, cols, labels, title, dpi)
    else:
        fig = _grid(cells, policies, cols, labels, title, dpi)
    return save_png(fig, path)


# --- tables ----------------------------------------------------------------------------------------


def _pct(value: float | None) -> str:
    return "" if value is None or not math.isfinite(value) else f"{100 * value:+.1f}%"


def _num(value: float | None, digits: int = 1, sign: bool = False) -> str:
    if value is None:
        return ""
    return f"{value:+.{digits}f}" if sign else f"{value:.{digits}f}"


_COLUMNS = ("distribution", "robots", "arena", "policy", "n", "mean", "sd", "gain", "rel. impr.", "wins")


def _cells_text(row: dict[str, Any]) -> list[str]:
    return [
        row["distribution"],
        str(row["robots"]),
        _arena_text(row["arena"]),
        row["policy"],
        str(row["n"]),
        _num(row["mean"]),
        _num(row["sd"]),
        "" if row["policy"] == row["baseline"] else _num(row["gain"], sign=True),
        "" if row["policy"] == row["baseline"] else _pct(row["rel_improvement"]),
        str(row["wins"]),
    ]


def _totals_lines(table: list[dict[str, Any]]) -> list[str]:
    lines = []
    totals = policy_totals(table)
    for t in (t for t in totals if t["scope"] == "all"):
        scopes = [d for d in totals if d["policy"] == t["policy"] and d["scope"] != "all"]
        # One distribution only: its line would repeat the overall one.
        per_dist = ", ".join(
            f"{d['scope']} {_pct(d['mean_rel_improvement'])}" for d in scopes if len(scopes) > 1
        )
        lines.append(
            f"{t['policy']} vs {t['baseline']}: wins {t['wins']} of {t['cells']} cells "
            f"({t['ties']} tied, {t['losses']} lost); mean relative improvement "
            f"{_pct(t['mean_rel_improvement']) or 'n/a'}; mean gain {_num(t['mean_gain'], sign=True)} "
            f"resources per trial" + (f" ({per_dist})" if per_dist else "")
        )
    return lines


def format_table(table: list[dict[str, Any]], style: str = "plain") -> str:
    """``summary_table`` output as text: ``plain`` (aligned columns), ``markdown`` or ``rich`` (a rich
    table rendered to a string), followed by the totals against the baseline."""
    body = [_cells_text(r) for r in table]
    totals = _totals_lines(table)
    if style == "rich":
        from rich.console import Console
        from rich.table import Table

        rich_table = Table(show_lines=False)
        for i, name in enumerate(_COLUMNS):
            rich_table.add_column(name, justify="left" if i in (0, 3) else "right")
        for cells in body:
            rich_table.add_row(*cells)
        buffer = io.StringIO()
        console = Console(file=buffer, width=140, force_terminal=False, color_system=None)
        console.print(rich_table)
        for line in totals:
            console.print(line, highlight=False, markup=False)
        return buffer.getvalue().rstrip("\n")
    if style == "markdown":
        lines = ["| " + " | ".join(_COLUMNS) + " |", "|" + "|".join("---" for _ in _COLUMNS) + "|"]
        lines += ["| " + " | ".join(cells) + " |" for cells in body]
        return "\n".join(lines + (["", *totals] if totals else []))
    if style != "plain":
        raise ValueError(f"style = {style!r}; allowed: plain, markdown, rich")
    widths = [max(len(h), *(len(c[i]) for c in body)) for i, h in enumerate(_COLUMNS)]

    def line(cells: list[str] | tuple[str, ...]) -> str:
        return "  ".join(
            c.ljust(w) if i in (0, 3) else c.rjust(w)
            for i, (c, w) in enumerate(zip(cells, widths, strict=True))
        ).rstrip()

    lines = [line(_COLUMNS), line(["-" * w for w in widths])] + [line(c) for c in body]
    return "\n".join(lines + (["", *totals] if totals else []))
