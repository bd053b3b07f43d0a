"""The certification core and the design contract: one path from a pose to its certificate."""

import ast
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import hexcert as hc
from hexcert.bounds import core
from hexcert.bounds.relaxation import cheap_bound
from hexcert.cli import _parser

from .conftest import DESIGNS, random_poses

PACKAGE = Path(hc.__file__).parent


def random_tolerances(rng, zero_fields=()):
    """Per-coordinate tolerances over two decades, some fields zero."""
    t = {"strut_length": rng.uniform(0, 0.02, 6), "slider": rng.uniform(0, 0.02, 6),
         "base_joint": rng.uniform(0, 0.02, (6, 3)),
         "base_joint_centre": rng.uniform(0, 0.02, (6, 3)) * 10 ** rng.uniform(-2, 0),
         "platform_joint": rng.uniform(0, 0.02, (6, 3)),
         "platform_joint_centre": rng.uniform(0, 0.02, (6, 3))}
    for f in zero_fields:
        t[f] = 0.0
    return hc.Tolerances(**t)


@given(name=st.sampled_from(DESIGNS), seed=st.integers(0, 2**31 - 1),
       zero=st.sets(st.sampled_from(["slider", "base_joint", "platform_joint_centre"])),
       target=st.sampled_from(["position", "orientation"]))
def test_both_paths_give_the_same_certificate(name, seed, zero, target):
    d = hc.designs.load(name)
    rng = np.random.default_rng(seed)
    tol = random_tolerances(rng, zero)
    p, R = random_poses(d, 6, rng)
    pc = hc.certify_poses(d, p, R, tol, target=target)
    for k in range(p.shape[0]):
        P = hc.error_problem(d, p[k], R[k], tol, target)
        c = hc.certify(P)
        assert pc.upper[k] == pytest.approx(c.upper, rel=1e-12)
        assert pc.lower[k] == pytest.approx(c.lower, rel=1e-12)
        assert pc.status[k] == c.status
        assert P.is_corner(pc.witness[k])
        assert P.value(pc.witness[k]) == pytest.approx(P.value(c.witness), rel=1e-12)


@pytest.mark.parametrize("name", DESIGNS)
def test_batched_relaxation_agrees_with_clarabel_and_brackets_the_maximum(name):
    d = hc.designs.load(name)
    rng = np.random.default_rng(5)
    tol = random_tolerances(rng)
    p, R = random_poses(d, 12, rng)
    exact = hc.certify_poses(d, p, R, tol)
    rel = hc.certify_poses(d, p, R, tol, method="relaxation")
    assert np.all(rel.upper >= exact.lower) and np.all(rel.lower <= exact.upper)
    assert set(rel.method) == {"relaxation"}
    for k in range(3):  # the same SDP value as cvxpy + Clarabel on the unmerged problem
        c = hc.certify(hc.error_problem(d, p[k], R[k], tol), "relaxation")
        assert rel.upper[k] <= c.upper * (1 + 1e-6)
        assert rel.upper[k] >= c.upper * (1 - 1e-5)


@pytest.mark.parametrize("method", list(core.METHODS))
@pytest.mark.parametrize("name", DESIGNS)
def test_misspelt_options_raise_whatever_the_method(name, method):
    # a broad `except ValueError` around error_problem once turned these into `unreachable`
    d = hc.designs.load(name)
    p, R = d.nominal_pose()
    tol = hc.Tolerances.uniform(0.01)
    with pytest.raises(ValueError, match="target"):
        hc.certify_poses(d, p, R, tol, target="positon", method=method)
    with pytest.raises(TypeError, match="target"):
        hc.certify_poses(d, p, R, tol, target=None, method=method)
    with pytest.raises(TypeError, match="tolerances"):
        hc.certify_poses(d, p, R, 0.01, method=method)
    with pytest.raises(ValueError, match="method"):
        hc.certify_poses(d, p, R, tol, method=method + "x")
    with pytest.raises(TypeError, match="method"):
        hc.certify_poses(d, p, R, tol, method=1)


def test_unassembled_pose_has_its_own_error_and_is_marked_in_batches():
    d = hc.designs.load("jelenkovic2004-table3")
    far = np.array([0.0, 0.0, 500.0])
    with pytest.raises(hc.UnassembledPoseError):
        hc.error_problem(d, far, np.eye(3), hc.Tolerances.uniform(0.01))
    for method in core.METHODS:
        pc = hc.certify_poses(d, [far, d.nominal_pose()[0]], np.eye(3),
                              hc.Tolerances.uniform(0.01), method=method)
        assert pc.status[0] == "unreachable" and pc.upper[0] == np.inf
        assert pc.status[1] in ("exact", "certified")


