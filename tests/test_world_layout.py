"""Arenas, start poses and resource distributions (llmforage.world.layout; spec/cpfa.md "Resource
distributions", "Arena, robots, motion").

The placed points are checked from the outside: clusters are recovered from the item positions alone by
grid adjacency at the 0.15 m spacing, never from the plan that made them.
"""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from llmforage.config import ROBOT_PRESETS, ArenaConfig, ResourceConfig, SimConfig, TrialConfig
from llmforage.world import (
    DISTRIBUTION_REGISTRY,
    Arena,
    LayoutError,
    place_resources,
    powerlaw_clusters,
    powerlaw_rank,
    start_poses,
)
from llmforage.world.layout import clustered_clusters, grid_shape

SPACING = 0.15
PRESETS = sorted(ROBOT_PRESETS)


def _cfg(count: int, distribution: str, size: float, robot: str = "turtlebot3", **res) -> SimConfig:
    return SimConfig(
        robot=robot,
        arena=ArenaConfig(size=size),
        resources=ResourceConfig(count=count, distribution=distribution, **res),
    )


def _layout(count: int, distribution: str, size: float, robot: str = "turtlebot3", seed: int = 0):
    cfg = _cfg(count, distribution, size, robot)
    arena = Arena.from_config(cfg)
    return cfg, arena, place_resources(cfg, np.random.default_rng(seed), arena)


def recover_clusters(points: np.ndarray, spacing: float = SPACING) -> list[tuple[int, int, int]]:
    """Connected components of the axis-aligned neighbour graph at exactly ``spacing``; each as
    (columns, rows, items) of its bounding box (columns along x)."""
    n = len(points)
    parent = list(range(n))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    dx = np.abs(points[:, None, 0] - points[None, :, 0])
    dy = np.abs(points[:, None, 1] - points[None, :, 1])
    eps = 1e-7
    adjacent = ((np.abs(dx - spacing) < eps) & (dy < eps)) | ((np.abs(dy - spacing) < eps) & (dx < eps))
    for i, j in zip(*np.nonzero(np.triu(adjacent)), strict=True):
        parent[find(int(i))] = find(int(j))
    groups: dict[int, list[int]] = {}
    for i in range(n):
        groups.setdefault(find(i), []).append(i)
    out = []
    for members in groups.values():
        pts = points[members]
        cols = int(round((pts[:, 0].max() - pts[:, 0].min()) / spacing)) + 1
        rows = int(round((pts[:, 1].max() - pts[:, 1].min()) / spacing)) + 1
        out.append((cols, rows, len(members)))
    return out


def assert_layout_valid(cfg: SimConfig, arena: Arena, pts: np.ndarray) -> None:
    res = cfg.resources
    assert pts.shape == (res.count, 2)
    assert np.all(np.isfinite(pts))
    # Inside the forage range: arena half-size minus the robot radius minus the clearance (the arena's, or
    # by default the preset's: 0.1 m for the TurtleBot, none for the foot-bot as in CPFA-ARGoS).
    clearance = cfg.arena.wall_clearance
    forage = (
        cfg.arena.size / 2
        - cfg.preset.radius
        - (cfg.preset.forage_clearance if clearance is None else clearance)
    )
    assert arena.forage_half == pytest.approx(forage)
    assert np.all(np.abs(pts) <= forage + 1e-9)
    # Clear of the nest.
    assert np.all(np.hypot(pts[:, 0], pts[:, 1]) >= cfg.preset.nest_radius + 0.05 - 1e-9)
    # Pairwise separation.
    if len(pts) > 1:
        d = np.hypot(pts[:, None, 0] - pts[None, :, 0], pts[:, None, 1] - pts[None, :, 1])
        d[np.diag_indices(len(pts))] = np.inf
        assert d.min() >= 0.10 - 1e-9


# --- powerlaw -------------------------------------------------------------------------------------------

# spec/cpfa.md: as (columns, rows, items) -> how many such clusters.
POWERLAW_SPEC = {
    256: {(8, 8, 64): 1, (4, 4, 16): 4, (2, 2, 4): 16, (1, 1, 1): 64},
    128: {(8, 4, 32): 1, (4, 4, 16): 2, (2, 2, 4): 8, (1, 1, 1): 32},
    64: {(8, 2, 16): 1, (4, 4, 16): 1, (2, 2, 4): 4, (1, 1, 1): 16},
}


def _canonical(shapes) -> Counter:
    # Orientation-free: an 8x4 block and a 4x8 block are the same shape of cluster.
    return Counter((max(c, r), min(c, r), n) for c, r, n in shapes)


@pytest.mark.parametrize("n", [64, 128, 256])
def test_powerlaw_rank_is_four_for_paper_counts(n):
    assert powerlaw_rank(n) == 4


