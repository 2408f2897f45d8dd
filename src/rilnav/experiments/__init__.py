"""Experiments: comparisons, statistics, reports (above agents in the dependency direction)."""
