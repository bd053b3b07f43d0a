"""The ``hexcert`` command line.

    hexcert designs [--show NAME]
    hexcert ik DESIGN --position X Y Z [--euler-deg Z Y X]
    hexcert fk DESIGN --actuators A1 .. A6 [--method newton|incremental]
    hexcert workspace DESIGN [--spacing H] [--cone-deg C]
    hexcert certify DESIGN [--tolerance T | --tolerances FILE.toml] [--spacing H] [--cone-deg C]
                    [--target position|orientation] [--method auto|relaxation|exact]
                    [--model first-order|nonlinear [--pose-boxes N]]
                    [--jobs N] [--scheduler ADDRESS] [--resume] --out FILE.parquet|FILE.csv
                    [--report report.html [--pdf [FILE.pdf]]] [--spec E]
                    [--angle-unit deg|urad] [--json]
                    [--distribution uniform|normal [--sigma-factor K]] [--quiet]
    hexcert allocate DESIGN --max-error E [--cost FILE.toml | --scale] [--fix FIELD=VALUE ...]
                    [--limit FIELD=LO:HI ...] [--spacing H] [--cone-deg C] [--target ...]
                    [--out TOLERANCES.toml]
    hexcert report FILE [-o report.html] [--spec E] [--pdf [FILE.pdf]] [--json]
    hexcert compare D1 D2 ... [--tolerance T] [--spacing H] [--cone-deg C] [--out FILE]

Also ``python -m hexcert``. Lengths are in the design's unit (its ``units`` key, ``mm`` for the
built-in designs), angles in degrees, orientation errors in degrees or µrad (``--angle-unit``).

DESIGN is a built-in name (``hexcert designs``) or a TOML file. Exit codes: 0 done, 2 bad input
(:class:`hexcert.exceptions.InputError` or a usage error: one line on stderr), 1 failure (any
other exception: ``hexcert: failed: ...``; ``ik``: the pose is not reachable; ``fk``: no
convergence), 3 the certified worst case exceeds ``--spec``, 130 interrupted (finished chunks
are kept; rerun with ``--resume``).

Input policy:

- numbers are numbers: ``--spacing``, ``--tolerance`` and the rest are checked as they are
  parsed (finite, positive where it matters); in design and tolerance files a string or a
  boolean where a number is expected is an error (``r_base = "50"``, ``all = true``);
- a tolerance file must set at least one key; a key that is no error source of the design
  (``slider`` on a Gough-Stewart platform) is ignored with a warning on stderr, and so is a
  file whose tolerances are all zero;
- files are read within the limits of :mod:`hexcert.designs.files` (1 MiB, nesting);
- ``--jobs`` above the number of cores is lowered to it, with a warning;
- ``--max-poses`` (default :data:`hexcert.workspace.MAX_POSES`) bounds the poses of a
  workspace, estimated before the grid is evaluated;
- an existing ``--out`` / ``--report`` / ``-o`` file is overwritten, and stderr says so
  (``hexcert: warning: overwriting ...``): reruns and ``--resume`` keep working unattended,
  and nothing is replaced silently.

Messages are one line: values are shortened and control characters escaped.
"""

from __future__ import annotations

import argparse
import datetime
import hashlib
import json
import os
import platform
import shlex
import sys
import time
from pathlib import Path

import numpy as np

from . import designs
from ._checks import as_array, printable
from .bounds.core import METHODS
from .designs.files import read_toml
from .errors import TARGETS, Tolerances
from .exceptions import InputError
from .kinematics import FK_METHODS
from .nonlinear import MODELS
from .poses import certify_poses
from .rotations import euler_zyx, euler_zyx_angles
from .runs import DaskOptions
from .sources import FIELDS
from .store import TABLE_SUFFIXES, PartStore, run_lock, table_meta, write_table
from .tables import certify_workspace, compare, summarize
from .workspace import MAX_ORIENTATIONS, MAX_POSES, SPIN_POLICIES, WorkspaceOptions, workspace

TOLERANCE_KEYS = ("all",) + FIELDS
"""Keys of a tolerance file: every field of :class:`hexcert.Tolerances`, and ``all``."""


BadInput = InputError
"""Input a user can fix (the name this module used before :class:`InputError`)."""


def warn(message: str) -> None:
    """One line on stderr, ``hexcert: warning: ...``."""
    print(f"hexcert: warning: {printable(message)}", file=sys.stderr)


def read_tolerances(path, design=None) -> Tolerances:
    """Tolerances from a TOML file: keys of :class:`Tolerances`, and ``all`` for the rest.

    Raises :class:`InputError` naming the file and the key for an empty file, an unknown key,
    a value that is not a number or an array of numbers (strings and booleans are not), or not
    a valid half-width. With ``design`` (one or several), a key that is no error source of it
    is reported on stderr (it changes nothing).
    """
    src = printable(str(path))
    data = read_toml(path, "tolerance file")
    if not data:
        raise InputError(f"{src}: empty tolerance file; expected at least one of "
                         f"{', '.join(TOLERANCE_KEYS)}")
    for key, value in data.items():
        if key not in TOLERANCE_KEYS:
            raise InputError(f"{src}: unknown key {printable(repr(key))[:60]}; expected one of "
                             f"{', '.join(TOLERANCE_KEYS)}")
        try:
            as_array(value, key)
            Tolerances.uniform(value) if key == "all" else Tolerances(**{key: value})
        except (TypeError, ValueError) as exc:
            message = printable(str(exc))
            raise InputError(f"{src}: {message if key in message else key + ': ' + message}"
                             ) from exc
    base = data.get("all", 0.0)
    fields = {k: data.get(k, base) for k in TOLERANCE_KEYS[1:]}
    try:
        tol = Tolerances(**fields)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{src}: {printable(str(exc))}") from exc
    used = set(TOLERANCE_KEYS[1:])
    for d in ([] if design is None else design if isinstance(design, list) else [design]):
        have = {k.field for k in d.source_kinds}
        used &= have
        for key in data:
            if key != "all" and key not in have and np.any(np.asarray(getattr(tol, key)) > 0):
                warn(f"{src}: {key} is not an error source of this design ({d.name}); ignored")
    if all(not np.any(np.asarray(getattr(tol, k)) > 0) for k in used):
        warn(f"{src}: every tolerance of the design's error sources is zero; every bound "
             "will be 0")
    return tol


