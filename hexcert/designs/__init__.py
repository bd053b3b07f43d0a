"""Hexapod designs: Gough-Stewart platforms, guideway hexapods, design files and built-ins."""

from .base import Design, LegSolution
from .files import from_dict, load, names, register
from .gough_stewart import GoughStewart
from .guideway import Guideway

__all__ = ["Design", "GoughStewart", "Guideway", "LegSolution", "from_dict", "load", "names",
           "register"]
