"""The batched zonotope path drops tied corners that cannot win (``exact._may_win``); the
winner, its value and the problems sent to the per-problem path must be those of evaluating
every tied corner, bit for bit: on the 6-3 map's poses (many concurrent circles), jittered,
and on random problems with planted ties."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hexcert.bounds import exact

from .test_exact_batch import map_problems


def without_pruning(monkeypatch, Gh, planes):
    """``zonotope_max_batch`` with every tied corner kept."""
    with monkeypatch.context() as mp:
        mp.setattr(exact, "_may_win", lambda best, norms, rows, *rest: np.ones(rows.size, bool))
        return exact.zonotope_max_batch(Gh, planes)


def assert_same(a, b):
    for x, y in zip(a, b):
        assert np.array_equal(x, y)


@pytest.mark.parametrize("target", ["position", "orientation"])
@pytest.mark.parametrize("jitter", [0.0, 1e-3])
def test_pruning_keeps_the_winner_on_map_poses(monkeypatch, target, jitter):
    Gh, planes = map_problems(target, jitter, spacing=1.0)
    assert_same(exact.zonotope_max_batch(Gh, planes), without_pruning(monkeypatch, Gh, planes))


def test_pruning_drops_most_tied_corners_of_the_orientation_map(monkeypatch):
    """The point of it: on the symmetric grid most tied pair corners lie well inside."""
    Gh, planes = map_problems("orientation", spacing=1.0)
    seen = []
    keep = exact._may_win

    def count(*args):
        k = keep(*args)
        seen.append((k.size, int(k.sum())))
        return k

    monkeypatch.setattr(exact, "_may_win", count)
    exact.zonotope_max_batch(Gh, planes)
    rows, kept = np.sum(seen, axis=0)
    assert kept < 0.6 * rows


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2 ** 32 - 1), st.integers(4, 11))
def test_pruning_keeps_the_winner_with_planted_ties(seed, m):
    rng = np.random.default_rng(seed)
    N = 30
    Gh = rng.normal(size=(N, 3, m))
    # third columns in the plane of two others (concurrent circles), some exactly
    for j in range(2, m, 3):
        a, b = rng.normal(size=2)
        Gh[:, :, j] = a * Gh[:, :, j - 2] + b * Gh[:, :, j - 1]
    Gh[::4, :, m - 1] = 0.0  # a zero column now and then
    with pytest.MonkeyPatch.context() as mp:
        full = without_pruning(mp, Gh, ())
    assert_same(exact.zonotope_max_batch(Gh, ()), full)
