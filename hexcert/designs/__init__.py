"""Hexapod designs: Gough-Stewart platforms, guideway hexapods, design files and built-ins."""

from .base import Design
from .files import from_dict, load, names
from .gough_stewart import GoughStewart
from .guideway import Guideway

__all__ = ["Design", "GoughStewart", "Guideway", "from_dict", "load", "names"]