def _tolerances(args) -> Tolerances:
    if args.tolerances and args.tolerance is not None:
        raise InputError("--tolerance and --tolerances: give one of them")
    if args.tolerances:
        names = getattr(args, "designs", None) or [getattr(args, "design", None)]
        return read_tolerances(args.tolerances, [designs.load(n) for n in names if n])
    t = 0.01 if args.tolerance is None else args.tolerance
    if not np.isfinite(t) or t < 0:
        raise InputError(f"--tolerance: expected a non-negative number, got {t}")
    return Tolerances.uniform(t)


def _check_writable(path: Path, suffixes) -> None:
    """Fail before computing when the output cannot be written; say on stderr when an
    existing file will be overwritten (the policy of the module docstring)."""
    if path.suffix not in suffixes:
        raise BadInput(f"{path}: expected a file ending in {' or '.join(suffixes)}")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise BadInput(f"{path}: the folder {parent} does not exist")
    if path.is_dir():
        raise BadInput(f"{path}: is a folder; expected a file name")
    probe = parent / f".{path.name}.{os.getpid()}.probe"
    try:
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise BadInput(f"{path}: cannot write there ({exc.strerror})") from exc
    if path.exists() and not os.access(path, os.W_OK):
        raise BadInput(f"{path}: cannot write there (the file is read-only)")
    if path.is_file():
        warn(f"overwriting the existing file {path}")


def _ws_options(args) -> WorkspaceOptions:
    return WorkspaceOptions(rings=args.rings, azimuths=args.azimuths, spin_policy=args.spin_policy,
                            max_poses=args.max_poses, max_cond=getattr(args, "max_cond", None))


def _number(kind: str):
    """An argparse type: a finite float, ``kind`` one of ``finite``, ``non-negative``,
    ``positive`` (argparse turns the ``ValueError`` into a one-line usage error, exit 2)."""

    def parse(text: str) -> float:
        x = float(text)  # a ValueError is argparse's "invalid float value"
        if not np.isfinite(x) or (kind == "positive" and x <= 0) or (
                kind == "non-negative" and x < 0):
            raise argparse.ArgumentTypeError(f"expected a {kind} number, got {printable(text)[:40]}")
        return x

    parse.__name__ = "float"
    return parse


def _count(lo: int, hi: int | None = None):
    """An argparse type: an integer in ``[lo, hi]``."""

    def parse(text: str) -> int:
        n = int(text)  # a ValueError is argparse's "invalid int value"
        if n < lo or (hi is not None and n > hi):
            raise argparse.ArgumentTypeError(
                f"expected an integer from {lo}" + (f" to {hi:,}" if hi is not None else "")
                + f", got {n}")
        return n

    parse.__name__ = "int"
    return parse


def _jobs(text: str) -> int:
    """``--jobs``: a positive integer, lowered to the number of cores with a warning."""
    n = _count(1)(text)
    cores = os.cpu_count() or 1
    if n > cores:
        warn(f"--jobs {n}: this machine has {cores} cores; using {cores} workers")
        return cores
    return n


FEW_POINTS = 300
"""A map with fewer grid points than this is coarse: the command line warns."""
DEPENDENCIES = ("numpy", "scipy", "pandas", "cvxpy", "clarabel", "pyarrow", "matplotlib",
                "jinja2", "plotly", "tomli_w", "tqdm")
"""Packages whose versions a result table records."""


def num(x: float, digits: int = 4) -> str:
    """A number in plain notation (no exponent): :func:`hexcert.report.num`."""
    from .report import num as _num

    return _num(x, digits)


def cmd_designs(args) -> int:
    if args.show:
        sys.stdout.write(designs.files.builtin_text(args.show))
        return 0
    for name in designs.names():
        d = designs.load(name)
        print(f"{name:24s} {type(d).__name__:12s} size {num(d.size)} {d.units}")
    print("hexcert designs --show NAME prints a design's file, to start your own from")
    return 0


def cmd_ik(args) -> int:
    d = designs.load(args.design)
    R = euler_zyx(*np.radians(args.euler_deg))
    ik = d.inverse_kinematics(args.position, R)
    unit = "" if d.actuator_label.startswith("rail") else f" ({d.units})"
    print(f"{d.actuator_label}{unit}: " + " ".join(f"{v:.6f}" for v in ik.actuators))
    print("reachable" if ik.reachable else f"not reachable: {ik.reasons}")
    return 0 if ik.reachable else 1


def cmd_fk(args) -> int:
    d = designs.load(args.design)
    lo, hi = d.actuator_range()
    a = np.asarray(args.actuators, dtype=float)
    out = np.flatnonzero((a < lo) | (a > hi))
    if out.size:
        warn(f"actuators {', '.join(str(i + 1) for i in out)} outside the stroke "
             f"[{num(lo)}, {num(hi)}] of {d.name}; the pose cannot be reached")
    fk = d.forward_kinematics(args.actuators, method=args.method)
    print(f"position ({d.units}): " + " ".join(f"{v:.9f}" for v in fk.position))
    print("euler zyx (deg): " + " ".join(
        f"{v:.6f}" for v in np.degrees(euler_zyx_angles(fk.rotation))))
    print("rotation: " + " ".join(f"{v:.9f}" for v in fk.rotation.ravel()))
    print(f"converged: {bool(fk.converged)}, iterations {int(fk.iterations)}, "
          f"residual {float(fk.residual):.2e}")
    return 0 if fk.converged else 1


