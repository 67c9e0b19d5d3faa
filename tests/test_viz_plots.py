"""The paper's box-plot figure and the summary tables: real PNGs for the full 36-cell grid, a partial grid and
one cell, in the paper's colours; table numbers checked on a hand-made example."""

from __future__ import annotations

import math

import numpy as np
import pytest
from matplotlib.colors import to_rgb
from PIL import Image

from llmforage.config.presets import PAPER_ARENAS, PAPER_ROBOTS
from llmforage.experiments.summary import order_policies, policy_totals, summary_table
from llmforage.viz.plots import boxplot_comparison, format_table
from llmforage.viz.scene import policy_colours

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
BLUE, ORANGE, GREEN = "#1f77b4", "#ff7f0e", "#2ca02c"


def _grid_rows(trials: int = 3) -> list[dict]:
    rng = np.random.default_rng(0)
    rows = []
    for dist in ("clustered", "powerlaw", "random"):
        for robots in PAPER_ROBOTS:
            for arena in PAPER_ARENAS:
                for policy, scale in (("cpfa", 1.0), ("llm", 1.5)):
                    for _ in range(trials):
                        mean = scale * 5 * robots * arena / 6
                        rows.append(
                            {
                                "policy": policy,
                                "distribution": dist,
                                "robots": robots,
                                "arena": arena,
                                "deposited": int(rng.normal(mean, 3)),
                            }
                        )
    return rows


def _box_pixels(path, colour: str) -> int:
    """Pixels of a box face: the colour at alpha 0.8 over white."""
    img = np.asarray(Image.open(path).convert("RGB")).astype(float)
    face = 0.8 * np.array(to_rgb(colour)) * 255 + 0.2 * 255
    return int((np.abs(img - face).max(axis=2) < 8).sum())


def _box_columns(path, colour: str) -> int:
    """How many boxes of ``colour`` stand side by side in the panels (below the legend): runs of image
    columns holding its face colour."""
    img = np.asarray(Image.open(path).convert("RGB")).astype(float)
    img = img[int(0.12 * img.shape[0]) :]
    face = 0.8 * np.array(to_rgb(colour)) * 255 + 0.2 * 255
    columns = ((np.abs(img - face).max(axis=2) < 8).sum(axis=0) > 3).astype(int)
    return int((np.diff(np.concatenate([[0], columns])) == 1).sum())


def test_full_grid_boxplot(tmp_path):
    rows = _grid_rows()
    assert len({(r["distribution"], r["robots"], r["arena"]) for r in rows}) == 36
    path = boxplot_comparison(rows, tmp_path / "grid.png")
    assert path.read_bytes()[:8] == PNG_MAGIC
    with Image.open(path) as img:
        assert img.width > 2.5 * img.height  # three panels side by side
    assert _box_pixels(path, BLUE) > 500 and _box_pixels(path, ORANGE) > 500
    assert _box_pixels(path, GREEN) == 0


def test_single_cell_boxplot_one_box_per_policy(tmp_path):
    rows = [
        {"policy": p, "distribution": "clustered", "robots": 4, "arena": 6.0, "deposited": d}
        for p, base in (("rules", 30), ("cpfa", 20), ("llm", 40))
        for d in (base - 4, base, base + 1, base + 6)
    ]
    path = boxplot_comparison(rows, tmp_path / "one.png")
    assert path.read_bytes()[:8] == PNG_MAGIC
    for colour in (BLUE, ORANGE, GREEN):
        assert _box_pixels(path, colour) > 1000


def test_partial_grid_and_bad_rows(tmp_path):
    rows = [
        {"policy": policy, "distribution": "powerlaw", "robots": robots, "arena": arena, "deposited": d}
        for robots in (4, 10)
        for arena in PAPER_ARENAS
        for policy, base in (("cpfa", 20 + robots * arena), ("llm", 40 + robots * arena))
        for d in (base - 8, base - 3, base, base + 4, base + 9)
    ]
    path = boxplot_comparison(rows, tmp_path / "part.png")
    assert path.read_bytes()[:8] == PNG_MAGIC
    with Image.open(path) as img:
        assert img.width < img.height  # one panel: the one distribution given
    # one box per policy for each of the 2 team sizes x 3 arenas given, none for the cells left out
    assert _box_columns(path, BLUE) == _box_columns(path, ORANGE) == 6
    assert _box_pixels(path, GREEN) == 0
    with pytest.raises(ValueError, match="deposited"):
        boxplot_comparison(
            [{"policy": "llm", "distribution": "random", "robots": 4, "arena": 6}], tmp_path / "x"
        )
    with pytest.raises(ValueError, match="no rows"):
        boxplot_comparison([], tmp_path / "x.png")
    with pytest.raises(ValueError, match="have no rows"):
        boxplot_comparison(rows, tmp_path / "x.png", policies=["llm", "ga"])


