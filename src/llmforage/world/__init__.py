"""The world: arenas, robot start poses, resource distributions (spec/cpfa.md)."""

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