@pytest.mark.parametrize(("n", "rank"), [(1, 1), (2, 2), (8, 2), (9, 3), (48, 3), (49, 4), (257, 5)])
def test_powerlaw_rank_definition(n, rank):
    # Smallest k+1 with (k+1) * 4^k >= n.
    assert powerlaw_rank(n) == rank
    k = rank - 1
    assert (k + 1) * 4**k >= n
    assert k == 0 or k * 4 ** (k - 1) < n


@pytest.mark.parametrize("n", [64, 128, 256])
def test_powerlaw_plan_matches_spec(n):
    plan = powerlaw_clusters(n)
    assert sum(items for _c, _r, items in plan) == n
    # A partly filled cluster is filled row by row: items / side full rows of `side` columns.
    shapes = [(side, math.ceil(items / side), items) for side, _rows, items in plan]
    assert _canonical(shapes) == _canonical(
        [shape for shape, count in POWERLAW_SPEC[n].items() for _ in range(count)]
    )


@pytest.mark.parametrize("robot", PRESETS)
@pytest.mark.parametrize(("n", "size"), [(64, 6.0), (128, 8.0), (256, 10.0), (256, 8.0)])
def test_powerlaw_placed_points_form_the_spec_clusters(n, size, robot):
    for seed in range(3):
        cfg, arena, pts = _layout(n, "powerlaw", size, robot, seed)
        assert_layout_valid(cfg, arena, pts)
        found = recover_clusters(pts)
        # Every recovered cluster is a full rectangle on the 0.15 m grid.
        assert all(c * r == items for c, r, items in found), found
        expected = [shape for shape, count in POWERLAW_SPEC[n].items() for _ in range(count)]
        assert _canonical(found) == _canonical(expected)


def test_powerlaw_groups_share_items_equally_for_odd_counts():
    for n in (7, 33, 65, 99, 130, 201, 255, 257):
        plan = powerlaw_clusters(n)
        rank = powerlaw_rank(n)
        assert sum(items for *_, items in plan) == n
        per_side: Counter = Counter()
        clusters_per_side: Counter = Counter()
        for side, rows, items in plan:
            assert side == rows and 1 <= items <= side * side
            per_side[side] += items
            clusters_per_side[side] += 1
        sides = sorted(per_side, reverse=True)
        assert sides == [2 ** (rank - 1 - h) for h in range(len(sides))]
        for h, side in enumerate(sides):
            assert clusters_per_side[side] <= 4**h
            assert abs(per_side[side] - n / rank) < 1.0
        # Filling stops mid-cluster only in the last cluster of a group.
        for side in sides:
            partial = [items for s, _r, items in plan if s == side and items < side * side]
            assert len(partial) <= 1


# --- clustered ------------------------------------------------------------------------------------------

CLUSTERED_SPEC = {64: (4, 4, 16), 128: (8, 4, 32), 256: (8, 8, 64)}


@pytest.mark.parametrize("robot", PRESETS)
@pytest.mark.parametrize(("n", "size"), [(64, 6.0), (128, 8.0), (256, 10.0)])
def test_clustered_is_four_equal_grids(n, size, robot):
    assert [items for *_, items in clustered_clusters(n)] == [n // 4] * 4
    for seed in range(3):
        cfg, arena, pts = _layout(n, "clustered", size, robot, seed)
        assert_layout_valid(cfg, arena, pts)
        found = recover_clusters(pts)
        assert _canonical(found) == Counter({CLUSTERED_SPEC[n]: 4})


@pytest.mark.parametrize("n", [5, 17, 50, 99, 203])
def test_clustered_odd_counts_split_into_four_near_equal_clusters(n):
    plan = clustered_clusters(n)
    sizes = sorted(items for *_, items in plan)
    assert sum(sizes) == n and len(plan) == min(4, n)
    assert sizes[-1] - sizes[0] <= 1
    for cols, rows, items in plan:
        assert cols * rows >= items


# --- random ---------------------------------------------------------------------------------------------


def test_random_is_uniform_over_the_forage_range():
    # 40 layouts of 256: quadrant counts and the mean position agree with a uniform draw.
    counts = np.zeros(4)
    xs = []
    for seed in range(40):
        cfg, arena, pts = _layout(256, "random", 10.0, seed=seed)
        assert_layout_valid(cfg, arena, pts)
        q = (pts[:, 0] > 0).astype(int) * 2 + (pts[:, 1] > 0).astype(int)
        counts += np.bincount(q, minlength=4)
        xs.append(pts / arena.forage_half)
    total = counts.sum()
    sigma = math.sqrt(total * 0.25 * 0.75)
    assert np.all(np.abs(counts - total / 4) < 5 * sigma), counts
    allp = np.concatenate(xs)
    # Uniform on [-1, 1]: variance 1/3 (minus a little for the empty nest disc).
    assert np.all(np.abs(allp.mean(axis=0)) < 5 * math.sqrt(1 / 3 / len(allp)))
    assert np.all(np.abs(allp.var(axis=0) - 1 / 3) < 0.02)
    # Random items do not sit on a 0.15 m grid (almost surely no adjacency at exactly the spacing).
    assert all(items == 1 for *_, items in recover_clusters(pts))


# --- properties over any count, both presets -------------------------------------------------------------


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    n=st.integers(min_value=1, max_value=300),
    distribution=st.sampled_from(sorted(DISTRIBUTION_REGISTRY)),
    size=st.sampled_from([6.0, 8.0, 10.0, 12.5]),
    robot=st.sampled_from(PRESETS),
    seed=st.integers(min_value=0, max_value=2**32 - 1),
)
def test_any_layout_respects_separation_nest_and_range(n, distribution, size, robot, seed):
    cfg, arena, pts = _layout(n, distribution, size, robot, seed)
    assert_layout_valid(cfg, arena, pts)
    if distribution != "random":
        found = recover_clusters(pts)
        assert sum(items for *_, items in found) == n


