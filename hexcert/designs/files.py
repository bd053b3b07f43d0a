"""Design files (TOML) and the built-in designs.

A design file names its ``type`` and either its explicit geometry or the parameters of the
paper's constructor (a ``[from_radii]`` or ``[from_params]`` table)::

    type = "gough-stewart"
    name = "jelenkovic2004-table1"
    [from_radii]
    r_base = 50.0
    ...

Files are data: they are parsed with ``tomllib`` and every key is checked; nothing is evaluated.

**Limits.** A file is read only up to :data:`MAX_FILE_BYTES` (1 MiB; the built-in designs are
under 1 KiB), and a cheap pre-scan (:func:`prescan`) refuses, before ``tomllib`` sees the
text, nesting deeper than :data:`MAX_DEPTH` (arrays, inline tables and dotted keys together)
and more than :data:`MAX_KEYS` keys: ``tomllib`` recurses once per level and a 100,000-deep
dotted key costs it gigabytes. Every problem with a file — unreadable, not UTF-8, not TOML,
too large, an unknown or missing key, a value of the wrong type or out of range — raises
:class:`hexcert.exceptions.InputError` (a ``ValueError``) naming the file and the field;
:func:`read_toml` is shared with the tolerance files of the command line.
"""

from __future__ import annotations

import math
import re
from importlib import resources
from pathlib import Path
from typing import Any

from .._checks import printable, shown
from .._compat import tomllib
from ..exceptions import InputError
from .base import Design
from .gough_stewart import GoughStewart
from .guideway import Guideway

TYPES: dict[str, type[Design]] = {}
"""Design types by their file ``type``; :func:`register` adds one."""
COMMON = ("type", "name", "description", "units")
MAX_FILE_BYTES = 1 << 20
"""Largest design or tolerance file read (1 MiB)."""
MAX_DEPTH = 32
"""Deepest nesting of arrays, inline tables and dotted keys accepted in a file."""
MAX_KEYS = 10_000
"""Most keys (``=`` signs) accepted in a file."""

_STRINGS = re.compile(r'"""[\s\S]*?"""|\'\'\'[\s\S]*?\'\'\'|"(?:[^"\\\n]|\\.)*"|\'[^\'\n]*\'|#[^\n]*')


def prescan(text: str, source: str) -> None:
    """Refuse text that would make ``tomllib`` recurse or allocate without bound: nesting of
    ``[`` / ``{`` deeper than :data:`MAX_DEPTH`, dotted keys of more parts, more than
    :data:`MAX_KEYS` keys. Strings and comments are skipped; the scan is linear in the text
    (it may count a bracket that TOML would reject anyway, never miss one).
    """
    bare = _STRINGS.sub(lambda m: '""' + "\n" * m.group().count("\n"), text)
    depth = 0
    for m in re.finditer(r"[\[\]{}]", bare):
        depth += 1 if m.group() in "[{" else -1
        if depth > MAX_DEPTH:
            line = bare.count("\n", 0, m.start())
            key = bare.splitlines()[line].split("=", 1)[0].strip()[:40]
            raise InputError(f"{source}: line {line + 1} ({printable(key)}): arrays or tables "
                             f"nested deeper than {MAX_DEPTH} levels; expected a flat design "
                             "or tolerance file")
    keys = bare.count("=")
    if keys > MAX_KEYS:
        raise InputError(f"{source}: {keys:,} keys, more than {MAX_KEYS:,}; expected a "
                         "design or tolerance file")
    for segment in re.split(r"[\n{,]", bare):
        key = segment.split("=", 1)[0] if "=" in segment else (
            segment if segment.lstrip().startswith("[") else "")
        if key.count(".") >= MAX_DEPTH:
            raise InputError(f"{source}: a dotted key of more than {MAX_DEPTH} parts "
                             f"({printable(key.strip()[:40])}...); expected a design or "
                             "tolerance file")


def read_toml(path, what: str = "design file") -> dict:
    """The parsed contents of a TOML file, within the limits of the module docstring.

    Raises :class:`~hexcert.exceptions.InputError` naming ``path`` for a file that is missing,
    unreadable, larger than :data:`MAX_FILE_BYTES`, not UTF-8, too deeply nested or not TOML.
    """
    path = Path(path)
    source = printable(str(path))
    try:
        with open(path, "rb") as fh:
            data = fh.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise InputError(f"{source}: cannot read the {what} ({exc.strerror or exc})") from exc
    if len(data) > MAX_FILE_BYTES:
        raise InputError(f"{source}: the {what} is larger than {MAX_FILE_BYTES:,} bytes")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(f"{source}: cannot read the {what} (not UTF-8 text: byte "
                         f"{exc.start})") from exc
    return parse_toml(text, source)


