"""The expert planner and the collection of its demonstrations."""

from rilnav.expert.planner import ExpertPolicy, ShortestPathPolicy

__all__ = ["ExpertPolicy", "ShortestPathPolicy"]
