"""Mutation-driven tests of app.engine.synthesis.budget (docs/testing.md).

The variable counts are checked against the LMI problem's decision variables counted
independently (the free entries of each symmetric and full matrix, enumerated), and the
resources against the documented model (memory 30 MB + 0.04 MB n_vars^1.5, time
1e-4 s n_vars^2 per solve, the documented solve counts).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from app.engine.synthesis import budget
from app.engine.synthesis.plant import plant_from_arrays


def _sym(n: int) -> int:
    """Free entries of a symmetric n x n matrix, enumerated."""
    return sum(1 for i, j in itertools.product(range(n), repeat=2) if i <= j)


def _full(r: int, c: int) -> int:
    return len(list(itertools.product(range(r), range(c))))


@pytest.mark.parametrize("n,nu,ny", [(1, 1, 1), (2, 1, 3), (3, 2, 1), (4, 3, 2)])
def test_variable_counts_are_the_lmi_unknowns(n: int, nu: int, ny: int) -> None:
    # state feedback: X symmetric n x n and Y = K X (nu x n)
    assert budget.lmi_variables(n, nu, ny, False) == _sym(n) + _full(nu, n)
    assert budget.lmi_variables(n, nu, ny, False, "h2") == _sym(n) + _full(nu, n)
    # output feedback: X, Y symmetric, Ahat n x n, Bhat n x ny, Chat nu x n, Dhat nu x ny
    want = 2 * _sym(n) + _full(n, n) + _full(n, ny) + _full(nu, n) + _full(nu, ny)
    assert budget.lmi_variables(n, nu, ny, True) == want
    assert budget.lmi_variables(n, nu, ny, True, "mixed") == want
    # lqr: the Riccati's symmetric X only, with or without output feedback
    assert budget.lmi_variables(n, nu, ny, True, "lqr") == _sym(n)
    assert budget.lmi_variables(n, nu, ny, False, "lqr") == _sym(n)
    # a count is an int (``-> int``, SynthesisCost.n_vars), not a float from true division
    for of, method in ((False, "hinf"), (True, "hinf"), (False, "lqr")):
        assert type(budget.lmi_variables(n, nu, ny, of, method)) is int


SOLVES = {"hinf": 1.0, "h2": 1.0, "lqr": 0.5, "mixed": 3.0, "bmax": 20.0}


@pytest.mark.parametrize("method", sorted(SOLVES) + ["unknown"])
@pytest.mark.parametrize("state_measured", [True, False])
def test_estimate_sizes_follows_the_documented_cost_model(method: str, state_measured: bool) -> None:
    n, nu, ny = 3, 2, 1
    c = budget.estimate_sizes(method, n, nu, ny, state_measured)
    of = method != "lqr" and not state_measured
    if method == "lqr":
        nv = _sym(n)
    elif of:
        nv = 2 * _sym(n) + _full(n, n) + _full(n, ny) + _full(nu, n) + _full(nu, ny)
    else:
        nv = _sym(n) + _full(nu, n)
    solves = SOLVES.get(method, 3.0)  # an unknown method is costed like the several-solve "mixed"
    assert c.method == method
    assert c.n_states == n
    assert c.output_feedback is of
    assert c.n_vars == nv
    np.testing.assert_allclose(c.memory_mb, 30.0 + 0.04 * nv ** 1.5, rtol=1e-12)
    np.testing.assert_allclose(c.seconds, solves * 1e-4 * nv ** 2, rtol=1e-12)


def test_documented_coefficients() -> None:
    assert budget.MEMORY_MB_PER_VARS15 == 0.04
    assert budget.MEMORY_BASE_MB == 30.0
    assert budget.SECONDS_PER_VARS2 == 1e-4
    assert budget.SOLVES == SOLVES


def _plant(measured: bool) -> object:
    n, nu = 2, 1
    A = np.array([[0.0, 1.0], [-4.0, -0.4]])
    B1 = np.array([[0.0], [1.0]])
    B2 = np.array([[0.0, 0.0], [1.0, 0.5]])  # nu = 2
    C1 = np.eye(2)
    if measured:
        C2 = np.array([[1.0, 0.0], [0.3, 2.0]])  # square, invertible: the state is measured
    else:
        C2 = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])  # 3 measurements: output feedback
    del n, nu
    return plant_from_arrays(A, B1, B2, C1, C2)


@pytest.mark.parametrize("measured", [True, False])
@pytest.mark.parametrize("method", ["hinf", "lqr", "bmax"])
def test_estimate_takes_the_plant_sizes(measured: bool, method: str) -> None:
    p = _plant(measured)
    c = budget.estimate(p, method)  # type: ignore[arg-type]
    ny = 2 if measured else 3
    of = method != "lqr" and not measured
    if method == "lqr":
        nv = _sym(2)
    elif of:
        nv = 2 * _sym(2) + _full(2, 2) + _full(2, ny) + _full(2, 2) + _full(2, ny)
    else:
        nv = _sym(2) + _full(2, 2)
    assert (c.method, c.n_states, c.output_feedback, c.n_vars) == (method, 2, of, nv)
    np.testing.assert_allclose(c.seconds, SOLVES[method] * 1e-4 * nv ** 2, rtol=1e-12)
    np.testing.assert_allclose(c.memory_mb, 30.0 + 0.04 * nv ** 1.5, rtol=1e-12)