def test_a_registered_method_is_accepted_everywhere():
    @core.register_method("triangle")
    def triangle(Gh, options, planes=(), rank=None):
        out = core._result(Gh.shape[0], Gh.shape[2], "triangle")
        out.upper[:] = [cheap_bound(g) for g in Gh]
        return out

    try:
        P = hc.BoxQP(np.array([[1.0, 2.0], [0.0, 1.0]]), [1.0, 1.0])
        c = hc.certify(P, "triangle")
        assert c.method == "triangle" and c.upper >= hc.certify(P).upper
        d = hc.designs.load("jelenkovic2004-table1")
        pc = hc.certify_poses(d, *d.nominal_pose(), hc.Tolerances.uniform(0.01),
                              method="triangle")
        assert pc.upper[0] >= hc.certify_poses(d, *d.nominal_pose(),
                                               hc.Tolerances.uniform(0.01)).upper[0]
        args = _parser().parse_args(["certify", "jelenkovic2004-table1", "--out", "x.csv",
                                     "--method", "triangle"])
        assert args.method == "triangle"
    finally:
        del core.METHODS["triangle"]


def test_design_contract_is_declared():
    abstract = hc.Design.__abstractmethods__
    assert {"solve_legs", "base_from_actuators", "actuator_scale", "actuator_range",
            "base_points", "reach"} <= abstract
    for cls in (hc.GoughStewart, hc.Guideway):
        assert not cls.__abstractmethods__
        for attr in ("file_type", "file_fields", "file_constructor", "actuator_label",
                     "source_kinds"):
            assert getattr(cls, attr)

    class Incomplete(hc.Design):
        def solve_legs(self, A, branch=None):
            raise NotImplementedError

    with pytest.raises(TypeError, match="abstract"):
        Incomplete()


def test_a_new_design_type_is_one_class_and_its_registration(tmp_path):
    @dataclass(frozen=True, eq=False)
    class Telescopic(hc.GoughStewart):
        """A Gough-Stewart platform whose actuators are read as extensions beyond l_min."""

        file_type = "telescopic"
        actuator_label = "strut extensions"

    hc.designs.register(Telescopic)
    try:
        base = hc.designs.load("jelenkovic2004-table1")
        text = hc.designs.files.toml_text(Telescopic(base.base_joints, base.platform_joints,
                                                     50.0, 90.0, name="tele"))
        assert text.startswith('type = "telescopic"')
        f = tmp_path / "t.toml"
        f.write_text(text)
        d = hc.designs.load(f)
        assert type(d) is Telescopic and d.actuator_label == "strut extensions"
        assert len(d.error_sources) == 78
    finally:
        del hc.designs.files.TYPES["telescopic"]


def _module_imports(path: Path) -> set[str]:
    """hexcert modules imported at module level (not inside functions or TYPE_CHECKING)."""
    tree = ast.parse(path.read_text())
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    package = parts if path.name == "__init__.py" else parts[:-1]
    out = set()
    for node in tree.body:
        if isinstance(node, ast.If):  # `if TYPE_CHECKING:` blocks are not imports at run time
            continue
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[:len(package) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
                names = [mod] + [f"{mod}.{a.name}" for a in node.names]
            else:
                names = [node.module or ""] + [f"{node.module}.{a.name}" for a in node.names]
            out |= {n for n in names if n.startswith("hexcert")}
        elif isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("hexcert")}
    return out


def _modules() -> dict[str, Path]:
    mods = {}
    for path in PACKAGE.rglob("*.py"):
        rel = path.relative_to(PACKAGE.parent).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        mods[".".join(parts)] = path
    return mods


def test_no_import_cycle_between_modules():
    mods = _modules()
    graph = {m: {i for i in _module_imports(p) if i in mods and i != m} for m, p in mods.items()}
    # a package's __init__ re-exports its modules; edges into a package are edges to its init
    state: dict[str, int] = {}

    def visit(m, stack):
        state[m] = 1
        for n in sorted(graph[m]):
            if n.startswith(m + "."):  # a package importing its own submodules
                continue
            if state.get(n) == 1 and not m.startswith(n + "."):
                raise AssertionError("import cycle: " + " -> ".join(stack + [n]))
            if n not in state:
                visit(n, stack + [n])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])
    # designs and kinematics do not reach back up
    assert not any(i.startswith("hexcert.kinematics") for i in graph["hexcert.designs.base"])
    assert not any(i.startswith("hexcert.designs") for i in graph["hexcert.kinematics"])
    assert graph["hexcert.flags"] == set() and graph["hexcert.geometry"] == set()


@pytest.mark.parametrize("module", sorted(_modules()))
def test_every_module_imports_on_its_own(module):
    r = subprocess.run([sys.executable, "-c", f"import {module}"], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0, r.stderr[-2000:]
