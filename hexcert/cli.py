"""The ``hexcert`` command line.

    hexcert designs
    hexcert ik DESIGN --position X Y Z [--euler-deg Z Y X]
    hexcert fk DESIGN --actuators A1 .. A6 [--method newton|incremental]
    hexcert workspace DESIGN [--spacing H] [--cone-deg C]
    hexcert certify DESIGN [--tolerance T | --tolerances FILE.toml] [--spacing H] [--cone-deg C]
                    [--target position|orientation] [--method auto|relaxation|exact]
                    [--jobs N] [--scheduler ADDRESS] [--resume] --out FILE.parquet|FILE.csv
                    [--report report.html] [--quiet]
    hexcert report FILE -o report.html
    hexcert compare D1 D2 ... [--tolerance T] [--spacing H] [--cone-deg C]

DESIGN is a built-in name (``hexcert designs``) or a TOML file. Exit codes: 0 done, 2 bad input
(one line on stderr), 1 failure, 130 interrupted (finished chunks are kept; rerun with
``--resume``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from . import designs
from ._compat import tomllib
from .bounds.core import METHODS
from .errors import TARGETS, Tolerances
from .kinematics import FK_METHODS
from .rotations import euler_zyx
from .sources import FIELDS
from .store import TABLE_SUFFIXES, PartStore, write_table
from .tables import certify_workspace, compare, summarize
from .workspace import SPIN_POLICIES, WorkspaceOptions, workspace

TOLERANCE_KEYS = ("all",) + FIELDS
"""Keys of a tolerance file: every field of :class:`hexcert.Tolerances`, and ``all``."""


class BadInput(ValueError):
    """Raised for input a user can fix; reported as one line with exit code 2."""


def read_tolerances(path) -> Tolerances:
    """Tolerances from a TOML file: keys of :class:`Tolerances`, and ``all`` for the rest."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise BadInput(f"{path}: cannot read the tolerance file ({exc.__class__.__name__})") from exc
    except tomllib.TOMLDecodeError as exc:
        raise BadInput(f"{path}: not a valid TOML file ({exc})") from exc
    for key in data:
        if key not in TOLERANCE_KEYS:
            raise BadInput(f"{path}: unknown key '{key}'; expected one of "
                           f"{', '.join(TOLERANCE_KEYS)}")
    base = data.get("all", 0.0)
    fields = {k: data.get(k, base) for k in TOLERANCE_KEYS[1:]}
    try:
        return Tolerances(**fields)
    except ValueError as exc:
        raise BadInput(f"{path}: {exc}") from exc


def _tolerances(args) -> Tolerances:
    if args.tolerances and args.tolerance is not None:
        raise BadInput("--tolerance and --tolerances: give one of them")
    if args.tolerances:
        return read_tolerances(args.tolerances)
    t = 0.01 if args.tolerance is None else args.tolerance
    if not np.isfinite(t) or t < 0:
        raise BadInput(f"--tolerance: expected a non-negative number, got {t}")
    return Tolerances.uniform(t)


def _check_writable(path: Path, suffixes) -> None:
    """Fail before computing when the output cannot be written."""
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


def _ws_options(args) -> WorkspaceOptions:
    return WorkspaceOptions(rings=args.rings, azimuths=args.azimuths, spin_policy=args.spin_policy)


def cmd_designs(args) -> int:
    for name in designs.names():
        d = designs.load(name)
        print(f"{name:24s} {type(d).__name__:12s} size {d.size:g}")
    return 0


def cmd_ik(args) -> int:
    d = designs.load(args.design)
    R = euler_zyx(*np.radians(args.euler_deg))
    ik = d.inverse_kinematics(args.position, R)
    print(f"{d.actuator_label}: " + " ".join(f"{v:.6f}" for v in ik.actuators))
    print("reachable" if ik.reachable else f"not reachable: {ik.reasons}")
    return 0


