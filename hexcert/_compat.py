"""``tomllib`` on every supported Python (the standard library from 3.11, ``tomli`` before)."""

import sys

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["tomllib"]