def test_policy_colours_and_order():
    colours = policy_colours(["cpfa", "llm", "rules", "replay", "ga-cpfa"])
    assert colours["llm"] == BLUE and colours["cpfa"] == ORANGE and colours["rules"] == GREEN
    assert len(set(colours.values())) == 5  # a second GA-family policy gets its own colour
    assert policy_colours(["llm"], {"llm": "#000000"}) == {"llm": "#000000"}
    assert order_policies(["rules", "cpfa", "x", "LLM-Foraging"]) == ["LLM-Foraging", "cpfa", "rules", "x"]


HAND_ROWS = [
    *(
        {"policy": "llm", "distribution": "clustered", "robots": 4, "arena": 6.0, "deposited": d}
        for d in (10, 20, 30)
    ),
    *(
        {"policy": "cpfa", "distribution": "clustered", "robots": 4, "arena": 6, "deposited": d}
        for d in (8, 12)
    ),
    {"policy": "rules", "distribution": "clustered", "robots": 4, "arena": 6.0, "deposited": 15},
    {"policy": "llm", "distribution": "random", "robots": 6, "arena": 8.0, "deposited": 5},
    *(
        {"policy": "cpfa", "distribution": "random", "robots": 6, "arena": 8.0, "deposited": 10}
        for _ in range(2)
    ),
]


def test_summary_table_numbers():
    table = summary_table(HAND_ROWS)
    key = [(r["distribution"], r["robots"], r["arena"], r["policy"]) for r in table]
    assert key == [
        ("clustered", 4, 6, "llm"),
        ("clustered", 4, 6, "cpfa"),
        ("clustered", 4, 6, "rules"),
        ("random", 6, 8, "llm"),
        ("random", 6, 8, "cpfa"),
    ]
    llm_a, cpfa_a, rules_a, llm_b, cpfa_b = table
    assert (llm_a["n"], llm_a["mean"], llm_a["sd"], llm_a["median"]) == (3, 20.0, 10.0, 20)
    assert cpfa_a["sd"] == pytest.approx(math.sqrt(8))
    assert all(r["baseline"] == "cpfa" for r in table)
    assert (llm_a["gain"], llm_a["rel_improvement"], llm_a["beats_baseline"], llm_a["wins"]) == (
        10,
        1.0,
        True,
        2,
    )
    assert (cpfa_a["gain"], cpfa_a["rel_improvement"], cpfa_a["beats_baseline"], cpfa_a["wins"]) == (
        0,
        0,
        None,
        0,
    )
    assert (rules_a["rel_improvement"], rules_a["wins"]) == (0.5, 1)
    assert (llm_b["sd"], llm_b["gain"], llm_b["rel_improvement"], llm_b["beats_baseline"]) == (
        0.0,
        -5,
        -0.5,
        False,
    )
    assert (llm_b["wins"], cpfa_b["wins"]) == (0, 1)

    totals = {(t["policy"], t["scope"]): t for t in policy_totals(table)}
    llm = totals[("llm", "all")]
    assert (llm["cells"], llm["wins"], llm["ties"], llm["losses"]) == (2, 1, 0, 1)
    assert llm["mean_rel_improvement"] == pytest.approx(0.25)
    assert llm["mean_gain"] == pytest.approx(2.5)
    assert totals[("llm", "clustered")]["mean_rel_improvement"] == pytest.approx(1.0)
    assert totals[("llm", "random")]["mean_rel_improvement"] == pytest.approx(-0.5)
    assert totals[("rules", "all")]["cells"] == 1


def test_named_baseline_and_zero_baseline():
    table = summary_table(HAND_ROWS, baseline="llm")
    cpfa_b = next(r for r in table if r["policy"] == "cpfa" and r["distribution"] == "random")
    assert cpfa_b["rel_improvement"] == pytest.approx(1.0) and cpfa_b["beats_baseline"] is True
    zero = [
        {"policy": "cpfa", "distribution": "random", "robots": 4, "arena": 6, "deposited": 0},
        {"policy": "llm", "distribution": "random", "robots": 4, "arena": 6, "deposited": 3},
    ]
    llm = next(r for r in summary_table(zero) if r["policy"] == "llm")
    assert llm["gain"] == 3 and llm["rel_improvement"] is None
    assert summary_table([dict(zero[1], policy="x")])[0]["gain"] is None  # no baseline at all
    with pytest.raises(ValueError, match="baseline"):
        summary_table(HAND_ROWS, baseline="ga")


def test_format_table_styles():
    table = summary_table(HAND_ROWS)
    plain = format_table(table)
    assert "+100.0%" in plain and "-50.0%" in plain
    assert "llm vs cpfa: wins 1 of 2 cells (0 tied, 1 lost)" in plain
    assert "clustered +100.0%, random -50.0%" in plain
    assert format_table(table, "markdown").startswith("| distribution | robots |")
    assert "rel. impr." in format_table(table, "rich")
    with pytest.raises(ValueError, match="style"):
        format_table(table, "latex")
