"""Random BoxQPs for the bound tests, and brute force over every corner."""

import itertools

import numpy as np

import hexcert as hc
from hexcert.bounds import core


def brute_force(problem):
    """``max ‖G x‖`` over all 2ⁿ corners, and a maximising corner."""
    n = problem.n
    best, arg = -1.0, None
    S = np.array(list(itertools.product([-1.0, 1.0], repeat=n))) if n else np.ones((1, 0))
    X = S * problem.t
    if problem._A is not None:
        vals = np.sqrt(np.maximum(np.einsum("ki,ij,kj->k", X, problem._A, X), 0))
    else:
        vals = np.linalg.norm(X @ problem.G.T, axis=1)
    k = int(np.argmax(vals))
    best, arg = float(vals[k]), X[k]
    return best, arg


def random_boxqp(rng, m_max=12, rank=None):
    """A random problem: rank 1-6, widths over six orders of magnitude, with zero columns,
    parallel columns and zero widths mixed in."""
    m = int(rng.integers(1, m_max + 1))
    r = int(rng.choice([1, 2, 3, 3, 3, 6])) if rank is None else rank
    rows = 3 if r <= 3 else 6
    G = rng.normal(size=(rows, r)) @ rng.normal(size=(r, m))
    t = 10.0 ** rng.uniform(-3, 3, m)
    if m > 2 and rng.random() < 0.3:
        G[:, rng.integers(m)] = 0.0
    if m > 2 and rng.random() < 0.4:
        i, j = rng.choice(m, 2, replace=False)
        G[:, j] = G[:, i] * rng.choice([-1, 1]) * 10.0 ** rng.uniform(-2, 2)
    if rng.random() < 0.1:
        t[rng.integers(m)] = 0.0
    if rng.random() < 0.2:
        G *= 10.0 ** rng.uniform(-6, 6)
    return hc.BoxQP(G, t)


def exact_max(Gh):
    """The exact maximum ``‖Ĝσ‖²`` by the core's exact path, its corner and the bound's pad."""
    b = core.solve(Gh, "exact")
    V = np.einsum("nrm,nm->nr", Gh, b.sigma)
    val = np.einsum("nr,nr->n", V, V)
    return val, b.sigma, b.upper - np.sqrt(val)