def cmd_workspace(args) -> int:
    d = designs.load(args.design)
    ws = workspace(d, args.spacing, args.cone_deg, _ws_options(args))
    print(f"{d.name}: {ws.points.shape[0]} points at spacing {num(ws.spacing)} {d.units}, "
          f"volume {num(ws.volume)} {d.units}³, {ws.orientations.shape[0]} orientations "
          f"(cone {num(ws.cone_deg)}°)")
    for reason, n in ws.rejected.items():
        print(f"  rejected by {reason}: {n} grid points")
    if args.out:
        import pandas as pd

        path = Path(args.out)
        _check_writable(path, TABLE_SUFFIXES)
        write_table(pd.DataFrame(ws.points, columns=["x", "y", "z"]), path)
    return 0


def cmd_certify(args) -> int:
    d = designs.load(args.design)
    tol = _tolerances(args)
    if args.continuous:
        _check_continuous(args)
    out = Path(args.out)
    _check_writable(out, TABLE_SUFFIXES)
    if args.report:
        _check_writable(Path(args.report), (".html",))
    pdf = _pdf_path(args, Path(args.report) if args.report else None)
    if out.suffix == ".parquet":
        try:
            import pyarrow  # noqa: F401
        except ImportError as exc:
            raise BadInput(f"{out}: writing Parquet needs pyarrow (pip install "
                           "'hexcert[report]'); or write a .csv") from exc
    parts = out.with_name(out.name + ".parts")
    timings: dict = {}
    stats_opts = None
    if args.distribution is not None:
        from .statistics import StatisticsOptions

        if not np.isfinite(args.sigma_factor) or args.sigma_factor <= 0:
            raise BadInput(f"--sigma-factor: expected a positive number, got {args.sigma_factor}")
        stats_opts = StatisticsOptions(sigma_factor=args.sigma_factor)
    # --spec is in the unit shown; the statistical chance of exceeding it is computed in the
    # table's (radians for orientation)
    stats_spec = None
    if args.distribution is not None and args.spec is not None:
        from .report import Display
        from .tables import units_of

        stats_spec = args.spec / Display.of(units_of(d, args.target), args.angle_unit).factor
    with run_lock(parts):  # one run per output, from its chunks to its table
        table = certify_workspace(d, tol, args.spacing, args.cone_deg, args.target,
                                  args.method, _ws_options(args), jobs=args.jobs,
                                  model=args.model, pose_boxes=args.pose_boxes,
                                  scheduler=args.scheduler, parts=parts, resume=args.resume,
                                  quiet=args.quiet, timings=timings,
                                  statistics=args.distribution, spec=stats_spec,
                                  statistics_options=stats_opts,
                                  dask_options=DaskOptions(args.scheduler_timeout,
                                                           args.worker_timeout))
        table.attrs["provenance"] = provenance(args, d, tol)
        region = None
        if args.continuous:
            region = _certify_region(d, tol, args, timings)
            table.attrs["region"] = region.summary()
        t0 = time.perf_counter()
        write_table(table, out, meta=table_meta(table))  # the configuration inside the table
        # timings for the performance study; hexcert itself reads the table's own metadata
        meta = dict(table.attrs["config"], volume=table.attrs["volume"],
                    run_id=table_meta(table)["run_id"], timings=timings)
        tmp = out.with_name(out.name + ".json.tmp")
        tmp.write_text(json.dumps(meta, indent=1, default=float))
        os.replace(tmp, out.with_name(out.name + ".json"))
        timings["io"] += time.perf_counter() - t0
        PartStore.remove_folder(parts)
    ctx = _context(table, args) if len(table) else None
    if args.json:
        print(json.dumps(_summary_json(ctx, out, args), indent=1))
    elif ctx is not None:
        _print_headline(ctx)
    if timings["points"] < FEW_POINTS:
        warn(f"the map has only {timings['points']} grid points (fewer than {FEW_POINTS}); "
             "its worst case may miss the workspace's: use a smaller --spacing")
    if not args.quiet and not args.json:
        print(f"{d.name}: volume {num(timings['volume'])} {d.units}³, {timings['points']} "
              f"points, {timings['poses']} poses; {args.target} error for tolerances "
              f"{_describe(tol)} {d.units}")
    if ctx is not None and not args.json:
        s = summarize(table) * ctx.display.factor
        print(f"per-point mean over orientations ({ctx.display.unit}):")
        print(s.to_string(float_format=lambda v: f"{v:.4f}"))
        counts = table["status"].value_counts().to_dict()
        print("status: " + ", ".join(f"{k} {v}" for k, v in counts.items())
              + f"; largest relative gap {table['relative_gap'].max():.2e}")
        _print_budget(d, tol, table, args.target)
        if args.model == "first-order":
            _nonlinear_hint(ctx, tol)
        if args.distribution is not None:
            _print_statistics(table, args.distribution, args.sigma_factor, stats_spec)
    if region is not None and not args.json:
        _print_region(region, d, ctx, timings, table)
    if ctx is None and not len(table):
        print("empty workspace: nothing to certify")
    if not args.quiet and not args.json:
        print(f"time: workspace {timings['workspace']:.2f} s, bounds {timings['bounds']:.2f} s, "
              f"I/O {timings['io']:.2f} s; wrote {out}")
    if args.report and len(table):
        from .report import write_report

        write_report(out, args.report)
        if pdf is not None:
            from .report import write_pdf

            write_pdf(args.report, pdf)
        if not args.quiet and not args.json:
            print(f"wrote {args.report}" + (f" and {pdf}" if pdf else ""))
    elif args.report:
        print("no report written: the workspace is empty", file=sys.stderr)
    return 3 if ctx is not None and ctx.spec is not None and _failed(ctx) else 0


def _check_continuous(args) -> None:
    """``--continuous`` options, checked before any work (one line naming the option)."""
    if not 0 < args.rel_gap < 1:
        raise BadInput(f"--rel-gap: expected a relative gap in (0, 1), got {args.rel_gap:g}")
    if args.spin_policy != "zero":
        raise BadInput("--continuous: regions support --spin-policy zero only")


