"""Arenas, start poses and the three resource distributions (docs/cpfa.md, "Resource distributions";
docs/mpfa.md, "Nests" for several nests and their start boxes).

Follows the CPFA-ARGoS loop functions: items on grids at 0.15 m spacing inside clusters, every item at least
0.10 m from every other and at least nest radius + 0.05 m from every nest centre, all inside the forage range;
cluster anchors by rejection sampling with a bounded number of tries and a clear error when a layout cannot
fit.  ``clustered`` = 4 equal clusters; ``powerlaw`` = groups of 4^h clusters of side 2^(rank-1-h), each
group holding N/rank items, filling stopping once a group's share is reached, even mid-cluster.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from llmforage.config.models import RobotPreset, SimConfig


class LayoutError(ValueError):
    """A layout that cannot fit (too many resources for the arena, a cluster that cannot be placed)."""


@dataclass(frozen=True)
class Arena:
    """A square arena centred on the origin, with its nests (one at the origin unless configured)."""

    size: float
    forage_half: float  # items and search targets lie in [-forage_half, forage_half]^2
    wall_half: float  # robots' centres stay inside [-wall_half, wall_half]^2 (inf: no walls)
    nest_radius: float
    nests: tuple[tuple[float, float], ...] = ((0.0, 0.0),)

    def nest_array(self) -> np.ndarray:
        return np.asarray(self.nests, dtype=np.float64).reshape(-1, 2)

    @classmethod
    def from_config(cls, cfg: SimConfig) -> Arena:
        preset = cfg.preset
        half = cfg.arena.size / 2.0
        forage = cfg.forage_half
        if forage <= preset.nest_radius + cfg.resources.nest_clearance:
            raise LayoutError(
                f"arena.size = {cfg.arena.size:g} m leaves no forage range outside the nest "
                f"(robot {preset.name}: radius {preset.radius} m, nest radius {preset.nest_radius} m)"
            )
        wall = half - preset.radius if preset.walls else math.inf
        nests = tuple((float(x), float(y)) for x, y in cfg.nests.centres(cfg.arena.size))
        return cls(
            size=cfg.arena.size,
            forage_half=forage,
            wall_half=wall,
            nest_radius=preset.nest_radius,
            nests=nests,
        )


class NestIndex:
    """The nests by cell of side ``clear``: which nests lie within ``clear`` of a point or a box, looking at
    the cells around it only (a layout of many items around many depots stays O(items))."""

    def __init__(self, nests: np.ndarray, clear: float) -> None:
        self.nests = np.asarray(nests, dtype=np.float64).reshape(-1, 2)
        self.clear = float(clear)
        self.cell = max(self.clear, 1e-9)
        self.cells: dict[tuple[int, int], list[int]] = {}
        for k, (x, y) in enumerate(self.nests):
            self.cells.setdefault((math.floor(x / self.cell), math.floor(y / self.cell)), []).append(k)

    def in_box(self, lo_x: float, lo_y: float, hi_x: float, hi_y: float) -> list[int]:
        """Nests within ``clear`` of the box (a superset: by cells)."""
        c = self.cell
        i0, i1 = math.floor((lo_x - self.clear) / c), math.floor((hi_x + self.clear) / c)
        j0, j1 = math.floor((lo_y - self.clear) / c), math.floor((hi_y + self.clear) / c)
        if (i1 - i0 + 1) * (j1 - j0 + 1) > len(self.cells):
            return [k for ks in self.cells.values() for k in ks]
        return [k for i in range(i0, i1 + 1) for j in range(j0, j1 + 1) for k in self.cells.get((i, j), ())]

    def blocks(self, x: float, y: float) -> bool:
        """Whether a point lies within ``clear`` of a nest."""
        c2 = self.clear * self.clear
        for k in self.in_box(x, y, x, y):
            nx, ny = self.nests[k]
            if (x - nx) ** 2 + (y - ny) ** 2 < c2:
                return True
        return False


# --- cluster shapes ---------------------------------------------------------------------------------


def cluster_grid(n: int) -> tuple[int, int]:
    """(columns, rows) of one clustered-distribution cluster holding n items: 16 -> 4x4, 32 -> 4x8,
    64 -> 8x8 (a CHOICE, docs/cpfa.md, "Resource distributions"); in general the most square grid, filled
    row by row."""
    side = math.isqrt(n)
    if side * side == n:
        return side, side
    for cols in range(side, 0, -1):
        if n % cols == 0 and n // cols <= 2 * cols:
            return cols, n // cols
    cols = math.ceil(math.sqrt(n))
    return cols, math.ceil(n / cols)


def powerlaw_rank(n: int) -> int:
    """Smallest k+1 with (k+1) * 4^k >= n (CPFA-ARGoS PowerLawFoodDistribution)."""
    k = 0
    while (k + 1) * 4**k < n:
        k += 1
    return k + 1


def _shares(total: int, parts: int) -> list[int]:
    base, extra = divmod(total, parts)
    return [base + (1 if i < extra else 0) for i in range(parts)]


def powerlaw_clusters(n: int) -> list[tuple[int, int, int]]:
    """(side, rows_filled_items, count) plan: a list of clusters as (side, items) for n items."""
    rank = powerlaw_rank(n)
    plan: list[tuple[int, int, int]] = []
    for h, share in enumerate(_shares(n, rank)):
        side = 2 ** (rank - 1 - h)
        remaining = share
        for _ in range(4**h):
            if remaining <= 0:
                break
            take = min(side * side, remaining)
            plan.append((side, side, take))
            remaining -= take
    return plan


def clustered_clusters(n: int, clusters: int = 4) -> list[tuple[int, int, int]]:
    out = []
    for share in _shares(n, clusters):
        if share:
            cols, rows = cluster_grid(-(-n // clusters))
            out.append((cols, rows, share))
    return out


def _cluster_offsets(cols: int, items: int, spacing: float) -> np.ndarray:
    idx = np.arange(items)
    return np.stack([(idx % cols) * spacing, (idx // cols) * spacing], axis=1)


# --- placement -------------------------------------------------------------------------------------


def _fits(
    cand: np.ndarray,
    boxes: np.ndarray,
    placed: list[np.ndarray],
    min_sep: float,
    nest_clear: float,
    forage: float,
    nests: NestIndex,
) -> bool:
    """Whether cluster ``cand`` keeps min_sep from every placed item (``placed[k]`` inside ``boxes[k]`` =
    lo_x, lo_y, hi_x, hi_y), stays off the nest and inside the forage range.  Only clusters whose box
    meets the candidate's, widened by min_sep, are looked at, so a try costs O(clusters + items nearby)."""
    if np.abs(cand).max() > forage + 1e-12:
        return False
    lo = cand.min(axis=0) - min_sep
    hi = cand.max(axis=0) + min_sep
    for k in nests.in_box(lo[0], lo[1], hi[0], hi[1]):
        nx, ny = nests.nests[k]
        if ((cand[:, 0] - nx) ** 2 + (cand[:, 1] - ny) ** 2).min() < nest_clear * nest_clear:
            return False
    meets = (boxes[:, 0] <= hi[0]) & (boxes[:, 2] >= lo[0]) & (boxes[:, 1] <= hi[1]) & (boxes[:, 3] >= lo[1])
    for k in np.flatnonzero(meets):
        others = placed[k]
        near = others[np.all((others >= lo) & (others <= hi), axis=1)]
        if len(near):
            d2 = ((cand[:, None, :] - near[None, :, :]) ** 2).sum(-1)
            if d2.min() < min_sep * min_sep:
                return False
    return True


