"""The grid world: configuration, text maps, the batched core, Gymnasium envs and rendering."""

from rilnav.env.config import GridNavConfig
from rilnav.env.layouts import Layout, LayoutError, format_layout, parse_layout

__all__ = ["GridNavConfig", "Layout", "LayoutError", "format_layout", "parse_layout"]