def _certify_region(design, tol: Tolerances, args, timings: dict):
    """The continuous-workspace certificate of ``certify --continuous``."""
    from .region import RegionOptions, certify_region

    opts = RegionOptions(max_cells=args.max_cells, max_seconds=args.region_seconds,
                         volume_gap=args.volume_gap)
    t0 = time.perf_counter()
    r = certify_region(design, tol, args.cone_deg, args.target,
                       getattr(args, "model", "first-order"), rel_gap=args.rel_gap,
                       options=opts, workspace_options=_ws_options(args), jobs=args.jobs,
                       scheduler=args.scheduler,
                       dask_options=DaskOptions(args.scheduler_timeout, args.worker_timeout))
    timings["region"] = time.perf_counter() - t0
    timings["region_backend"] = (f"scheduler {args.scheduler}" if args.scheduler else
                                 f"{args.jobs} worker processes" if args.jobs > 1 else
                                 "in this process")
    return r


def _print_region(r, design, ctx, timings: dict, table) -> None:
    """The global statement and the volume bracket, under the grid map's summary."""
    from .report import Display
    from .tables import units_of

    disp = ctx.display if ctx is not None else Display.of(units_of(design, r.target), None)
    length = design.units
    print("continuous workspace (every pose of the proved-inside cells, every tool axis of "
          "the cone):")
    print("  " + r.statement(disp.unit, disp.factor))
    vg = f"{100 * r.volume_gap:.3g} %" if np.isfinite(r.volume_gap) else "unbounded"
    print(f"  volume bracket [{num(r.volume_inside)}, {num(r.volume_outside)}] {length}³ "
          f"(width {vg} of the inside volume); grid volume {num(timings['volume'])} {length}³")
    if len(table):
        grid_max = float(table["upper"].max())
        print(f"  grid maximum {disp(grid_max)} {disp.unit} vs continuous "
              f"[{disp(r.lower)}, {disp(r.upper)}] {disp.unit}; {r.cells_evaluated:,} cells in "
              f"{timings['region']:.1f} s ({r.status}; {timings['region_backend']})")


def provenance(args, design, tol: Tolerances) -> dict:
    """What a table records beside its configuration: the command line, the versions of
    hexcert and its dependencies, the date, SHA-256 of the inputs, the specification."""
    from importlib import metadata

    from . import __version__
    from .designs.files import toml_text

    versions = {"hexcert": __version__, "python": platform.python_version()}
    for name in DEPENDENCIES:
        try:
            versions[name] = metadata.version(name.replace("_", "-"))
        except metadata.PackageNotFoundError:
            pass
    sha = {"design file": _sha(toml_text(design).encode()),
           "tolerances": _sha(json.dumps(tol.to_dict(), sort_keys=True, default=float).encode())}
    for what, path in (("design source", getattr(args, "design", None)),
                       ("tolerance file", getattr(args, "tolerances", None))):
        if path and Path(path).is_file():
            sha[what] = _sha(Path(path).read_bytes())
    argv = getattr(args, "argv", None)
    return {"command": "hexcert " + shlex.join(sys.argv[1:] if argv is None else argv),
            "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "versions": versions, "inputs_sha256": sha, "spec": getattr(args, "spec", None),
            "angle_unit": getattr(args, "angle_unit", None), "host": platform.node()}


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _context(table, args):
    from .report import context_of

    return context_of(table, getattr(args, "spec", None), getattr(args, "angle_unit", None))


def _failed(ctx) -> bool:
    return bool(ctx.table["upper"].max() * ctx.display.factor > ctx.spec)


def _print_headline(ctx) -> None:
    """The certified worst case, its units and the verdict: the first lines of the output."""
    from .report import MODEL_WORDS
    from .tables import model_of

    t, d = ctx.table, ctx.display
    proved = t[np.isfinite(t["upper"])]
    unbounded = len(t) - len(proved)
    if not len(proved):
        print(f"worst case: {ctx.meta['target']} error not certified at any of the {len(t):,} "
              f"poses for {MODEL_WORDS[model_of(t)]} (nonlinear-unbounded everywhere: the "
              "tolerances are too large for a proof)")
    else:
        w = proved.loc[proved["upper"].idxmax()]
        over = f"{len(t):,} poses" if not unbounded else f"the {len(proved):,} proved poses"
        print(f"worst case: {ctx.meta['target']} error {d(w['upper'])} {d.unit} (certified for "
              f"{MODEL_WORDS[model_of(t)]} over {over}; witnessed "
              f"{d(proved['lower'].max())} {d.unit}) at ({num(w['x'])}, {num(w['y'])}, "
              f"{num(w['z'])}) {ctx.units['length']}, tilt {w['tilt_deg']:.1f}°")
    if unbounded:
        lost = t.loc[~np.isfinite(t["upper"]), "lower"].max()
        print(f"no proof for the real robot at {unbounded:,} poses (nonlinear-unbounded; "
              f"witnessed up to {d(lost)} {d.unit} there): the tolerances are too large there, "
              "or a singularity is within reach")
        if not ctx.meta.get("pose_boxes"):
            from .pose_boxes import MAX_BOXES

            print(f"--pose-boxes {MAX_BOXES} (a branch and bound over boxes of the pose space, "
                  "opt-in, slower) may prove some of them")
    if ctx.spec is not None:
        verdict = "FAIL: may exceed it" if _failed(ctx) else "PASS"
        print(f"specification {num(ctx.spec)} {d.unit}: {verdict}")


NONLINEAR_HINT = 0.01
"""Above this relative excess of the real robot over the first-order bound at the worst pose,
``certify`` says that ``--model nonlinear`` exists."""