def _place_clusters(
    plan: list[tuple[int, int, int]], cfg: SimConfig, arena: Arena, rng: np.random.Generator
) -> np.ndarray:
    res = cfg.resources
    nest_clear = arena.nest_radius + res.nest_clearance
    nests = NestIndex(arena.nest_array(), nest_clear)
    placed: list[np.ndarray] = []
    boxes = np.empty((len(plan), 4))
    # Larger clusters first: they are the hardest to fit, and rejection sampling fails fastest on them.
    order = sorted(range(len(plan)), key=lambda i: -plan[i][2])
    by_index: dict[int, np.ndarray] = {}
    for i in order:
        cols, _rows, items = plan[i]
        offsets = _cluster_offsets(cols, items, res.spacing)
        extent = offsets.max(axis=0)
        lo = -arena.forage_half
        hi = arena.forage_half - extent
        if np.any(hi < lo):
            raise LayoutError(
                f"resources: a {cols}-wide cluster of {items} items at {res.spacing} m spacing does not fit "
                f"the {cfg.arena.size:g} m arena's forage range"
            )
        for _ in range(res.max_tries):
            anchor = rng.uniform(lo, hi)
            cand = offsets + anchor
            if _fits(
                cand, boxes[: len(placed)], placed, res.min_separation, nest_clear, arena.forage_half, nests
            ):
                boxes[len(placed)] = (*cand.min(axis=0), *cand.max(axis=0))
                placed.append(cand)
                by_index[i] = cand
                break
        else:
            raise LayoutError(
                f"resources: cannot place {res.count} items ({res.distribution}) in a {cfg.arena.size:g} m "
                f"arena: a cluster of {items} found no free spot after resources.max_tries = {res.max_tries}"
            )
    return np.concatenate([by_index[i] for i in range(len(plan))], axis=0)


