"""Several UAVs in one building: the exact separation check between their plans."""

from .separation import Approach, TimedPath, closest_approach, conflicts, pairwise_approaches

__all__ = ["Approach", "TimedPath", "closest_approach", "conflicts", "pairwise_approaches"]