def _nonlinear_hint(ctx, tol: Tolerances) -> None:
    """Certify the worst pose for the real robot too; say so where the first-order bound may
    be more than 1 % short of it (or where no nonlinear proof exists)."""
    from .rotations import tilt_azimuth

    t = ctx.table
    w = t.loc[t["upper"].idxmax()]
    R = tilt_azimuth(np.radians(w["tilt_deg"]), np.radians(w["azimuth_deg"]),
                     np.radians(w["spin_deg"]))
    nl = certify_poses(ctx.design, [w["x"], w["y"], w["z"]], R, tol, ctx.meta["target"],
                       ctx.meta["method"], model="nonlinear")
    if not np.isfinite(nl.upper[0]):
        print("note: at the worst pose the first-order bound has no nonlinear certificate "
              "(the tolerances are large for it); --model nonlinear certifies the real robot "
              "where it can")
    elif nl.upper[0] > (1 + NONLINEAR_HINT) * w["upper"]:
        change = 100 * (nl.lower[0] / w["upper"] - 1)
        print(f"note: the real robot is not the first-order model: at the worst pose its proved "
              f"bound is {100 * (nl.upper[0] / w['upper'] - 1):.1f} % higher (its true error at "
              f"the witness {abs(change):.2f} % {'higher' if change > 0 else 'lower'}); "
              "--model nonlinear certifies the real robot")


def _summary_json(ctx, out, args) -> dict:
    from .report import summary

    data = summary(ctx) if ctx is not None else {"poses": 0}
    if ctx is not None and "region" in ctx.table.attrs:
        data["region"] = {k: v for k, v in ctx.table.attrs["region"].items() if k != "section"}
    data["table"] = str(out)
    if getattr(args, "report", None):
        data["report"] = str(args.report)
    return data


def _print_budget(design, tol: Tolerances, table, target: str) -> None:
    """The tolerance budget: each field's share of the certified worst case."""
    from .budget import budget_table

    b = budget_table(design, tol, table, target)
    print("budget at the worst pose (share of the worst case at its witness, sensitivity "
          "d upper/d t) and over the map:")
    print(b[["width", "contribution", "share", "sensitivity", "mean_share"]].to_string(
        float_format=lambda v: f"{v:.4g}"))
    if b.attrs.get("sensitivity_note"):
        print(f"sensitivity: {b.attrs['sensitivity_note']}")


def _print_statistics(table, distribution: str, k: float, spec) -> None:
    """The statistical view, labelled so, beside the certified worst case."""
    law = "uniform on their boxes" if distribution == "uniform" else f"normal, ±t = {k:g} sigma"
    print(f"statistical (errors independent, {law}; not certified): RMS avg "
          f"{table['rms'].mean():.4g}, max {table['rms'].max():.4g}; 95 % quantile max "
          f"{table['q95'].max():.4g} (±{table['q95_err'].max():.2g}); 99.73 % quantile max "
          f"{table['q9973'].max():.4g} (±{table['q9973_err'].max():.2g}); certified worst case "
          f"{table['upper'].max():.4g}")
    if spec is not None:
        print(f"statistical: chance that the error exceeds {spec:g}: largest over poses "
              f"{table['p_exceed'].max():.3g} (99 % upper bound {table['p_exceed_hi'].max():.3g}),"
              f" mean {table['p_exceed'].mean():.3g}")


def read_cost(path) -> dict:
    """Cost weights from a TOML file: field of :class:`Tolerances` → positive weight."""
    path = Path(path)
    data = read_toml(path, "cost file")
    for key, value in data.items():
        if key not in FIELDS:
            raise BadInput(f"{path}: unknown field '{key}'; expected one of {', '.join(FIELDS)}")
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise BadInput(f"{path}: the weight of '{key}' must be a number, got {value!r}")
        if not value > 0:
            raise BadInput(f"{path}: the weight of '{key}' must be positive, got {value}")
    return {k: float(v) for k, v in data.items()}


def _assignments(items, option: str) -> dict:
    out = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep:
            raise BadInput(f"{option} {item}: expected FIELD=VALUE")
        if key not in FIELDS:
            raise BadInput(f"{option} {item}: unknown field '{key}'; expected one of "
                           f"{', '.join(FIELDS)}")
        out[key] = value
    return out


def _option_number(text: str, option: str) -> float:
    try:
        return float(text)
    except ValueError as exc:
        raise BadInput(f"{option}: expected a number, got '{text}'") from exc


def cmd_allocate(args) -> int:
    from .allocation import allocate
    from .budget import budget_table

    d = designs.load(args.design)
    if not (np.isfinite(args.max_error) and args.max_error > 0):
        raise BadInput(f"--max-error: expected a positive error limit, got {args.max_error}")
    if args.cost and args.scale:
        raise BadInput("--cost and --scale: give one of them")
    cost = "scale" if args.scale else (read_cost(args.cost) if args.cost else None)
    fixed = {k: _option_number(v, f"--fix {k}") for k, v in _assignments(args.fix, "--fix").items()}
    for k, v in fixed.items():
        if not (np.isfinite(v) and v >= 0):
            raise BadInput(f"--fix {k}: expected a non-negative half-width, got {v}")
    limits = {}
    for k, v in _assignments(args.limit, "--limit").items():
        a, sep, b = v.partition(":")
        if not sep:
            raise BadInput(f"--limit {k}={v}: expected FIELD=LO:HI (either may be empty)")
        limits[k] = (_option_number(a, f"--limit {k}") if a else None,
                     _option_number(b, f"--limit {k}") if b else None)
    if args.out:
        _check_writable(Path(args.out), (".toml",))
    a = allocate(d, args.max_error, args.spacing, args.cone_deg, args.target, cost=cost,
                 fixed=fixed, limits=limits, workspace_options=_ws_options(args), jobs=args.jobs)
    print(f"{d.name}: {args.target} error at most {args.max_error:g} on {a.poses} poses "
          f"(spacing {args.spacing:g}, cone {args.cone_deg:g}°)")
    print(a.summary().to_string(float_format=lambda v: f"{v:.6g}"))
    kind = "1/common scale" if cost == "scale" else "sum of weight / half-width"
    print(f"cost ({kind}): {a.cost:.6g}; re-certified worst case {a.worst:.6g} "
          f"({a.worst / args.max_error:.6f} of the limit)")
    print(f"cutting planes: {a.rounds} rounds, {a.constraints} cone constraints; time "
          f"{a.seconds['total']:.1f} s (map {a.seconds['map']:.1f}, solve "
          f"{a.seconds['solve']:.1f}, screening {a.seconds['screen']:.1f}, re-certification "
          f"{a.seconds['certify']:.1f})")
    b = budget_table(d, a.tolerances, a.table, args.target)
    print("budget of the allocation at its worst pose:")
    print(b[["width", "share", "sensitivity"]].to_string(float_format=lambda v: f"{v:.4g}"))
    if b.attrs.get("sensitivity_note"):
        print(f"sensitivity: {b.attrs['sensitivity_note']}")
    if args.out:
        lines = [f"# hexcert allocate {args.design} --max-error {args.max_error:g}: "
                 f"re-certified worst case {a.worst:.6g}"]
        lines += [f"{k} = {a.widths[k]!r}" for k in a.widths]
        Path(args.out).write_text("\n".join(lines) + "\n", encoding="utf-8")
        print(f"wrote {args.out}")
    return 0


