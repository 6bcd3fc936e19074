"""The solver contract of app.engine.synthesis.lmi.solve (docs/testing.md, mutation tests).

A duck-typed problem records the keyword arguments of every ``solve`` call and answers with a
scripted status, so the documented settings are pinned: Clarabel gets tol_gap_abs, tol_gap_rel
and tol_feas equal to ``tol`` and max_iter 400, SCS eps_abs and eps_rel equal to ``tol`` and
max_iters 100000; an "optimal_inaccurate" Clarabel answer is re-solved with the gap loosened
tenfold at a time up to ``loosest`` (tol_feas capped at 1e-7) and is never a success;
infeasible answers raise InfeasibleError, every other non-optimal status and a solver error
NotConvergedError; cvxpy's UserWarning is suppressed, other warnings are not.
"""

from __future__ import annotations

import warnings
from typing import Any

import cvxpy as cp
import numpy as np
import pytest

from app.engine.core.errors import InfeasibleError, NotConvergedError
from app.engine.synthesis import lmi


class FakeProblem:
    """Answers the i-th solve with statuses[i] (the last one repeated)."""

    def __init__(self, statuses: list[str], raise_error: bool = False, warn: bool = False) -> None:
        self.statuses = statuses
        self.calls: list[dict[str, Any]] = []
        self.status: str | None = None
        self.raise_error = raise_error
        self.warn = warn

    def solve(self, **kwargs: Any) -> None:
        self.calls.append(dict(kwargs))   # a copy: the caller may update its dict afterwards
        if self.warn:
            warnings.warn("Solution may be inaccurate. Try another solver", UserWarning, stacklevel=1)
        if self.raise_error:
            raise cp.error.SolverError("the solver crashed")
        self.status = self.statuses[min(len(self.calls), len(self.statuses)) - 1]


def _clarabel(t: float, feas: float | None = None) -> dict[str, Any]:
    return dict(solver="CLARABEL", tol_gap_abs=t, tol_gap_rel=t, tol_feas=t if feas is None else feas, max_iter=400)


def test_clarabel_settings_and_optimal() -> None:
    prob = FakeProblem(["optimal"])
    assert lmi.solve(prob, "clarabel", "what") == "optimal"  # type: ignore[arg-type]
    assert prob.calls == [_clarabel(1e-8)]
    prob = FakeProblem(["optimal"])
    lmi.solve(prob, "clarabel", "what", tol=3e-10)  # type: ignore[arg-type]
    assert prob.calls == [_clarabel(3e-10)]


def test_scs_settings_and_no_loosening() -> None:
    prob = FakeProblem(["optimal"])
    assert lmi.solve(prob, "scs", "what") == "optimal"  # type: ignore[arg-type]
    assert prob.calls == [dict(solver="SCS", eps_abs=1e-8, eps_rel=1e-8, max_iters=100_000)]
    prob = FakeProblem(["optimal_inaccurate"])
    with pytest.raises(NotConvergedError) as exc:
        lmi.solve(prob, "scs", "what", tol=1e-7)  # type: ignore[arg-type]
    assert exc.value.field == "solver" and "'optimal_inaccurate'" in exc.value.detail
    assert prob.calls == [dict(solver="SCS", eps_abs=1e-7, eps_rel=1e-7, max_iters=100_000)]


def test_optimal_inaccurate_is_loosened_up_to_loosest_and_never_a_success() -> None:
    # default tol 1e-8, loosest 1e-6: three solves; tol_feas stays at most 1e-7
    prob = FakeProblem(["optimal_inaccurate"])
    with pytest.raises(NotConvergedError) as exc:
        lmi.solve(prob, "clarabel", "design")  # type: ignore[arg-type]
    assert exc.value.field == "solver"
    assert exc.value.detail == "design: solver status 'optimal_inaccurate' is not 'optimal'"
    assert len(prob.calls) == 3
    for got, want in zip(prob.calls, [_clarabel(1e-8), _clarabel(1e-7), _clarabel(1e-6, 1e-7)], strict=True):
        assert got.keys() == want.keys()
        for key in want:
            assert got[key] == (want[key] if isinstance(want[key], str) else pytest.approx(want[key], rel=1e-9)), key
    # a looser bound allows more steps; the loop stops at the first "optimal"
    prob = FakeProblem(["optimal_inaccurate", "optimal_inaccurate", "optimal"])
    assert lmi.solve(prob, "clarabel", "design", tol=1e-9, loosest=1e-4) == "optimal"  # type: ignore[arg-type]
    assert [c["tol_gap_rel"] for c in prob.calls] == pytest.approx([1e-9, 1e-8, 1e-7], rel=1e-9)
    prob = FakeProblem(["optimal_inaccurate"])
    with pytest.raises(NotConvergedError):
        lmi.solve(prob, "clarabel", "design", tol=1e-9, loosest=1e-4)  # type: ignore[arg-type]
    assert [c["tol_gap_abs"] for c in prob.calls] == pytest.approx([1e-9, 1e-8, 1e-7, 1e-6, 1e-5, 1e-4], rel=1e-9)
    assert [c["tol_feas"] for c in prob.calls] == pytest.approx([1e-9, 1e-8, 1e-7, 1e-7, 1e-7, 1e-7], rel=1e-9)
    # loosest == tol: no second solve
    prob = FakeProblem(["optimal_inaccurate"])
    with pytest.raises(NotConvergedError):
        lmi.solve(prob, "clarabel", "design", tol=1e-6, loosest=1e-6)  # type: ignore[arg-type]
    assert len(prob.calls) == 1


