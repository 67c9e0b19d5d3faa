"""The world: arenas, robot start poses, resource distributions (docs/cpfa.md, "Arena, robots, motion" and
"Resource distributions")."""

from llmforage.world.layout import (
    DISTRIBUTION_REGISTRY,
    Arena,
    LayoutError,
    place_resources,
    powerlaw_clusters,
    powerlaw_rank,
    start_poses,
)

__all__ = [
    "DISTRIBUTION_REGISTRY",
    "Arena",
    "LayoutError",
    "place_resources",
    "powerlaw_clusters",
    "powerlaw_rank",
    "start_poses",
]