def _describe(tol: Tolerances) -> str:
    vals = {k: np.unique(np.asarray(v)) for k, v in tol.to_dict().items()}
    if all(v.size == 1 for v in vals.values()) and len({float(v[0]) for v in vals.values()}) == 1:
        return f"all ±{float(next(iter(vals.values()))[0]):g}"
    return ", ".join(f"{k} ±{v.max():g}" for k, v in vals.items() if v.max() > 0)


def cmd_report(args) -> int:
    from .report import summary, write_pdf, write_report

    src = Path(args.file)
    if not src.exists():
        raise BadInput(f"{src}: no such result file")
    output = Path(args.output) if args.output else src.with_suffix(".html")
    _check_writable(output, (".html",))
    pdf = _pdf_path(args, src)
    ctx = write_report(src, output, spec=args.spec, angle_unit=args.angle_unit)
    if pdf is not None:
        write_pdf(output, pdf)
    if args.json:
        print(json.dumps(dict(summary(ctx), report=str(output)), indent=1))
    else:
        _print_headline(ctx)
        print(f"wrote {output}" + (f" and {pdf}" if pdf else ""))
    return 3 if ctx.spec is not None and _failed(ctx) else 0


def _pdf_path(args, beside: Path | None) -> Path | None:
    """``--pdf [FILE.pdf]``: its file (default ``beside`` with the ending .pdf), checked
    writable before any work; None without ``--pdf``."""
    if args.pdf is None:
        return None
    if beside is None:
        raise BadInput("--pdf: needs --report FILE.html (the PDF is printed from the report)")
    pdf = beside.with_suffix(".pdf") if args.pdf is True else Path(args.pdf)
    _check_writable(pdf, (".pdf",))
    from .report import chromium

    if chromium() is None:
        raise BadInput("--pdf needs Chromium (apt-get install chromium); none found on PATH")
    return pdf


def cmd_compare(args) -> int:
    ds = [designs.load(n) for n in args.designs]
    tol = _tolerances(args)
    if args.out:
        _check_writable(Path(args.out), TABLE_SUFFIXES)
    df = compare(ds, tol, args.spacing, args.cone_deg, args.target, args.method,
                 _ws_options(args), jobs=args.jobs, model=args.model)
    units = sorted({d.units for d in ds})
    err = units[0] if args.target == "position" else "rad"
    print(f"units: lengths {', '.join(units)}, volumes {', '.join(u + '³' for u in units)}, "
          f"{args.target} errors {err}; certified for the "
          f"{'real robot' if args.model == 'nonlinear' else 'first-order model'}")
    cols = ["design", "volume", "points", "lower_avg", "upper_avg", "upper_max", "upper_worst",
            "max_relative_gap"]
    print(df[cols].to_string(index=False, formatters={
        c: (lambda v: f"{v:.2e}") if c == "max_relative_gap" else num
        for c in cols if df[c].dtype.kind == "f"}))
    if args.out:
        out = Path(args.out)
        df.attrs["units"] = {"length": units[0] if len(units) == 1 else units, "error": err,
                             "target": args.target}
        write_table(df, out, meta={"units": df.attrs["units"],
                                   "provenance": provenance(args, ds[0], tol)})
        print(f"wrote {out}")
    return 0


class _Parser(argparse.ArgumentParser):
    """Usage errors as one line on stderr with exit code 2 (no usage dump)."""

    def error(self, message):
        message = _one_line(Exception(message))
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


LENGTH = "in the design's length unit (its 'units' key; mm for the built-in designs)"
"""How an option's help names the unit of a length."""


