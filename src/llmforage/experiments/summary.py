"""The numbers behind the paper's Sec. 6 text, from tidy trial rows; no pictures (those are ``viz.plots``).

``summary_table`` gives, per configuration and policy, the mean, sd, n, gain and relative improvement over a
baseline, and wins; ``policy_totals`` the headline figures (cells won, mean per-cell relative improvement,
mean absolute gain, overall and per distribution); ``order_policies`` the order every table and figure lists
policies in (LLM-Foraging first, then the GA baseline, then rules, then the rest).

Input rows are tidy dicts, one per trial: ``policy``, ``distribution``, ``robots``, ``arena``, ``deposited``.
"""

from __future__ import annotations

import re
import statistics
from collections.abc import Iterable, Mapping
from typing import Any

from llmforage.config.models import DISTRIBUTIONS

ROW_KEYS = ("policy", "distribution", "robots", "arena", "deposited")
Cell = tuple[str, Any, Any]  # distribution, robots, arena

#: Families of policy names, in the order tables and figures list them: LLM-Foraging, the GA-tuned CPFA
#: baseline, the scripted rules.  Names are compared lower-case with everything but letters and digits gone.
POLICY_FAMILIES: tuple[frozenset[str], ...] = (
    frozenset({"llm", "llmforaging", "llmcpfa", "ours"}),
    frozenset({"gacpfa", "ga", "cpfaga", "cpfa", "gatuned", "gatunedcpfa", "baseline"}),
    frozenset({"rules", "rule", "scripted", "rulescpfa"}),
)


def policy_family(name: str) -> int:
    """The rank of ``name``'s family in :data:`POLICY_FAMILIES`; ``len(POLICY_FAMILIES)`` for any other."""
    key = re.sub(r"[^a-z0-9]", "", name.lower())
    for rank, names in enumerate(POLICY_FAMILIES):
        if key in names:
            return rank
    return len(POLICY_FAMILIES)


def order_policies(names: list[str]) -> list[str]:
    """LLM-Foraging first, then the GA baseline, then rules, then the rest in the order given."""
    seen = list(dict.fromkeys(names))
    return sorted(seen, key=lambda n: (policy_family(n), seen.index(n)))


def sort_key(value: Any) -> tuple:
    """Numbers in numeric order, then anything else by its text."""
    try:
        return (0, float(value), "")
    except (TypeError, ValueError):
        return (1, 0.0, str(value))


def distribution_key(name: str) -> tuple:
    """The paper's order of distributions (clustered, powerlaw, random), then any other by name."""
    return (DISTRIBUTIONS.index(name) if name in DISTRIBUTIONS else len(DISTRIBUTIONS), name)


