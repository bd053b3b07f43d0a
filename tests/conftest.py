"""Shared fixtures; hypothesis runs derandomised so every run checks the same cases."""

import pytest
from hypothesis import HealthCheck, settings

import hexcert as hc

settings.register_profile(
    "hexcert", derandomize=True, deadline=None, max_examples=60,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile("hexcert")

DESIGNS = ["jelenkovic2004-table1", "jelenkovic2004-table3", "wang-xu-6-3"]


@pytest.fixture(params=DESIGNS)
def design(request):
    return hc.designs.load(request.param)


def random_poses(design, n, rng, spread=0.08, tilt=0.15):
    """Poses scattered around the design's nominal pose, with the reachable ones kept."""
    p0, _ = design.nominal_pose()
    p = p0 + rng.normal(size=(n, 3)) * spread * design.size
    R = hc.exp_so3(rng.normal(size=(n, 3)) * tilt)
    ok = design.inverse_kinematics(p, R).reachable
    return p[ok], R[ok]
