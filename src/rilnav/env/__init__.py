"""The grid world: configuration, text maps, the batched core, Gymnasium envs and rendering."""

from rilnav.env.numba_cache import ensure_cache_dir

ensure_cache_dir()  # before any kernel module: a cache folder keyed on the kernel sources (docs/BENCHMARKS.md)

from rilnav.env.config import GridNavConfig  # noqa: E402
from rilnav.env.layouts import Layout, LayoutError, format_layout, parse_layout  # noqa: E402

__all__ = ["GridNavConfig", "Layout", "LayoutError", "format_layout", "parse_layout"]