def _parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="hexcert", description="Certified worst-case tool-point error of a "
                 "hexapod (Stewart platform) over its tolerance box, at every pose of its "
                 "workspace. Lengths are in the design's unit (mm for the built-in designs), "
                 "angles in degrees.", epilog="Run 'hexcert COMMAND --help' for the options "
                 "of a command. Exit codes: 0 done, 1 failed, 2 bad input, 3 the worst case "
                 "exceeds --spec, 130 interrupted.")
    from . import __version__

    ap.add_argument("--version", action="version", version=f"hexcert {__version__}",
                    help="print hexcert's version and exit")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND",
                            help="one of the commands below")

    def design_arg(p):
        p.add_argument("design", metavar="DESIGN", help="a built-in design name (hexcert "
                       "designs) or a design TOML file")

    p = sub.add_parser("designs", help="list the built-in designs, or print one's file",
                       description="List the built-in designs (their size in their length "
                       "unit), or print one's TOML file to start your own design from.")
    p.add_argument("--show", metavar="NAME", choices=designs.names(),
                   help="print the TOML file of the built-in design NAME (one of "
                   f"{', '.join(designs.names())}); lengths in its 'units', angles in degrees")
    p.set_defaults(func=cmd_designs)

    p = sub.add_parser("ik", help="inverse kinematics of one pose",
                       description="Actuator values of one pose; exits 1 if the pose is not "
                       "reachable.")
    design_arg(p)
    p.add_argument("--position", type=float, nargs=3, required=True, metavar=("X", "Y", "Z"),
                   help=f"tool point in the base frame, {LENGTH}")
    p.add_argument("--euler-deg", type=_number("finite"), nargs=3, default=[0, 0, 0],
                   metavar=("Z", "Y", "X"), help="orientation Rz(z) Ry(y) Rx(x), in degrees "
                   "(default 0 0 0)")
    p.set_defaults(func=cmd_ik)

    p = sub.add_parser("fk", help="forward kinematics from the nominal pose",
                       description="The pose of given actuator values, by Newton's method from "
                       "the nominal pose; a warning for values outside the stroke.")
    design_arg(p)
    p.add_argument("--actuators", type=float, nargs=6, required=True,
                   metavar=("A1", "A2", "A3", "A4", "A5", "A6"),
                   help=f"strut lengths 1-6 {LENGTH}, or a guideway design's rail "
                   "parameters s in [0, 1] (no unit)")
    p.add_argument("--method", choices=FK_METHODS, default="newton",
                   help="newton (default) or incremental (the rod-increment baseline)")
    p.set_defaults(func=cmd_fk)

    def grid(p):
        p.add_argument("--spacing", type=_number("positive"), default=2.0,
                       help=f"grid spacing of the workspace, {LENGTH} (default 2)")
        p.add_argument("--cone-deg", type=_number("finite"), default=20.0,
                       help="half-angle of the cone of tool axes, in degrees (default 20)")
        p.add_argument("--rings", type=_count(0, MAX_ORIENTATIONS), default=2,
                       help="rings of tilted tool axes in the cone (a count; default 2)")
        p.add_argument("--azimuths", type=_count(1, MAX_ORIENTATIONS), default=8,
                       help="tool axes per ring (a count; default 8)")
        p.add_argument("--spin-policy", choices=SPIN_POLICIES, default="zero",
                       help="how the spin about the tool axis is chosen (default zero)")
        p.add_argument("--max-cond", type=_number("positive"), default=None, metavar="C",
                       help="only poses whose Jacobian's condition number cond(J) is at most C "
                       "count as the workspace (default: no limit); with --continuous it is "
                       "proved over every inside cell")
        p.add_argument("--max-poses", type=_count(1), default=MAX_POSES,
                       help="refuse a workspace estimated to have more poses (points × "
                       f"orientations, a count) than this (default {MAX_POSES:,})")

    def run(p):
        p.add_argument("--tolerance", type=_number("non-negative"), default=None,
                       help=f"every error source within ±T, {LENGTH} (default 0.01)")
        p.add_argument("--tolerances", metavar="FILE.toml", help="a TOML file of tolerances "
                       f"(keys of hexcert.Tolerances and 'all'), {LENGTH}")
        p.add_argument("--target", choices=list(TARGETS), default="position",
                       help="the error bounded: position (a length, the design's unit) or "
                       "orientation (an angle, see --angle-unit); default position")
        p.add_argument("--method", choices=list(METHODS), default="auto",
                       help="bound method (default auto: the cheapest sound path)")
        p.add_argument("--jobs", type=_jobs, default=1,
                       help="worker processes, a count (at most the number of cores; default 1)")
        p.add_argument("--model", choices=MODELS, default="first-order",
                       help="what the bounds hold for: first-order (the linearised model G x, "
                       "the default) or nonlinear (the real robot, proved where possible)")

    def shown(p):
        p.add_argument("--spec", type=_number("non-negative"), metavar="E",
                       help="the largest acceptable error, in the unit shown (the design's "
                       "length unit, or --angle-unit for orientation): pass/fail in the "
                       "output and the report; exit 3 on fail")
        p.add_argument("--angle-unit", choices=("deg", "urad"), default=None,
                       help="unit of orientation errors in the output and the report: deg "
                       "(degrees, default) or urad (µrad); radians in the table")
        p.add_argument("--json", action="store_true",
                       help="print the summary as JSON on stdout (errors in the unit shown)")

    p = sub.add_parser("workspace", help="workspace volume over an orientation cone",
                       description="Grid points reachable for every orientation of the cone, "
                       "and the volume they fill (the design's length unit, cubed).")
    design_arg(p)
    grid(p)
    p.add_argument("--out", metavar="FILE", help="write the points, in the design's length "
                   "unit (.csv or .parquet)")
    p.set_defaults(func=cmd_workspace)

    p = sub.add_parser("certify", help="certified error map of the workspace",
                       description="The certified interval of the worst-case tool error at "
                       "every pose of the workspace; prints the worst case first, with its unit.")
    design_arg(p)
    grid(p)
    run(p)
    p.add_argument("--scheduler", metavar="ADDRESS", help="Dask distributed scheduler address "
                   "(host:port), for runs beyond one machine")
    p.add_argument("--scheduler-timeout", type=_number("positive"),
                   default=DaskOptions.connect_timeout, metavar="S",
                   help="seconds for the scheduler to answer (default "
                   f"{DaskOptions.connect_timeout:g})")
    p.add_argument("--worker-timeout", type=_number("positive"),
                   default=DaskOptions.worker_timeout, metavar="S",
                   help="seconds the cluster may have no worker before the run fails (default "
                   f"{DaskOptions.worker_timeout:g}; finished chunks are kept for --resume)")
    p.add_argument("--resume", action="store_true", help="keep chunks finished by an earlier "
                   "run of the same configuration")
    p.add_argument("--pose-boxes", type=_count(0), default=0, metavar="N",
                   help="with --model nonlinear: where the enclosure leaves a pose unproved or "
                   "its gap above 5 %%, a branch and bound over boxes of the pose space with "
                   "up to N box tests a pose (and N more on its start box's faces; 20000, "
                   "0.02-0.2 s a pose, proves most Table 1 poses at t/size 3.5e-3; default 0: "
                   "off)")
    p.add_argument("--out", required=True, metavar="FILE", help="result table (.parquet or "
                   ".csv); errors in the design's length unit or radians, configuration and "
                   "units in its metadata")
    p.add_argument("--report", metavar="FILE.html", help="also write an HTML report")
    p.add_argument("--pdf", nargs="?", const=True, metavar="FILE.pdf", help="with --report: "
                   "also print the report to PDF with headless Chromium (default name: the "
                   "report's with .pdf)")
    shown(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar and fewer lines "
                   "(the progress bar is off anyway when stderr is not a terminal)")
    p.add_argument("--distribution", choices=["uniform", "normal"], default=None,
                   help="also the statistical view (not certified): errors independent, "
                   "uniform on their boxes or normal; with --spec, the chance of exceeding it")
    p.add_argument("--sigma-factor", type=_number("positive"), default=3.0, metavar="K",
                   help="normal errors: a tolerance ±t is K standard deviations (default 3)")
    p.add_argument("--continuous", action="store_true",
                   help="also certify the continuous workspace: every pose of proved-inside "
                   "cells and every tool axis of the cone, with the volume as a proved bracket "
                   "(on the backend of --jobs / --scheduler)")
    p.add_argument("--rel-gap", type=_number("finite"), default=0.01, metavar="G",
                   help="with --continuous: the requested (U - L)/U (default 0.01)")
    p.add_argument("--max-cells", type=_count(1), default=20_000_000, metavar="N",
                   help="with --continuous: most cells evaluated (default 20,000,000); a "
                   "spent budget gives a stated partial result")
    p.add_argument("--volume-gap", type=_number("non-negative"), default=0.15, metavar="V",
                   help="with --continuous: refine the workspace's boundary until "
                   "(V_outside - V_inside)/V_inside is at most V (default 0.15)")
    p.add_argument("--region-seconds", type=_number("positive"), default=None, metavar="S",
                   help="with --continuous: a wall-clock budget, like --max-cells")
    p.set_defaults(func=cmd_certify)

    p = sub.add_parser("allocate", help="cheapest tolerances with the worst case below a limit",
                       description="The tolerances of least cost whose certified first-order "
                       "worst case stays below --max-error at every pose of the map.")
    design_arg(p)
    grid(p)
    p.add_argument("--max-error", type=_number("positive"), required=True, metavar="E",
                   help="the limit on the certified worst case at every pose, in the design's "
                   "length unit (position) or radians (orientation)")
    p.add_argument("--cost", metavar="FILE.toml", help="TOML file of weights c per tolerance "
                   "field (cost = sum of c / half-width; default every weight 1)")
    p.add_argument("--scale", action="store_true",
                   help="the largest common scale of all tolerances instead of a cost")
    p.add_argument("--fix", action="append", metavar="FIELD=VALUE",
                   help="keep a tolerance field at this half-width (the design's length unit)")
    p.add_argument("--limit", action="append", metavar="FIELD=LO:HI",
                   help="bounds on a field's half-width, in the design's length unit (what a "
                   "shop can make; either may be empty)")
    p.add_argument("--target", choices=list(TARGETS), default="position",
                   help="the error bounded: tool-point position or orientation")
    p.add_argument("--jobs", type=int, default=1, metavar="N",
                   help="worker processes for the re-certification")
    p.add_argument("--out", metavar="FILE.toml",
                   help="write the allocated tolerances (a tolerance file for --tolerances)")
    p.set_defaults(func=cmd_allocate)

    p = sub.add_parser("report", help="HTML report of a result table",
                       description="The HTML report of a result table, from the table alone "
                       "(its configuration is in its metadata).")
    p.add_argument("file", metavar="FILE", help="a result table written by hexcert certify "
                   "(.parquet or .csv)")
    p.add_argument("-o", "--output", metavar="FILE.html", help="the report (default: FILE "
                   "with the ending .html, beside it)")
    p.add_argument("--pdf", nargs="?", const=True, metavar="FILE.pdf", help="also print the "
                   "report to PDF with headless Chromium (default name: FILE with .pdf)")
    shown(p)
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("compare", help="compare designs: volume and error statistics",
                       description="Workspace volume (length unit cubed) and error statistics "
                       "of several designs with the same tolerances.")
    p.add_argument("designs", nargs="+", metavar="DESIGN", help="built-in design names or "
                   "design TOML files")
    grid(p)
    run(p)
    p.add_argument("--out", metavar="FILE", help="write the comparison table (.csv or "
                   ".parquet), with its units in the metadata")
    p.set_defaults(func=cmd_compare)
    return ap