@pytest.mark.parametrize("status", ["infeasible", "infeasible_inaccurate"])
def test_infeasible_statuses(status: str) -> None:
    prob = FakeProblem([status])
    with pytest.raises(InfeasibleError) as exc:
        lmi.solve(prob, "clarabel", "region")  # type: ignore[arg-type]
    assert exc.value.field == "constraints" and exc.value.detail == "region: the LMIs are infeasible"
    assert len(prob.calls) == 1


@pytest.mark.parametrize("status", ["unbounded", "unbounded_inaccurate", "user_limit", "solver_error"])
def test_other_statuses_are_not_converged(status: str) -> None:
    prob = FakeProblem([status])
    with pytest.raises(NotConvergedError) as exc:
        lmi.solve(prob, "scs", "x")  # type: ignore[arg-type]
    assert exc.value.field == "solver" and f"{status!r}" in exc.value.detail


def test_solver_error_is_not_converged() -> None:
    for solver in ("clarabel", "scs"):
        prob = FakeProblem(["optimal"], raise_error=True)
        with pytest.raises(NotConvergedError) as exc:
            lmi.solve(prob, solver, "back-off")  # type: ignore[arg-type]
        assert exc.value.field == "solver"
        assert exc.value.detail.startswith(f"back-off: the {solver} solver failed") and "crashed" in exc.value.detail
        assert isinstance(exc.value.__cause__, cp.error.SolverError)


def test_cvxpy_user_warning_is_suppressed_and_other_warnings_pass() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")   # any warning that escapes fails the test
        prob = FakeProblem(["optimal_inaccurate", "optimal"], warn=True)
        assert lmi.solve(prob, "clarabel", "w") == "optimal"  # type: ignore[arg-type]
        assert len(prob.calls) == 2

    class Noisy(FakeProblem):
        def solve(self, **kwargs: Any) -> None:
            warnings.warn("overflow in the solver's scaling", RuntimeWarning, stacklevel=1)
            super().solve(**kwargs)

    with pytest.warns(RuntimeWarning, match="overflow"):
        lmi.solve(Noisy(["optimal"]), "clarabel", "w")  # type: ignore[arg-type]
    # the filter is restored afterwards
    with pytest.warns(UserWarning, match="after"):
        warnings.warn("after", UserWarning, stacklevel=1)


def test_a_real_problem_solves_optimal_with_both_solvers() -> None:
    # min trace(C X) over X >= I: the optimum is trace(C) at X = I
    C = np.array([[2.0, 1.0], [1.0, 3.0]])
    for solver in ("clarabel", "scs"):
        X = cp.Variable((2, 2), symmetric=True)
        prob = cp.Problem(cp.Minimize(cp.trace(C @ X)), [X >> np.eye(2)])
        assert lmi.solve(prob, solver, "sdp") == "optimal"
        np.testing.assert_allclose(X.value, np.eye(2), atol=1e-4)
        np.testing.assert_allclose(prob.value, 5.0, rtol=1e-6)


def test_loosening_stops_below_a_loosest_that_is_not_a_power_of_ten() -> None:
    # tol 1e-8, loosest 5e-7: the gap goes 1e-8, 1e-7 and not to 1e-6 (> loosest)
    prob = FakeProblem(["optimal_inaccurate"])
    with pytest.raises(NotConvergedError):
        lmi.solve(prob, "clarabel", "design", loosest=5e-7)  # type: ignore[arg-type]
    assert [c["tol_gap_abs"] for c in prob.calls] == pytest.approx([1e-8, 1e-7], rel=1e-9)
    # loosest 1e-6 given as 0.99999 of it (rounding below): still reached, within the 1e-4 slack
    prob = FakeProblem(["optimal_inaccurate"])
    with pytest.raises(NotConvergedError):
        lmi.solve(prob, "clarabel", "design", loosest=1e-6 * (1 - 1e-5))  # type: ignore[arg-type]
    assert len(prob.calls) == 3