@pytest.mark.parametrize("robot", PRESETS)
@pytest.mark.parametrize("distribution", sorted(DISTRIBUTION_REGISTRY))
@pytest.mark.parametrize("n", [1, 3, 37, 101, 255, 257])
def test_odd_counts_are_placed_validly(n, distribution, robot):
    for seed in range(2):
        cfg, arena, pts = _layout(n, distribution, 8.0, robot, seed)
        assert_layout_valid(cfg, arena, pts)


@pytest.mark.parametrize("distribution", sorted(DISTRIBUTION_REGISTRY))
def test_layout_is_a_function_of_the_rng(distribution):
    _, _, a = _layout(128, distribution, 8.0, seed=5)
    _, _, b = _layout(128, distribution, 8.0, seed=5)
    _, _, c = _layout(128, distribution, 8.0, seed=6)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


# --- errors ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("distribution", sorted(DISTRIBUTION_REGISTRY))
def test_too_many_resources_raise_a_clear_layout_error(distribution):
    cfg = _cfg(5000, distribution, 3.0)
    with pytest.raises(LayoutError) as info:
        place_resources(cfg, np.random.default_rng(0))
    text = str(info.value)
    assert "5000" in text and "3 m" in text and distribution in text


@pytest.mark.parametrize("distribution", ["clustered", "powerlaw"])
def test_cluster_that_finds_no_spot_raises_after_bounded_tries(distribution):
    cfg = _cfg(200, distribution, 3.0, max_tries=50)
    with pytest.raises(LayoutError) as info:
        place_resources(cfg, np.random.default_rng(0))
    assert "max_tries = 50" in str(info.value)


def test_cluster_wider_than_the_range_raises():
    # A 64-item cluster at 1 m spacing is 7 m wide; the arena's forage range is about 5.6 m.
    cfg = _cfg(256, "clustered", 6.0, spacing=1.0)
    with pytest.raises(LayoutError, match="does not fit"):
        place_resources(cfg, np.random.default_rng(0))


def test_arena_without_forage_range_raises():
    with pytest.raises(LayoutError, match="no forage range"):
        Arena.from_config(_cfg(4, "random", 1.2))


@pytest.mark.parametrize("robot", PRESETS)
def test_robots_that_do_not_fit_raise_a_clear_layout_error(robot):
    cfg = _cfg(16, "random", 3.0, robot)
    arena = Arena.from_config(cfg)
    with pytest.raises(LayoutError) as info:
        start_poses(cfg.preset, 500, arena)
    assert "trial.robots = 500" in str(info.value) and "3 m" in str(info.value)
    # The Simulation surfaces the same error.
    from llmforage.engine.sim import Simulation

    with pytest.raises(LayoutError, match=r"trial\.robots"):
        Simulation([cfg.model_copy(update={"trial": TrialConfig(robots=500)})], [0])


# --- arena and start poses -----------------------------------------------------------------------------


@pytest.mark.parametrize("robot", PRESETS)
@pytest.mark.parametrize("size", [6.0, 8.0, 10.0])
def test_arena_geometry(robot, size):
    cfg = _cfg(16, "random", size, robot)
    arena = Arena.from_config(cfg)
    preset = cfg.preset
    assert arena.nest_radius == preset.nest_radius
    assert arena.forage_half == pytest.approx(size / 2 - preset.radius - preset.forage_clearance)
    assert preset.forage_clearance == (0.1 if robot == "turtlebot3" else 0.0)
    if preset.walls:
        assert arena.wall_half == pytest.approx(size / 2 - preset.radius)
    else:
        assert math.isinf(arena.wall_half)