def check_rows(rows: Iterable[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    """``rows`` as a list, refused when empty or when a row lacks one of :data:`ROW_KEYS`."""
    rows = list(rows)
    if not rows:
        raise ValueError("no rows: expected one dict per trial with keys " + ", ".join(ROW_KEYS))
    for i, row in enumerate(rows):
        missing = [k for k in ROW_KEYS if k not in row]
        if missing:
            raise ValueError(f"row {i} lacks {', '.join(missing)} (has {', '.join(sorted(row))})")
    return rows


def _normal(value: Any) -> Any:
    """Group 6, 6.0 and "6" together; leave non-numbers alone."""
    try:
        f = float(value)
    except (TypeError, ValueError):
        return value
    return int(f) if f.is_integer() else f


def grouped(rows: list[Mapping[str, Any]]) -> dict[Cell, dict[str, list[float]]]:
    """Deposits per cell (distribution, robots, arena) and policy."""
    cells: dict[Cell, dict[str, list[float]]] = {}
    for row in rows:
        cell = (str(row["distribution"]), _normal(row["robots"]), _normal(row["arena"]))
        cells.setdefault(cell, {}).setdefault(str(row["policy"]), []).append(float(row["deposited"]))
    return cells


def policies_of(rows: list[Mapping[str, Any]], policies: list[str] | None) -> list[str]:
    """The policies in ``rows``, in :func:`order_policies` order; or ``policies``, checked against them."""
    present = order_policies([str(r["policy"]) for r in rows])
    if policies is None:
        return present
    unknown = [p for p in policies if p not in present]
    if unknown:
        raise ValueError(f"policies {unknown} have no rows; present: {present}")
    return list(policies)


_BASELINE_GUESSES = ("ga-cpfa", "ga_cpfa", "gacpfa", "GA-CPFA", "cpfa")


def _baseline(policies: list[str], baseline: str | None) -> str | None:
    if baseline is not None:
        if baseline not in policies:
            raise ValueError(f"baseline = {baseline!r} has no rows; policies: {policies}")
        return baseline
    for guess in _BASELINE_GUESSES:
        if guess in policies:
            return guess
    return None


def summary_table(rows: Iterable[Mapping[str, Any]], baseline: str | None = None) -> list[dict[str, Any]]:
    """One dict per configuration and policy, in the paper's order (distribution, team size, arena).

    Keys: distribution, robots, arena, policy, n, mean, sd (sample, 0 for one trial), median, min, max,
    baseline, baseline_mean, gain (mean - baseline mean), rel_improvement (gain / baseline mean; None where
    the baseline has no rows in the cell or deposited nothing), beats_baseline (None for the baseline
    itself), and wins: how many of the other policies in the cell this one beats on the mean.
    ``baseline`` defaults to a GA-CPFA/cpfa policy when one is present (else no gains are computed).
    """
    rows = check_rows(rows)
    policies = policies_of(rows, None)
    base = _baseline(policies, baseline)
    cells = grouped(rows)
    out: list[dict[str, Any]] = []
    for cell in sorted(cells, key=lambda c: (distribution_key(c[0]), sort_key(c[1]), sort_key(c[2]))):
        by_policy = cells[cell]
        means = {p: statistics.fmean(v) for p, v in by_policy.items()}
        base_mean = means.get(base) if base is not None else None
        for policy in policies:
            values = by_policy.get(policy)
            if not values:
                continue
            mean = means[policy]
            gain = mean - base_mean if base_mean is not None else None
            rel = gain / base_mean if gain is not None and base_mean else None
            dist, robots, arena = cell
            out.append(
                {
                    "distribution": dist,
                    "robots": robots,
                    "arena": arena,
                    "policy": policy,
                    "n": len(values),
                    "mean": mean,
                    "sd": statistics.stdev(values) if len(values) > 1 else 0.0,
                    "median": statistics.median(values),
                    "min": min(values),
                    "max": max(values),
                    "baseline": base,
                    "baseline_mean": base_mean,
                    "gain": gain,
                    "rel_improvement": rel,
                    "beats_baseline": None if policy == base or base_mean is None else mean > base_mean,
                    "wins": sum(1 for other, m in means.items() if other != policy and mean > m),
                }
            )
    return out


def _scopes(rows: list[dict[str, Any]]) -> list[str]:
    return ["all", *sorted({r["distribution"] for r in rows}, key=distribution_key)]


def _in_scope(row: Mapping[str, Any], scope: str) -> bool:
    return scope == "all" or row["distribution"] == scope


def policy_totals(table: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Headline numbers per non-baseline policy, over all cells (scope "all") and per distribution: cells
    compared, wins / ties / losses against the baseline, mean per-cell relative improvement and mean gain
    (the paper's "wins 33 of 36 cells, mean relative improvement +70%, mean absolute gain 22.9")."""
    out: list[dict[str, Any]] = []
    compared = [r for r in table if r["baseline"] is not None and r["policy"] != r["baseline"]]
    for policy in order_policies([r["policy"] for r in compared]):
        mine = [r for r in compared if r["policy"] == policy and r["gain"] is not None]
        for scope in _scopes(mine):
            sel = [r for r in mine if _in_scope(r, scope)]
            rels = [r["rel_improvement"] for r in sel if r["rel_improvement"] is not None]
            out.append(
                {
                    "policy": policy,
                    "baseline": sel[0]["baseline"] if sel else None,
                    "scope": scope,
                    "cells": len(sel),
                    "wins": sum(1 for r in sel if r["gain"] > 0),
                    "ties": sum(1 for r in sel if r["gain"] == 0),
                    "losses": sum(1 for r in sel if r["gain"] < 0),
                    "mean_rel_improvement": statistics.fmean(rels) if rels else None,
                    "mean_gain": statistics.fmean(r["gain"] for r in sel) if sel else None,
                }
            )
    return out


def transfer_table(rows: Iterable[Mapping[str, Any]], oracle: str) -> list[dict[str, Any]]:
    """How much training on one cell costs: per configuration and policy (the oracle itself left out), the
    policy's mean deposits over the oracle's in that cell (docs/llm-foraging.md, "Baselines and transfer").

    Keys: distribution, robots, arena, policy, oracle, mean, oracle_mean, ratio (mean / oracle_mean; None
    where the oracle deposited nothing), cost (1 - ratio).  Cells without oracle trials are left out.
    """
    table = summary_table(rows, baseline=oracle)
    out = []
    for r in table:
        if r["policy"] == oracle or r["gain"] is None:
            continue
        oracle_mean = r["baseline_mean"]
        ratio = r["mean"] / oracle_mean if oracle_mean else None
        out.append(
            {
                "distribution": r["distribution"],
                "robots": r["robots"],
                "arena": r["arena"],
                "policy": r["policy"],
                "oracle": oracle,
                "mean": r["mean"],
                "oracle_mean": oracle_mean,
                "ratio": ratio,
                "cost": None if ratio is None else 1.0 - ratio,
            }
        )
    return out


def transfer_totals(transfer: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per policy, over all cells (scope "all") and per distribution: cells, the mean of the per-cell ratios
    (``mean_ratio``) and the pooled ratio (sum of the policy's cell means over the oracle's)."""
    out: list[dict[str, Any]] = []
    for policy in order_policies([r["policy"] for r in transfer]):
        mine = [r for r in transfer if r["policy"] == policy]
        for scope in _scopes(mine):
            sel = [r for r in mine if _in_scope(r, scope)]
            ratios = [r["ratio"] for r in sel if r["ratio"] is not None]
            oracle_sum = sum(r["oracle_mean"] for r in sel)
            out.append(
                {
                    "policy": policy,
                    "oracle": sel[0]["oracle"],
                    "scope": scope,
                    "cells": len(sel),
                    "mean_ratio": statistics.fmean(ratios) if ratios else None,
                    "pooled_ratio": sum(r["mean"] for r in sel) / oracle_sum if oracle_sum else None,
                }
            )
    return out


RELATIVE_KEYS = (
    "distribution", "robots", "arena", "policy", "baseline", "mean", "baseline_mean", "gain",
    "rel_improvement", "beats_baseline",
)  # fmt: skip


def relative_tables(rows: Iterable[Mapping[str, Any]], baselines: list[str]) -> list[dict[str, Any]]:
    """The paper's relative-improvement table against each of ``baselines`` in turn: per baseline,
    configuration and other policy, :data:`RELATIVE_KEYS` (``summary_table`` against that baseline, with
    the baseline's mean; cells without baseline trials left out)."""
    rows = check_rows(rows)
    out = []
    for base in baselines:
        for r in summary_table(rows, baseline=base):
            if r["policy"] == base or r["gain"] is None:
                continue
            out.append({k: r[k] for k in RELATIVE_KEYS})
    return out


def relative_totals(relative: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """``policy_totals`` of :func:`relative_tables`' rows, baseline by baseline (in their order)."""
    out: list[dict[str, Any]] = []
    for base in dict.fromkeys(r["baseline"] for r in relative):
        out += policy_totals([r for r in relative if r["baseline"] == base])
    return out


__all__ = [
    "POLICY_FAMILIES",
    "RELATIVE_KEYS",
    "ROW_KEYS",
    "check_rows",
    "distribution_key",
    "grouped",
    "order_policies",
    "policies_of",
    "policy_family",
    "policy_totals",
    "relative_tables",
    "relative_totals",
    "sort_key",
    "summary_table",
    "transfer_table",
    "transfer_totals",
]
