"""The working area: tool points reachable for every orientation of a cone (first paper, Fig. 5).

A grid point ``p`` (multiples of ``spacing``, so that the plane x = 0 is a grid plane) belongs
to the workspace when, for every tool axis of the orientation set, some allowed spin puts the
platform at a pose that satisfies every constraint:

- actuator range: strut length in ``[l_min, l_max]``; or a real slider root with ``s ∈ [0, 1]``;
- joint cone γ (``design.joint_cone_deg``): the angle between the strut and the base z axis at
  the base joint, and between the strut and the platform z axis at the platform joint;
- above the base: every platform joint above the base plane z = 0;
- strut collision (off by default): the segments of two struts that share no joint stay at
  least ``strut_diameter`` apart;
- singularity (off by default): cond(J) at most ``max_cond``.

The grid box comes from a coarse pass over the ball the design can reach (refined down to the
requested grid when it finds nothing) and grows until no reachable point lies on its boundary
layer; a separate piece of workspace that the coarse grid misses entirely, away from the rest,
would be missed too.

The orientation set is :func:`hexcert.rotations.cone_orientations` (the tool axis along z,
then ``rings`` rings of ``azimuths`` axes, the last on the cone). ``spin_policy="zero"`` uses
spin 0 only (the paper: "no rotation angle was used whenever such orientation was feasible");
``"first-feasible"`` tries ``spins_deg`` in order when spin 0 fails and keeps the first that
works. Points are rejected early: each orientation is tested only on the points that passed
the previous ones, slab by slab to bound memory.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from ._checks import as_scalar, check_option
from .exceptions import InputError
from .flags import BELOW_BASE, COLLISION, REASONS, SINGULAR
from .geometry import jacobian_rows, struts
from .kinematics import joint_cone_flags
from .rotations import cone_orientations, tilt_azimuth

if TYPE_CHECKING:
    from .designs.base import Design

SPIN_POLICIES = ("zero", "first-feasible")
"""Spin 0 only (the paper), or the first of ``spins_deg`` that works."""
#: Largest coarse grid evaluated at once when looking for the workspace.
COARSE_MAX_POINTS = 2_000_000
MAX_REACH = 1e100
"""Largest reach of a design whose workspace is searched (lengths beyond it overflow the
grid's arithmetic long before they mean anything)."""
MAX_POSES = 5_000_000
"""Default of ``WorkspaceOptions.max_poses``: most poses (points × orientations) a workspace
may have. A map holds every pose at once (position, rotation, indices, angles: about
:data:`POSE_BYTES` each with its table row), so 5 million poses take about 3 GiB."""
POSE_BYTES = 600
"""Memory per pose of a certified map, for the estimate in messages (p and R 96 bytes, the
indices and angles 40, the table's 18 columns and their copies the rest)."""
MAX_ORIENTATIONS = 1_000
"""Default of ``WorkspaceOptions.max_orientations``: ``1 + rings × azimuths`` at most (the
grid search holds a float per grid point and orientation)."""


@dataclass(frozen=True)
class WorkspaceOptions:
    """Every setting of :func:`workspace`, with its default."""

    rings: int = 2
    azimuths: int = 8
    spin_policy: str = "zero"
    spins_deg: tuple = (30.0, -30.0, 60.0, -60.0, 90.0, -90.0, 120.0, -120.0, 150.0, -150.0,
                        180.0)
    joint_cones: bool = True
    above_base: bool = True
    strut_diameter: float | None = None
    max_cond: float | None = None
    max_points: int = 60_000_000
    slab_points: int = 400_000
    coarse_cells: int = 48
    keep_removed: bool = False
    max_poses: int = MAX_POSES
    """Refuse (``ValueError`` naming the spacing) a workspace whose poses, estimated from the
    coarse pass before the requested grid is evaluated, exceed this."""
    max_orientations: int = MAX_ORIENTATIONS
    """Most orientations (``1 + rings × azimuths``) accepted."""


@dataclass(frozen=True, eq=False)
class Workspace:
    """Reachable grid points of a design over an orientation set.

    ``points`` ``(M, 3)``; ``spins`` ``(M, K)`` the spin (radians) used for each orientation;
    ``orientations`` ``(K, 2)`` (tilt, azimuth); ``box`` the grid box ``(lo, hi)``; with
    ``keep_removed``, ``removed`` ``(M', 3)`` and ``removed_flags`` (the reasons the first
    failing orientation gave) and ``removed_orientation``.
    """

    design: Any
    spacing: float
    cone_deg: float
    options: WorkspaceOptions
    points: np.ndarray
    spins: np.ndarray
    orientations: np.ndarray
    box: tuple
    grid_points: int
    rejected: dict
    removed: np.ndarray | None = field(default=None, repr=False)
    removed_flags: np.ndarray | None = field(default=None, repr=False)
    removed_orientation: np.ndarray | None = field(default=None, repr=False)

    @property
    def volume(self) -> float:
        """Number of points times the cell volume ``spacing³``."""
        return float(self.points.shape[0] * self.spacing**3)

    def rotations(self) -> np.ndarray:
        """Rotation of every (point, orientation) pair, ``(M, K, 3, 3)``."""
        tilt = self.orientations[None, :, 0]
        az = self.orientations[None, :, 1]
        return tilt_azimuth(np.broadcast_to(tilt, self.spins.shape),
                            np.broadcast_to(az, self.spins.shape), self.spins)

    def poses(self):
        """Flattened poses: positions ``(M·K, 3)``, rotations ``(M·K, 3, 3)``, and the point and
        orientation index of each."""
        M, K = self.spins.shape
        R = self.rotations().reshape(M * K, 3, 3)
        pi = np.repeat(np.arange(M), K)
        oi = np.tile(np.arange(K), M)
        return self.points[pi], R, pi, oi

    def section(self, axis: str = "x", value: float = 0.0) -> np.ndarray:
        """Points in the grid plane nearest ``axis = value``, as ``(M', 3)``."""
        k = "xyz".index(axis)
        plane = np.round(value / self.spacing) * self.spacing
        return self.points[np.abs(self.points[:, k] - plane) < 0.5 * self.spacing]

    def convergence(self) -> tuple[float, float, float]:
        """Volume at ``spacing`` and at ``spacing / 2``, and their relative difference."""
        fine = workspace(self.design, self.spacing / 2, self.cone_deg, self.options)
        v, vf = self.volume, fine.volume
        return v, vf, (abs(v - vf) / vf if vf else 0.0)


def segment_distances(P0, P1, Q0, Q1) -> np.ndarray:
    """Minimum distances between segments ``P0P1`` and ``Q0Q1`` (batched over leading axes)."""
    u, v, w0 = P1 - P0, Q1 - Q0, P0 - Q0
    a = np.einsum("...i,...i", u, u)
    b = np.einsum("...i,...i", u, v)
    c = np.einsum("...i,...i", v, v)
    d = np.einsum("...i,...i", u, w0)
    e = np.einsum("...i,...i", v, w0)
    den = a * c - b * b
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.where(den > 1e-12 * a * c, (b * e - c * d) / den, 0.0)
    s = np.clip(s, 0.0, 1.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.clip((b * s + e) / c, 0.0, 1.0)
        s = np.clip((b * t - d) / a, 0.0, 1.0)
    diff = w0 + s[..., None] * u - t[..., None] * v
    return np.linalg.norm(diff, axis=-1)


def _strut_pairs(design) -> list[tuple[int, int]]:
    """Pairs of struts that share no joint (those sharing one touch by construction)."""
    share = {i: set(g) for g in design.platform_joint_groups for i in g}
    return [(i, j) for i in range(6) for j in range(i + 1, 6) if j not in share[i]]


def pose_flags(design, points: np.ndarray, R: np.ndarray, opts: WorkspaceOptions) -> np.ndarray:
    """Constraint flags of the poses ``(points[k], R)`` for one rotation ``R``, ``(M,)``."""
    Ra = design.platform_joints @ R.T  # (6, 3)
    A = points[:, None, :] + Ra[None]
    sol = design.solve_legs(A)
    B, flags = sol.base, sol.flags
    _, w = struts(A, B)
    if opts.joint_cones:
        flags = flags | joint_cone_flags(design, w, np.broadcast_to(R, (points.shape[0], 3, 3)))
    if opts.above_base:
        flags = flags | np.where((A[..., 2] < 0).any(axis=1), BELOW_BASE, 0)
    if opts.strut_diameter is not None:
        pairs = np.array(_strut_pairs(design))
        dist = segment_distances(B[:, pairs[:, 0]], A[:, pairs[:, 0]],
                                 B[:, pairs[:, 1]], A[:, pairs[:, 1]])
        with np.errstate(invalid="ignore"):
            flags = flags | np.where((dist < opts.strut_diameter).any(axis=1), COLLISION, 0)
    if opts.max_cond is not None:
        J = jacobian_rows(Ra, w)
        cond = np.full(points.shape[0], np.inf)
        fin = np.isfinite(J).all(axis=(1, 2))
        if fin.any():
            cond[fin] = np.linalg.cond(J[fin])
        flags = flags | np.where(~(cond <= opts.max_cond), SINGULAR, 0)
    return flags


def _count(value, name: str, lo: int) -> int:
    """An integer option ``≥ lo`` (``bool`` is not one)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name}: expected an integer, got {type(value).__name__}")
    if value < lo:
        raise InputError(f"{name}: expected an integer of at least {lo}, got {value}")
    return int(value)


def _check_options(spacing, cone_deg, opts: WorkspaceOptions):
    h = as_scalar(spacing, "spacing", positive=True)
    cone = as_scalar(cone_deg, "cone_deg", nonnegative=True)
    if cone >= 90:
        raise InputError(f"cone_deg: expected an angle below 90 degrees, got {cone}")
    rings, az = _count(opts.rings, "rings", 0), _count(opts.azimuths, "azimuths", 1)
    limit = _count(opts.max_orientations, "max_orientations", 1)
    _count(opts.max_poses, "max_poses", 1)
    _count(opts.max_points, "max_points", 1)
    if 1 + rings * az > limit:
        raise InputError(f"rings, azimuths: {rings} × {az} gives {1 + rings * az:,} "
                         f"orientations, more than max_orientations = {limit:,}")
    check_option(opts.spin_policy, "spin_policy", SPIN_POLICIES)
    if opts.strut_diameter is not None:
        as_scalar(opts.strut_diameter, "strut_diameter", positive=True)
    if opts.max_cond is not None:
        as_scalar(opts.max_cond, "max_cond", positive=True)
    return h, cone


def _spins(opts: WorkspaceOptions) -> np.ndarray:
    extra = np.radians(opts.spins_deg) if opts.spin_policy == "first-feasible" else np.zeros(0)
    return np.concatenate([[0.0], extra])


def _evaluate(design, pts, orients, spins, opts):
    """Survivors of every orientation (with the spin used) among grid points ``pts``."""
    M, K = pts.shape[0], orients.shape[0]
    alive = np.arange(M)
    used = np.zeros((M, K))
    first_fail = np.zeros(M, dtype=int)
    fail_flags = np.zeros(M, dtype=int)
    for k in range(K):
        pending = alive
        ok_any = np.zeros(M, dtype=bool)
        first = np.zeros(M, dtype=int)
        for s_i, spin in enumerate(spins):
            if pending.size == 0:
                break
            R = tilt_azimuth(orients[k, 0], orients[k, 1], spin)
            f = pose_flags(design, pts[pending], R, opts)
            good = f == 0
            ok_any[pending[good]] = True
            used[pending[good], k] = spin
            if s_i == 0:
                first[pending] = f
            pending = pending[~good]
        failed = alive[~ok_any[alive]]
        first_fail[failed], fail_flags[failed] = k, first[failed]
        alive = alive[ok_any[alive]]
        if alive.size == 0:
            break
    keep = np.zeros(M, dtype=bool)
    keep[alive] = True
    return keep, used, first_fail, fail_flags


GRID_MAX_POINTS = 2.0**40
"""Grids of more points are refused before any array is made (the finer limits,
``max_points`` and ``max_poses``, are checked by the callers)."""


def _grid(lo, hi, h):
    """The grid axes over the box ``[lo, hi]`` at spacing ``h`` (``InputError`` for a grid
    that cannot be made: too many points, or a box that is not finite)."""
    with np.errstate(over="ignore", invalid="ignore"):
        counts = np.ceil(np.asarray(hi) / h) - np.floor(np.asarray(lo) / h) + 1
        total = float(np.prod(counts))
    if not np.isfinite(total) or total > GRID_MAX_POINTS:
        raise InputError(f"spacing: a grid at spacing {h:g} over the box {np.min(lo):.3g} to "
                         f"{np.max(hi):.3g} would have {total:.3g} points; use a larger spacing "
                         "(or check the design's lengths)")
    axes = [np.arange(np.floor(lo[i] / h), np.ceil(hi[i] / h) + 1) * h for i in range(3)]
    return axes


def workspace(design: Design, spacing: float, cone_deg: float,
              options: WorkspaceOptions | None = None, **overrides: Any) -> Workspace:
    """Grid points reachable for every orientation of the cone (see the module docstring).

    Parameters
    ----------
    design : Design
        The hexapod.
    spacing : float
        Grid spacing (length units); the plane x = 0 is a grid plane.
    cone_deg : float
        Half-angle of the cone of tool axes, degrees, in [0, 90).
    options : WorkspaceOptions, optional
        Orientation set, spin policy and constraints; defaults when omitted.
    **overrides
        Fields of :class:`WorkspaceOptions` to replace, e.g.
        ``workspace(d, 1.0, 20, spin_policy="first-feasible")``.

    Returns
    -------
    Workspace
        ``points``, the spins used, ``volume`` (points × spacing³), the grid box and the count
        of grid points each constraint rejected.

    Raises
    ------
    ValueError
        A bad spacing, cone or option, or a grid of more than ``max_points`` points.
    TypeError
        An option that should be a string is not.
    """
    opts = options or WorkspaceOptions()
    bad = set(overrides) - set(WorkspaceOptions.__dataclass_fields__)
    if bad:
        raise ValueError(f"workspace: unknown option {sorted(bad)[0]!r}; expected one of "
                         f"{', '.join(WorkspaceOptions.__dataclass_fields__)}")
    opts = replace(opts, **overrides)
    h, cone = _check_options(spacing, cone_deg, opts)
    orients = cone_orientations(cone, opts.rings, opts.azimuths)
    # Most restrictive orientations (the cone's boundary) first: earlier rejection.
    order = np.argsort(-orients[:, 0], kind="stable")
    spins = _spins(opts)
    search = _Search(design, h, cone, opts, orients, order, spins)
    box = search.coarse_box()
    if isinstance(box, Workspace):
        return box
    return search.grow(*box)


@dataclass(frozen=True)
class _Search:
    """The search for the grid box of a workspace: one requested grid and orientation set."""

    design: Any
    h: float
    cone: float
    opts: WorkspaceOptions
    orients: np.ndarray
    order: np.ndarray
    spins: np.ndarray

    def fine(self, ax):
        return _fine_pass(self.design, ax, self.orients, self.order, self.spins, self.opts)

    def empty(self, n: int) -> Workspace:
        return _empty(self.design, self.h, self.cone, self.opts, self.orients, n)

    def coarse_box(self):
        """``(lo, hi, coarse spacing)`` of a first box around the reachable points found by a
        coarse pass over the reach ball, or the empty workspace.

        A workspace too thin for the coarse grid is looked for on finer ones, and at last on the
        requested grid itself, so that an empty result always means that the requested grid
        has no reachable point."""
        h, opts = self.h, self.opts
        reach = self.design.reach()
        if not (np.isfinite(reach) and 0 < reach <= MAX_REACH):
            raise InputError(f"design {self.design.name!r}: its reach {reach:.3g} is outside the "
                             f"supported range of lengths (up to {MAX_REACH:g}); check its "
                             "lengths (l_max, radii)")
        ball = (np.full(3, -reach), np.full(3, reach))
        cells = opts.coarse_cells
        while True:
            coarse = 2 * reach / cells
            if coarse <= h or (cells + 1) ** 3 > COARSE_MAX_POINTS:
                ax = _grid(*ball, h)
                n = int(np.prod([a.size for a in ax]))
                if n > opts.max_points:
                    raise InputError(f"spacing: no reachable point found on coarse grids; the "
                                     f"grid of spacing {h:g} over the reach of the design needs "
                                     f"{n:,} points, more than max_points = {opts.max_points:,}")
                found = self.fine(ax)[0]
                if found.shape[0] == 0:
                    return self.empty(n)
                return found.min(axis=0) - h, found.max(axis=0) + h, h
            ax = _grid(*ball, coarse)
            cpts = np.stack(np.meshgrid(*ax, indexing="ij"), -1).reshape(-1, 3)
            ckeep, _, _, _ = _evaluate(self.design, cpts, self.orients[self.order], self.spins,
                                       opts)
            if ckeep.any():
                found = cpts[ckeep]
                ratio = coarse / h
                self.check_poses(found.shape[0] * ratio**3 if ratio < 1e100 else np.inf)
                return found.min(axis=0) - coarse, found.max(axis=0) + coarse, coarse
            cells *= 2

    def check_poses(self, points: float) -> None:
        """Refuse before the fine pass when about ``points`` workspace points (from the coarse
        pass: its reachable points times the cell ratio) give more than ``max_poses`` poses."""
        poses = points * self.orients.shape[0]
        if poses > self.opts.max_poses:
            gib = poses * POSE_BYTES / 2**30
            raise InputError(
                f"spacing: at spacing {self.h:g} the workspace has about {poses:,.0f} poses "
                f"({points:,.0f} points × {self.orients.shape[0]} orientations, about "
                f"{gib:,.1f} GiB), more than max_poses = {self.opts.max_poses:,}; use a larger "
                "spacing (--spacing) or raise the limit (--max-poses)")

    def grow(self, lo, hi, coarse) -> Workspace:
        """The requested grid over the box, grown until no reachable point lies on its boundary
        layer."""
        h, opts = self.h, self.opts
        for _ in range(8):
            ax = _grid(lo, hi, h)
            n = int(np.prod([a.size for a in ax]))
            if n > opts.max_points:
                raise InputError(f"spacing: a grid at spacing {h} needs {n:,} points, more than "
                                 f"max_points = {opts.max_points:,}; use a larger spacing")
            result = self.fine(ax)
            pts = result[0]
            if pts.shape[0] == 0:
                return self.empty(n)
            on_lo = np.isclose(pts.min(axis=0), [a[0] for a in ax])
            on_hi = np.isclose(pts.max(axis=0), [a[-1] for a in ax])
            if not (on_lo.any() or on_hi.any()):
                break
            lo = lo - coarse * on_lo
            hi = hi + coarse * on_hi
        else:
            raise RuntimeError("workspace: the grid box kept growing; the design's reach is wrong")
        pts, used, rejected, removed, rflags, rorient = result
        return Workspace(self.design, h, self.cone, opts, pts, used, self.orients,
                         (np.array([a[0] for a in ax]), np.array([a[-1] for a in ax])), n,
                         rejected, removed, rflags, rorient)


def _fine_pass(design, ax, orients, order, spins, opts):
    """Evaluate the grid slab by slab over z."""
    xs, ys, zs = ax
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    plane = np.stack([X.ravel(), Y.ravel()], -1)
    per = max(1, opts.slab_points // plane.shape[0])
    pts, used = [], []
    removed, rflags, rorient = [], [], []
    counts = {bit: 0 for bit in REASONS}
    for a in range(0, zs.size, per):
        z = zs[a:a + per]
        slab = np.concatenate([np.column_stack([plane, np.full(plane.shape[0], zz)])
                               for zz in z])
        keep, u, ff, fl = _evaluate(design, slab, orients[order], spins, opts)
        pts.append(slab[keep])
        inv = np.empty_like(order)
        inv[order] = np.arange(order.size)
        used.append(u[keep][:, inv])
        for bit in counts:
            counts[bit] += int(np.count_nonzero(fl[~keep] & bit))
        if opts.keep_removed:
            removed.append(slab[~keep])
            rflags.append(fl[~keep])
            rorient.append(order[ff[~keep]])
    rejected = {REASONS[b]: c for b, c in counts.items() if c}

    def cat(xs, shape):
        return np.concatenate(xs) if xs else np.zeros(shape)

    return (cat(pts, (0, 3)), cat(used, (0, orients.shape[0])), rejected,
            cat(removed, (0, 3)) if opts.keep_removed else None,
            cat(rflags, (0,)).astype(int) if opts.keep_removed else None,
            cat(rorient, (0,)).astype(int) if opts.keep_removed else None)


def _empty(design, h, cone, opts, orients, n=0) -> Workspace:
    z = np.zeros((0, 3))
    return Workspace(design, h, cone, opts, z, np.zeros((0, orients.shape[0])), orients,
                     (np.zeros(3), np.zeros(3)), n, {},
                     z if opts.keep_removed else None,
                     np.zeros(0, int) if opts.keep_removed else None,
                     np.zeros(0, int) if opts.keep_removed else None)