def _random(cfg: SimConfig, arena: Arena, rng: np.random.Generator) -> np.ndarray:
    res = cfg.resources
    nests = NestIndex(arena.nest_array(), arena.nest_radius + res.nest_clearance)
    n = res.count
    pts = np.empty((n, 2))
    # A uniform grid of cells of side min_sep makes the separation test O(1) per candidate.
    cell = res.min_separation
    grid: dict[tuple[int, int], list[int]] = {}
    placed = 0
    tries = 0
    budget = res.max_tries * max(1, n)
    while placed < n:
        tries += 1
        if tries > budget:
            raise LayoutError(
                f"resources: cannot place {n} random items with {res.min_separation} m separation in a "
                f"{cfg.arena.size:g} m arena (placed {placed})"
            )
        p = rng.uniform(-arena.forage_half, arena.forage_half, size=2)
        if nests.blocks(p[0], p[1]):
            continue
        cx, cy = int(math.floor(p[0] / cell)), int(math.floor(p[1] / cell))
        ok = True
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                for j in grid.get((cx + dx, cy + dy), ()):
                    if (pts[j, 0] - p[0]) ** 2 + (pts[j, 1] - p[1]) ** 2 < cell * cell:
                        ok = False
                        break
                if not ok:
                    break
            if not ok:
                break
        if ok:
            pts[placed] = p
            grid.setdefault((cx, cy), []).append(placed)
            placed += 1
    return pts


def _check_capacity(cfg: SimConfig, arena: Arena) -> None:
    res = cfg.resources
    area = (2 * arena.forage_half) ** 2 - len(arena.nests) * math.pi * (
        arena.nest_radius + res.nest_clearance
    ) ** 2
    per_item = (res.spacing if res.distribution != "random" else res.min_separation) ** 2
    # Hexagonal packing of min_sep discs is the densest the random layout could ever reach.
    capacity = int(area / (per_item * (math.sqrt(3) / 2 if res.distribution == "random" else 1.0)))
    if res.count > capacity:
        raise LayoutError(
            f"resources.count = {res.count} does not fit a {cfg.arena.size:g} m arena "
            f"({res.distribution}): at most about {capacity} items"
        )


DISTRIBUTION_REGISTRY: dict[str, Callable[[SimConfig, Arena, np.random.Generator], np.ndarray]] = {
    "random": _random,
    "clustered": lambda cfg, arena, rng: _place_clusters(
        clustered_clusters(cfg.resources.count, cfg.resources.clusters), cfg, arena, rng
    ),
    "powerlaw": lambda cfg, arena, rng: _place_clusters(
        powerlaw_clusters(cfg.resources.count), cfg, arena, rng
    ),
}


def place_resources(cfg: SimConfig, rng: np.random.Generator, arena: Arena | None = None) -> np.ndarray:
    """(N, 2) item positions for one trial."""
    arena = arena or Arena.from_config(cfg)
    if cfg.resources.distribution not in DISTRIBUTION_REGISTRY:
        raise LayoutError(
            f"resources.distribution = {cfg.resources.distribution!r}; "
            f"allowed: {sorted(DISTRIBUTION_REGISTRY)}"
        )
    _check_capacity(cfg, arena)
    return DISTRIBUTION_REGISTRY[cfg.resources.distribution](cfg, arena, rng)


#: A divisor grid more elongated than this (b > GRID_ASPECT * a) is replaced by a near-square one.
GRID_ASPECT = 4


