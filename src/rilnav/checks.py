"""Checks for config fields: each raises `ValueError` naming the field, the value and what is allowed."""

from __future__ import annotations

from typing import Any


def require_ints(config: Any, names: tuple[str, ...], low: int = 1, optional: bool = False,
                 high: int | None = None) -> None:
    """Each field is an integer >= `low` and, when given, <= `high` (or None, when `optional`)."""
    for name in names:
        value = getattr(config, name)
        if optional and value is None:
            continue
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise ValueError(f"{name}={value!r} must be an integer >= {low}{' or None' if optional else ''}")
        if high is not None and value > high:
            raise ValueError(f"{name}={value!r} is too large: allowed {low}..{high}")


def require_numbers(config: Any, names: tuple[str, ...], low: float, high: float, low_open: bool = False) -> None:
    """Each field is a number in [low, high], or (low, high] when `low_open`."""
    for name in names:
        value = getattr(config, name)
        number = not isinstance(value, bool) and isinstance(value, (int, float))
        if not number or not (low < value if low_open else low <= value) or not value <= high:
            raise ValueError(f"{name}={value!r} must be a number in {'(' if low_open else '['}{low}, {high}]")


def require_bools(config: Any, names: tuple[str, ...]) -> None:
    """Each field is True or False."""
    for name in names:
        value = getattr(config, name)
        if not isinstance(value, bool):
            raise ValueError(f"{name}={value!r} must be true or false")