@pytest.mark.parametrize("robots", [1, 4, 6, 10, 25])
def test_ring_start(robots):
    cfg = _cfg(16, "random", 8.0, "turtlebot3")
    preset = cfg.preset.model_copy(update={"start": "ring"})
    poses = start_poses(preset, robots, Arena.from_config(cfg))
    assert poses.shape == (robots, 3)
    r = np.hypot(poses[:, 0], poses[:, 1])
    # Just outside the nest, facing outward, never overlapping.
    assert np.all(r >= preset.nest_radius + preset.radius)
    assert r.min() < preset.nest_radius + preset.radius + 0.1
    np.testing.assert_allclose(np.cos(poses[:, 2]), poses[:, 0] / r, atol=1e-12)
    np.testing.assert_allclose(np.sin(poses[:, 2]), poses[:, 1] / r, atol=1e-12)
    if robots > 1:
        d = np.hypot(poses[:, None, 0] - poses[None, :, 0], poses[:, None, 1] - poses[None, :, 1])
        d[np.diag_indices(robots)] = np.inf
        assert d.min() >= 2 * preset.radius
    if robots <= 10:
        # One ring, evenly spaced.
        np.testing.assert_allclose(r, r[0])
        gaps = np.diff(np.sort(np.mod(poses[:, 2], 2 * np.pi)))
        if robots > 1:
            np.testing.assert_allclose(gaps, 2 * np.pi / robots, atol=1e-9)


def test_footbot_grid_start_is_the_cpfa_example():
    cfg = _cfg(16, "random", 10.0, "footbot")
    poses = start_poses(cfg.preset, 6, Arena.from_config(cfg))
    xs = sorted({round(float(x), 9) for x in poses[:, 0]})
    ys = sorted({round(float(y), 9) for y in poses[:, 1]})
    # CPFAExample.xml: 2 along x by 3 along y at 0.2 m spacing, centred at the origin, all facing +x.
    assert xs == pytest.approx([-0.1, 0.1])
    assert ys == pytest.approx([-0.2, 0.0, 0.2])
    assert len({(round(float(x), 9), round(float(y), 9)) for x, y in poses[:, :2]}) == 6
    assert np.all(poses[:, 2] == 0.0)


@pytest.mark.parametrize(("robots", "shape"), [(1, (1, 1)), (3, (1, 3)), (4, (2, 2)), (6, (2, 3)),
                                               (10, (2, 5)), (24, (4, 6)), (60, (6, 10)), (1000, (25, 40)),
                                               (10_000, (100, 100))])  # fmt: skip
def test_grid_shape_is_the_largest_divisor_not_above_the_root(robots, shape):
    assert grid_shape(robots) == shape


@pytest.mark.parametrize(("robots", "shape"), [(5, (3, 2)), (7, (3, 3)), (998, (32, 32)), (9973, (100, 100))])
def test_a_strip_grid_becomes_near_square(robots, shape):
    # CHOICE (issue 11): a divisor grid with b > 4 a (prime teams, 2 x 499) is replaced by ceil(sqrt(N))
    # columns and a partly filled last row
    assert grid_shape(robots) == shape


def test_every_team_up_to_ten_thousand_starts_in_a_compact_grid():
    cfg = SimConfig(robot="footbot", arena=ArenaConfig(size=50.0))
    preset = cfg.preset
    arena = Arena.from_config(cfg)
    for robots in [*range(1, 130), 997, 4999, 9973, 10_000]:
        a, b = grid_shape(robots)
        assert a * b >= robots > a * (b - 1) and b <= 4 * a
        poses = start_poses(preset, robots, arena)
        assert len(poses) == robots
        cells = {(round(float(x) / preset.start_spacing, 6), round(float(y) / preset.start_spacing, 6))
                 for x, y in poses[:, :2]}  # fmt: skip
        assert len(cells) == robots  # no two robots share a grid point
        assert np.abs(poses[:, :2]).max() <= (math.isqrt(robots) + 2) * preset.start_spacing


@pytest.mark.parametrize("robots", [4, 6, 10])
def test_turtlebot_grid_start_is_spaced_for_its_body(robots):
    cfg = _cfg(16, "random", 8.0, "turtlebot3")
    preset = cfg.preset
    poses = start_poses(preset, robots, Arena.from_config(cfg))
    a, b = grid_shape(robots)
    assert len(np.unique(poses[:, 0].round(9))) == a and len(np.unique(poses[:, 1].round(9))) == b
    d = np.hypot(poses[:, None, 0] - poses[None, :, 0], poses[:, None, 1] - poses[None, :, 1])
    d[np.diag_indices(robots)] = np.inf
    assert d.min() == pytest.approx(preset.start_spacing) and d.min() > 2 * preset.radius
    np.testing.assert_allclose(poses[:, :2].mean(axis=0), 0.0, atol=1e-12)