def grid_shape(robots: int) -> tuple[int, int]:
    """(along x, along y) of the start grid: a is the largest divisor of N not above sqrt(N), so the grid
    is full (CPFAExample: 2 x 3 for 6; CHOICE for other team sizes, docs/reference-mechanics.md,
    "Forage range, start-up, nest").

    CHOICE (for swarms): where that grid is a strip (b > 4 a: a prime N, or 2 x 499 for 998), it would
    reach far from the nest, past the walls of any arena for a big prime team, so the grid is near-square
    instead: a = ceil(sqrt(N)) columns, b = ceil(N / a) rows, the last row partly filled (it is still
    centred as a full row would be).  Every N from 1 to 10,000 fits a square of side sqrt(N) + 1 cells."""
    a = max(d for d in range(1, math.isqrt(robots) + 1) if robots % d == 0)
    b = robots // a
    if b > GRID_ASPECT * a:
        a = math.isqrt(robots - 1) + 1 if robots > 1 else 1
        b = -(-robots // a)
    return a, b


def start_poses(preset: RobotPreset, robots: int, arena: Arena) -> np.ndarray:
    """(R, 3) x, y, heading.  turtlebot3: evenly spaced on rings just outside the nest, facing outward
    (CHOICE); footbot: a grid centred on the origin at 0.2 m spacing, a along x by b along y (x fastest),
    every robot facing +x (CPFAExample.xml: 2 x 3 for 6)."""
    if preset.start == "grid":
        spacing = preset.start_spacing
        a, b = grid_shape(robots)
        idx = np.arange(robots)
        x = (idx % a - (a - 1) / 2) * spacing
        y = (idx // a - (b - 1) / 2) * spacing
        poses = np.stack([x, y, np.zeros(robots)], axis=1)
    else:
        gap = 2 * preset.radius + 0.05
        out = []
        ring = 0
        while len(out) < robots:
            radius = preset.nest_radius + preset.radius + 0.05 + ring * gap
            capacity = max(1, int(2 * math.pi * radius / gap))
            k = min(capacity, robots - len(out))
            offset = 0.5 * ring * (2 * math.pi / capacity)
            for i in range(k):
                ang = offset + 2 * math.pi * i / k
                out.append((radius * math.cos(ang), radius * math.sin(ang), ang))
            ring += 1
        poses = np.array(out, dtype=np.float64)
    reach = np.abs(poses[:, :2]).max() if robots else 0.0
    if reach > min(arena.wall_half, arena.size / 2):
        raise LayoutError(f"trial.robots = {robots} do not fit around the nest of a {arena.size:g} m arena")
    return poses


def nest_start_poses(
    preset: RobotPreset,
    robots: int,
    arena: Arena,
    nests_cfg,
    centres: np.ndarray,
    rng: np.random.Generator,
    jitter: float,
) -> np.ndarray:
    """(R, 3) start poses with several nests (docs/mpfa.md, "Nests"): the robots in blocks, nest 0's first
    (robots * k // N to robots * (k + 1) // N serve nest k, as the reference's distribute blocks), each
    block on the preset's start grid around its nest (``grid``, jittered as the single nest's) or uniform
    in a ``start_box`` square around it, at least a body apart and off every nest centre, facing anywhere
    (``box``, the MPFA's start)."""
    n = len(centres)
    out = np.empty((robots, 3))
    gap = 2.0 * preset.radius + 0.01
    gap2 = gap * gap
    # robots placed so far by cell of side ``gap``: a candidate is compared with the 3 x 3 cells around it
    cells: dict[tuple[int, int], list[tuple[float, float]]] = {}
    lim = min(arena.wall_half, arena.size / 2) - preset.radius
    for k in range(n):
        lo, hi = robots * k // n, robots * (k + 1) // n
        share = hi - lo
        if share == 0:
            continue
        cx, cy = centres[k]
        if nests_cfg.start == "grid":
            poses = start_poses(
                preset, share, Arena(arena.size, arena.forage_half, math.inf, arena.nest_radius)
            )
            poses[:, 0] += cx
            poses[:, 1] += cy
            poses += rng.uniform(-jitter, jitter, poses.shape)
            out[lo:hi] = poses
            continue
        half = nests_cfg.start_box / 2.0
        for i in range(lo, hi):
            for _ in range(10_000):
                x, y = rng.uniform(cx - half, cx + half), rng.uniform(cy - half, cy + half)
                if abs(x) > lim or abs(y) > lim:
                    continue
                cx_, cy_ = math.floor(x / gap), math.floor(y / gap)
                near = (
                    q for dx in (-1, 0, 1) for dy in (-1, 0, 1) for q in cells.get((cx_ + dx, cy_ + dy), ())
                )
                if any((qx - x) ** 2 + (qy - y) ** 2 < gap2 for qx, qy in near):
                    continue
                break
            else:
                raise LayoutError(
                    f"nests.start_box = {nests_cfg.start_box:g} m cannot hold nest {k}'s {share} robots"
                )
            cells.setdefault((cx_, cy_), []).append((x, y))
            out[i] = (x, y, rng.uniform(-math.pi, math.pi))
    reach = np.abs(out[:, :2]).max() if robots else 0.0
    if reach > min(arena.wall_half, arena.size / 2):
        raise LayoutError(f"trial.robots = {robots} do not fit around the nests of a {arena.size:g} m arena")
    return out