def cmd_fk(args) -> int:
    d = designs.load(args.design)
    fk = d.forward_kinematics(args.actuators, method=args.method)
    print("position: " + " ".join(f"{v:.9f}" for v in fk.position))
    print("rotation: " + " ".join(f"{v:.9f}" for v in fk.rotation.ravel()))
    print(f"converged: {bool(fk.converged)}, iterations {int(fk.iterations)}, "
          f"residual {float(fk.residual):.2e}")
    return 0 if fk.converged else 1


def cmd_workspace(args) -> int:
    d = designs.load(args.design)
    ws = workspace(d, args.spacing, args.cone_deg, _ws_options(args))
    print(f"{d.name}: {ws.points.shape[0]} points at spacing {ws.spacing:g}, "
          f"volume {ws.volume:g}, {ws.orientations.shape[0]} orientations "
          f"(cone {ws.cone_deg:g}°)")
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
    out = Path(args.out)
    _check_writable(out, TABLE_SUFFIXES)
    if args.report:
        _check_writable(Path(args.report), (".html",))
    if out.suffix == ".parquet":
        try:
            import pyarrow  # noqa: F401
        except ImportError as exc:
            raise BadInput(f"{out}: writing Parquet needs pyarrow (pip install "
                           "'hexcert[report]'); or write a .csv") from exc
    parts = out.with_name(out.name + ".parts")
    timings: dict = {}
    table = certify_workspace(d, tol, args.spacing, args.cone_deg, args.target, args.method,
                              _ws_options(args), jobs=args.jobs, scheduler=args.scheduler,
                              parts=parts, resume=args.resume, quiet=args.quiet,
                              timings=timings)
    t0 = time.perf_counter()
    write_table(table, out)
    meta = dict(table.attrs["config"], volume=table.attrs["volume"], timings=timings)
    tmp = out.with_name(out.name + ".json.tmp")
    tmp.write_text(json.dumps(meta, indent=1, default=float))
    os.replace(tmp, out.with_name(out.name + ".json"))
    timings["io"] += time.perf_counter() - t0
    PartStore.remove_folder(parts)
    if not args.quiet:
        print(f"{d.name}: volume {timings['volume']:g}, {timings['points']} points, "
              f"{timings['poses']} poses; {args.target} error for tolerances "
              f"{_describe(tol)}")
    if len(table):
        s = summarize(table)
        print(s.to_string(float_format=lambda v: f"{v:.4f}"))
        counts = table["status"].value_counts().to_dict()
        print("status: " + ", ".join(f"{k} {v}" for k, v in counts.items())
              + f"; largest relative gap {table['relative_gap'].max():.2e}")
    else:
        print("empty workspace: nothing to certify")
    if not args.quiet:
        print(f"time: workspace {timings['workspace']:.2f} s, bounds {timings['bounds']:.2f} s, "
              f"I/O {timings['io']:.2f} s; wrote {out}")
    if args.report and len(table):
        from .report import write_report

        write_report(out, args.report)
        if not args.quiet:
            print(f"wrote {args.report}")
    elif args.report:
        print("no report written: the workspace is empty", file=sys.stderr)
    return 0


def _describe(tol: Tolerances) -> str:
    vals = {k: np.unique(np.asarray(v)) for k, v in tol.to_dict().items()}
    if all(v.size == 1 for v in vals.values()) and len({float(v[0]) for v in vals.values()}) == 1:
        return f"all ±{float(next(iter(vals.values()))[0]):g}"
    return ", ".join(f"{k} ±{v.max():g}" for k, v in vals.items() if v.max() > 0)


def cmd_report(args) -> int:
    from .report import write_report

    src = Path(args.file)
    if not src.exists():
        raise BadInput(f"{src}: no such result file")
    _check_writable(Path(args.output), (".html",))
    write_report(src, args.output)
    print(f"wrote {args.output}")
    return 0


