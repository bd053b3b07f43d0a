"""Design files (TOML) and the built-in designs.

A design file names its ``type`` and either its explicit geometry or the parameters of the
paper's constructor (a ``[from_radii]`` or ``[from_params]`` table)::

    type = "gough-stewart"
    name = "jelenkovic2004-table1"
    [from_radii]
    r_base = 50.0
    ...

Files are data: they are parsed with ``tomllib`` and every key is checked; nothing is evaluated.
"""

from __future__ import annotations

import math
from importlib import resources
from pathlib import Path
from typing import Any

from .._compat import tomllib
from .base import Design
from .gough_stewart import GoughStewart
from .guideway import Guideway

TYPES: dict[str, type[Design]] = {}
"""Design types by their file ``type``; :func:`register` adds one."""
COMMON = ("type", "name", "description")


def register(cls: type[Design]) -> type[Design]:
    """Make design files of ``cls.file_type`` load as ``cls`` (keys from ``cls.file_fields``
    and ``cls.file_constructor``)."""
    TYPES[cls.file_type] = cls
    return cls


register(GoughStewart)
register(Guideway)


def names() -> list[str]:
    """Names of the built-in designs."""
    folder = resources.files(__package__) / "builtin"
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def load(name_or_path) -> Design:
    """A built-in design by name, or a design from a TOML file."""
    text, source = _read(name_or_path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{source}: not a valid TOML file ({exc})") from exc
    return from_dict(data, source)


def _read(name_or_path) -> tuple[str, str]:
    name = str(name_or_path)
    if name in names():
        res = resources.files(__package__) / "builtin" / f"{name}.toml"
        return res.read_text(encoding="utf-8"), name
    path = Path(name)
    if path.suffix != ".toml" or not path.exists():
        raise ValueError(f"design: unknown design {name!r}; expected a TOML file or one of "
                         f"{', '.join(names())}")
    try:
        return path.read_text(encoding="utf-8"), str(path)
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: cannot read the design file ({exc})") from exc


def from_dict(data: dict, source: str = "design") -> Design:
    """Build a design from the parsed contents of a design file, checking every key."""
    kind = data.get("type")
    if kind not in TYPES:
        raise ValueError(f"{source}: field 'type' must be one of {sorted(TYPES)}, got {kind!r}")
    cls: Any = TYPES[kind]
    method, required, optional = cls.file_constructor
    name = data.get("name", Path(source).stem)
    if method in data:
        _check_keys(data, COMMON + (method,), (), source)
        params = data[method]
        if not isinstance(params, dict):
            raise ValueError(f"{source}: field '{method}' must be a table")
        _check_keys(params, required + optional, required, f"{source} [{method}]")
        return getattr(cls, method)(**params, name=name)
    required, optional = cls.file_fields
    _check_keys(data, COMMON + required + optional, required, source)
    fields = {k: data[k] for k in required + optional if k in data}
    return cls(**fields, name=name)


def _check_keys(data: dict, allowed, required, source: str) -> None:
    for key in data:
        if key not in allowed:
            raise ValueError(f"{source}: unknown key '{key}'; expected one of {', '.join(allowed)}")
    for key in required:
        if key not in data:
            raise ValueError(f"{source}: missing field '{key}'")


def _fmt(value) -> str:
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if hasattr(value, "tolist"):
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_fmt(v) for v in value) + "]"
    x = float(value)
    if not math.isfinite(x):
        raise ValueError(f"cannot write the non-finite number {x} to TOML")
    return repr(x)


def write_toml(design: Design, path) -> None:
    """Write ``design`` with its explicit geometry; :func:`load` reads it back exactly."""
    Path(path).write_text(toml_text(design), encoding="utf-8")


def toml_text(design: Design) -> str:
    """The design file text of ``design`` (explicit geometry)."""
    required, optional = design.file_fields
    lines = [f"type = {_fmt(design.file_type)}", f"name = {_fmt(design.name)}"]
    for key in required + optional:
        value = getattr(design, key)
        if value is not None:
            lines.append(f"{key} = {_fmt(value)}")
    return "\n".join(lines) + "\n"