def main(argv=None) -> int:
    """Entry point of the ``hexcert`` command; returns the exit code."""
    ap = _parser()
    try:
        args = ap.parse_args(argv)
    except SystemExit as exc:  # argparse already printed its one-line usage error
        return int(exc.code or 0)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    try:
        return args.func(args)
    except KeyboardInterrupt:
        print("hexcert: interrupted; finished chunks are kept, rerun with --resume",
              file=sys.stderr)
        return 130
    except InputError as exc:
        print(f"hexcert: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        # the reader of our output went away (`hexcert ... | head`): stop as a Unix tool does
        # on SIGPIPE, quietly; what was written to disk before is complete (atomic writes)
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
        return 141
    except Exception as exc:  # a failure, not bad input
        print(f"hexcert: failed: {type(exc).__name__}: {_one_line(exc)}", file=sys.stderr)
        return 1


MESSAGE_CHARS = 400
"""Longest message printed (a longer one is cut, saying how long it was)."""


def _one_line(exc: BaseException) -> str:
    """The message of ``exc`` as one printable line of at most :data:`MESSAGE_CHARS`."""
    text = printable(str(exc))
    if len(text) > MESSAGE_CHARS:
        text = f"{text[:MESSAGE_CHARS]}... ({len(text):,} characters)"
    return text


if __name__ == "__main__":
    sys.exit(main())
