"""Layer 1, the world: what really happens. Nothing here knows about the filter."""

from lmsel.world.episode_world import EpisodeWorld, Observations

__all__ = ["EpisodeWorld", "Observations"]