def cmd_compare(args) -> int:
    ds = [designs.load(n) for n in args.designs]
    tol = _tolerances(args)
    df = compare(ds, tol, args.spacing, args.cone_deg, args.target, args.method,
                 _ws_options(args), jobs=args.jobs)
    cols = ["design", "volume", "points", "lower_avg", "upper_avg", "upper_max", "upper_worst",
            "max_relative_gap"]
    print(df[cols].to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    return 0


class _Parser(argparse.ArgumentParser):
    """Usage errors as one line on stderr with exit code 2 (no usage dump)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="hexcert", description="Certified worst-case error bounds "
                 "for hexapods over their workspace.")
    from . import __version__

    ap.add_argument("--version", action="version", version=f"hexcert {__version__}")
    sub = ap.add_subparsers(dest="command", required=True)
    sub.add_parser("designs", help="list the built-in designs").set_defaults(func=cmd_designs)

    p = sub.add_parser("ik", help="inverse kinematics of one pose")
    p.add_argument("design")
    p.add_argument("--position", type=float, nargs=3, required=True, metavar=("X", "Y", "Z"))
    p.add_argument("--euler-deg", type=float, nargs=3, default=[0, 0, 0],
                   metavar=("Z", "Y", "X"), help="Rz(z) Ry(y) Rx(x), degrees")
    p.set_defaults(func=cmd_ik)

    p = sub.add_parser("fk", help="forward kinematics from the nominal pose")
    p.add_argument("design")
    p.add_argument("--actuators", type=float, nargs=6, required=True)
    p.add_argument("--method", choices=FK_METHODS, default="newton")
    p.set_defaults(func=cmd_fk)

    def grid(p):
        p.add_argument("--spacing", type=float, default=2.0, help="grid spacing (default 2)")
        p.add_argument("--cone-deg", type=float, default=20.0,
                       help="orientation cone half-angle, degrees (default 20)")
        p.add_argument("--rings", type=int, default=2)
        p.add_argument("--azimuths", type=int, default=8)
        p.add_argument("--spin-policy", choices=SPIN_POLICIES, default="zero")

    def run(p):
        p.add_argument("--tolerance", type=float, default=None,
                       help="every error source within ±T (default 0.01)")
        p.add_argument("--tolerances", help="a TOML file of tolerances")
        p.add_argument("--target", choices=list(TARGETS), default="position")
        p.add_argument("--method", choices=list(METHODS), default="auto")
        p.add_argument("--jobs", type=int, default=1, help="worker processes")

    p = sub.add_parser("workspace", help="workspace volume over an orientation cone")
    p.add_argument("design")
    grid(p)
    p.add_argument("--out", help="write the points (.csv or .parquet)")
    p.set_defaults(func=cmd_workspace)

    p = sub.add_parser("certify", help="certified error map of the workspace")
    p.add_argument("design")
    grid(p)
    run(p)
    p.add_argument("--scheduler", help="Dask distributed scheduler address")
    p.add_argument("--resume", action="store_true", help="keep chunks finished by an earlier run")
    p.add_argument("--out", required=True, help="result table (.parquet or .csv)")
    p.add_argument("--report", help="also write an HTML report")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_certify)

    p = sub.add_parser("report", help="HTML report of a result table")
    p.add_argument("file")
    p.add_argument("-o", "--output", required=True)
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("compare", help="compare designs: volume and error statistics")
    p.add_argument("designs", nargs="+")
    grid(p)
    run(p)
    p.set_defaults(func=cmd_compare)
    return ap


def main(argv=None) -> int:
    """Entry point of the ``hexcert`` command; returns the exit code."""
    ap = _parser()
    try:
        args = ap.parse_args(argv)
    except SystemExit as exc:  # argparse already printed its one-line usage error
        return int(exc.code or 0)
    try:
        return args.func(args)
    except KeyboardInterrupt:
        print("hexcert: interrupted; finished chunks are kept, rerun with --resume",
              file=sys.stderr)
        return 130
    except ValueError as exc:
        print(f"hexcert: error: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # a failure, not bad input
        print(f"hexcert: failed: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