def parse_toml(text: str, source: str) -> dict:
    """``tomllib.loads(text)`` after :func:`prescan`, errors as :class:`InputError`."""
    prescan(text, source)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{source}: not a valid TOML file ({printable(str(exc))})") from exc
    except RecursionError as exc:  # the pre-scan should make this unreachable
        raise InputError(f"{source}: nested too deeply") from exc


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
    """A built-in design by name, or a design from a TOML file.

    Raises :class:`~hexcert.exceptions.InputError` (a ``ValueError``) for an unknown name or
    any problem with the file (module docstring, *Limits*).
    """
    name = str(name_or_path)
    if name in names():
        res = resources.files(__package__) / "builtin" / f"{name}.toml"
        return from_dict(parse_toml(res.read_text(encoding="utf-8"), name), name)
    path = Path(name)
    if path.suffix != ".toml" or not path.is_file():
        raise InputError(f"design: unknown design {shown(name)}; expected a TOML file or one "
                         f"of {', '.join(names())}")
    return from_dict(read_toml(path), printable(str(path)))


def from_dict(data: dict, source: str = "design") -> Design:
    """Build a design from the parsed contents of a design file, checking every key.

    Every error — a key, a type, a value — is an :class:`~hexcert.exceptions.InputError`
    naming ``source`` (the constructors' ``TypeError`` / ``ValueError`` included). Control
    characters in the name are escaped (``\\x1b``), so that printing it is safe.
    """
    if not isinstance(data, dict) or not data:
        raise InputError(f"{source}: empty design file; expected a field 'type' and the "
                         "design's geometry")
    kind = data.get("type")
    if not isinstance(kind, str) or kind not in TYPES:
        raise InputError(f"{source}: field 'type' must be one of {sorted(TYPES)}, got "
                         f"{shown(kind)}")
    cls: Any = TYPES[kind]
    method, required, optional = cls.file_constructor
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str) or not name:
        raise InputError(f"{source}: field 'name' must be a non-empty string, got {shown(name)}")
    name = printable(name)
    for key in ("description",):
        if key in data and not isinstance(data[key], str):
            raise InputError(f"{source}: field '{key}' must be a string, got {shown(data[key])}")
    try:
        if method in data:
            _check_keys(data, COMMON + (method,), (), source)
            params = data[method]
            if not isinstance(params, dict):
                raise InputError(f"{source}: field '{method}' must be a table")
            _check_keys(params, required + optional, required, f"{source} [{method}]")
            units = {"units": data["units"]} if "units" in data else {}
            return getattr(cls, method)(**params, name=name, **units)
        required, optional = cls.file_fields
        _check_keys(data, COMMON + required + optional, required, source)
        fields = {k: data[k] for k in required + optional if k in data}
        return cls(**fields, name=name)
    except (TypeError, ValueError) as exc:
        message = printable(str(exc))
        if message.startswith(source):
            raise
        raise InputError(f"{source}: {message}") from exc


def _check_keys(data: dict, allowed, required, source: str) -> None:
    for key in data:
        if key not in allowed:
            raise InputError(f"{source}: unknown key {shown(key)}; expected one of "
                             f"{', '.join(allowed)}")
    for key in required:
        if key not in data:
            raise InputError(f"{source}: missing field '{key}'")


def _plain(value):
    """A design attribute as TOML data: arrays as nested lists of floats, finite numbers."""
    if hasattr(value, "tolist"):
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, str):
        return value
    x = float(value)
    if not math.isfinite(x):
        raise ValueError(f"cannot write the non-finite number {x} to TOML")
    return x


def write_toml(design: Design, path) -> None:
    """Write ``design`` with its explicit geometry; :func:`load` reads it back exactly."""
    Path(path).write_text(toml_text(design), encoding="utf-8")


def toml_text(design: Design) -> str:
    """The design file text of ``design`` (explicit geometry), written by ``tomli-w``."""
    import tomli_w

    required, optional = design.file_fields
    data: dict[str, Any] = {"type": design.file_type, "name": design.name}
    for key in required + optional:
        value = getattr(design, key)
        if value is not None:
            data[key] = _plain(value)
    return tomli_w.dumps(data)


def builtin_text(name: str) -> str:
    """The design file of the built-in design ``name``, as shipped (with its comments)."""
    if name not in names():
        raise InputError(f"design: unknown built-in design {shown(name)}; expected one of "
                         f"{', '.join(names())}")
    return (resources.files(__package__) / "builtin" / f"{name}.toml").read_text(encoding="utf-8")
