"""Refusals: not stabilisable/detectable, dimension mismatch, infeasible constraint, unknown role."""

from __future__ import annotations

import numpy as np
import pytest

from app.engine.core.errors import (
    DimensionMismatchError,
    InfeasibleError,
    InvalidParameterError,
    UnknownChannelError,
)
from app.engine.synthesis import (
    NotDetectableError,
    NotStabilisableError,
    UnknownRoleError,
    from_model,
    plant_from_arrays,
    plant_from_dict,
    synthesize,
)
from tests.engine.synthesis.synthesis_cases import published_model


def _two_state(B2: list[list[float]], C2: list[list[float]]):  # type: ignore[no-untyped-def]
    A = np.diag([1.0, -2.0])  # one unstable mode
    return plant_from_arrays(A, [[1.0], [1.0]], B2, [[1.0, 1.0], [0.0, 0.0]], C2,
                             None, [[0.0], [1.0]], None if len(C2) == 2 else [[1.0]])


def test_not_stabilisable_names_the_mode() -> None:
    p = _two_state([[0.0], [1.0]], [[1.0, 0.0], [0.0, 1.0]])
    with pytest.raises(NotStabilisableError, match="1") as e:
        synthesize(p, "hinf")
    assert e.value.field == "plant.B2"


def test_not_detectable() -> None:
    p = _two_state([[1.0], [1.0]], [[0.0, 1.0]])
    with pytest.raises(NotDetectableError) as e:
        synthesize(p, "h2")
    assert e.value.field == "plant.C2"


def test_dimension_mismatch_names_the_matrix() -> None:
    with pytest.raises(DimensionMismatchError) as e:
        plant_from_dict({"A": [[0, 1], [-1, -1]], "B1": [[0], [1]], "B2": [[0], [1], [2]],
                         "C1": [[1, 0]], "C2": [[1, 0]]})
    assert e.value.field == "plant.B2"
    with pytest.raises(DimensionMismatchError) as e:
        plant_from_dict({"A": [[0, 1], [-1, -1]], "B1": [[0], [1]], "B2": [[0], [1]],
                         "C1": [[1, 0]], "C2": [[1, 0]], "D12": [[1, 2]]})
    assert e.value.field == "plant.D12"


def test_infeasible_constraint_is_named() -> None:
    p = from_model(published_model("eq_5_20_identified"))
    # the control may not exceed a thousandth of the cutting force, yet must move every
    # pole to a damping of 0.9: no gain does both
    with pytest.raises(InfeasibleError) as e:
        synthesize(p, "hinf", constraints={"min_damping": 0.9, "max_control_hinf": 1e-3})
    assert e.value.field is not None and e.value.field.startswith("constraints")


def test_unknown_role_and_channel() -> None:
    sys = published_model("eq_5_20_identified")
    with pytest.raises(UnknownRoleError) as e:
        from_model(sys, roles={"actuator": "u"})
    assert e.value.field == "roles.actuator"
    with pytest.raises(UnknownChannelError) as e2:
        from_model(sys, roles={"control": "f"})
    assert e2.value.field == "roles.control"
    with pytest.raises(UnknownRoleError):
        from_model(sys, weights={"effort": 1.0})


def test_bad_method_solver_and_constraints() -> None:
    p = from_model(published_model("eq_5_20_identified"))
    with pytest.raises(InvalidParameterError) as e:
        synthesize(p, "mu")
    assert e.value.field == "method"
    with pytest.raises(InvalidParameterError) as e:
        synthesize(p, "hinf", solver="mosek")
    assert e.value.field == "solver"
    with pytest.raises(InvalidParameterError) as e:
        synthesize(p, "hinf", constraints={"min_damping": 1.5})
    assert e.value.field == "constraints.min_damping"
    with pytest.raises(InvalidParameterError) as e:
        synthesize(p, "lqr", constraints={"min_damping": 0.3})
    assert e.value.field == "constraints.min_damping"
    with pytest.raises(InvalidParameterError) as e:
        synthesize(p, "hinf", constraints={"wiggle": 1})
    assert e.value.field == "constraints.wiggle"


def test_a_design_failing_verification_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    """If the independent norm disagrees with the certificate, no controller is returned."""
    from app.engine.synthesis import VerificationError, design

    p = from_model(published_model("eq_5_20_identified"))
    good = synthesize(p, "hinf")
    real = design.hinf_norm
    monkeypatch.setattr(design, "hinf_norm", lambda L, *a, **k: (2.0 * real(L)[0], 0.0))
    with pytest.raises(VerificationError) as e:
        synthesize(p, "hinf")
    assert e.value.code == "NotVerified" and "exceeds the certified bound" in e.value.detail
    diag = synthesize(p, "hinf", raise_unverified=False)
    assert diag.verified is False and diag.achieved > diag.bound
    assert good.verified


# --------------------------------------------------------------------------------------
# numerically meaningless plants and ill-conditioned verification (were 500s: an overflow
# RuntimeWarning in the scaling, a Lyapunov warning in h2_norm; see
# tests/api/test_no_server_errors.py::test_synthesis_never_answers_5xx)
# --------------------------------------------------------------------------------------

#: The generalised plant the 5xx probe mutates (SGC97 Example 7 as in python-control).
SGC = {"A": [[0, 10, 2], [-1, 1, 0], [0, 2, -5]], "B1": [[1], [0], [1]], "B2": [[0], [1], [0]],
       "C1": [[0, 1, 0], [0, 0, 1], [0, 0, 0]], "D12": [[0], [0], [1]], "C2": [[0, 1, 0]], "D21": [[2]]}


def _sgc(**over: object) -> dict[str, object]:
    return {**SGC, **over}


def _scaled(M: list[list[float]], f: float) -> list[list[float]]:
    return [[x * f for x in row] for row in M]


@pytest.mark.parametrize(("name", "value", "where"), [
    ("B1", [[1e308], [0], [1]], "B1[0][0]"),
    ("C1", [[0, 1, 0], [0, 0, 1], [0, 0, 1e308]], "C1[2][2]"),
    ("D12", [[0], [0], [1e308]], "D12[2][0]"),
    ("A", [[1e308, 10, 2], [-1, 1, 0], [0, 2, -5]], "A[0][0]"),
    ("D21", [[-1e151]], "D21[0][0]"),
])
def test_entries_beyond_1e150_are_refused_naming_the_matrix(name: str, value: object, where: str) -> None:
    with pytest.raises(InvalidParameterError) as e:
        plant_from_dict(_sgc(**{name: value}))
    assert e.value.field == f"plant.{name}" and where in e.value.detail


@pytest.mark.parametrize(("over", "field"), [
    ({"B1": _scaled(SGC["B1"], 1e61)}, "plant.B1"),  # the state scaling would need 1e30.5
    ({"C1": _scaled(SGC["C1"], 1e100)}, "plant.C1"),
    ({"D12": [[0], [0], [1e150]]}, "plant.D12"),  # within the entry limit, not after scaling
    ({"D21": [[1e150]]}, "plant.D21"),
])
def test_a_dynamic_range_the_scaling_cannot_represent_is_refused(over: dict[str, object], field: str) -> None:
    """Refused in the scaling, naming the matrix, and the same with warnings silenced (as
    in production, where an overflow would otherwise be a silent inf)."""
    import warnings

    p = plant_from_dict(_sgc(**over))
    with pytest.raises(InvalidParameterError) as e:
        synthesize(p, "h2")
    assert e.value.field == field
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        with pytest.raises(InvalidParameterError) as e2:
            synthesize(p, "hinf")
    assert e2.value.field == field


def test_large_but_representable_units_give_the_scaled_optimum() -> None:
    """w in units 1e40 times smaller (B1 and D21 x 1e40) is T_zw x 1e40 exactly (z is
    linear in w): the H2 design is verified and its value is the base value x 1e40."""
    base = synthesize(plant_from_dict(SGC), "h2")
    big = synthesize(plant_from_dict(_sgc(B1=_scaled(SGC["B1"], 1e40), D21=[[2e40]])), "h2")
    assert base.verified and big.verified
    np.testing.assert_allclose(base.optimum, 7.748, rtol=1e-3)  # SGC97 Example 7
    np.testing.assert_allclose(big.optimum / 1e40, base.optimum, rtol=1e-3)
    np.testing.assert_allclose(big.achieved / 1e40, base.achieved, rtol=1e-2)


def test_model_weights_beyond_the_limit_name_the_weight() -> None:
    sys = published_model("eq_5_20_identified")
    with pytest.raises(InvalidParameterError) as e:
        from_model(sys, weights={"control": 1e200})
    assert e.value.field == "weights.control"
    with pytest.raises(InvalidParameterError) as e:
        from_model(sys, weights={"performance": {"y_t": 1e200}})
    assert e.value.field == "weights.performance"


def _h2_by_quadrature(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> float:
    """||G||_2^2 = (1/pi) int_0^inf ||C (j w I - A)^-1 B||_F^2 dw, w = tan(t)."""
    import scipy.integrate

    n = A.shape[0]

    def f(t: float) -> float:
        w = np.tan(t)
        G = C @ np.linalg.solve(1j * w * np.eye(n) - A, B)
        return float(np.sum(np.abs(G) ** 2)) * (1.0 + w * w)

    eig = np.abs(np.linalg.eigvals(A))
    pts = sorted({float(np.arctan(x)) for x in eig if 0 < np.arctan(x) < np.pi / 2})
    val, _ = scipy.integrate.quad(f, 0.0, np.pi / 2, points=pts, limit=500, epsabs=0.0, epsrel=1e-10)
    return float(np.sqrt(val / np.pi))


def test_h2_with_a_measurement_scaled_by_2_pow_31_is_verified_by_quadrature() -> None:
    """C2 = [0, 2**31, 0]: the controller maps back through S_y = 2**31, so the closed loop
    spans 1e-7..5e8; the Lyapunov solve on it unbalanced perturbed the problem (and gave
    H2 = 0, 'verified'). Now the achieved H2 norm equals the frequency-domain integral of the
    closed loop assembled here, and is not below the LMI optimum."""
    p = plant_from_dict(_sgc(C2=[[0, 2**31, 0]]))
    r = synthesize(p, "h2")
    assert r.verified and r.structure == "output_feedback"
    c = r.controller
    A, B1, B2, C1, C2, D12, D21 = p.A, p.B1, p.B2, p.C1, p.C2, p.D12, p.D21
    Acl = np.block([[A + B2 @ c.Dk @ C2, B2 @ c.Ck], [c.Bk @ C2, c.Ak]])
    Bcl = np.vstack([B1 + B2 @ c.Dk @ D21, c.Bk @ D21])
    Ccl = np.hstack([C1 + D12 @ c.Dk @ C2, D12 @ c.Ck])
    assert np.allclose(D12 @ c.Dk @ D21, 0.0)
    np.testing.assert_allclose(r.achieved, _h2_by_quadrature(Acl, Bcl, Ccl), rtol=1e-6)
    assert r.optimum * (1 - 1e-3) <= r.achieved <= r.bound * (1 + 1e-6)


def test_h2_norm_of_a_badly_scaled_realisation_matches_the_analytic_value() -> None:
    """Two first-order modes: ||G||_2^2 = sum_ij (c_i b_i)(c_j b_j) / (a_i + a_j); the same
    system in coordinates x = T x' with T spanning 3e9 gives the same norm."""
    from app.engine.synthesis.verify import LoopChannel, h2_norm

    a, b, cc = np.array([1.0, 7.0]), np.array([2.0, -1.0]), np.array([0.5, 3.0])
    g = cc * b
    exact = float(np.sqrt(sum(g[i] * g[j] / (a[i] + a[j]) for i in range(2) for j in range(2))))
    T = np.array([[1.0, 1.0], [0.0, 1.0]]) @ np.diag([1.0, 3e9])
    Ti = np.linalg.inv(T)
    L = LoopChannel(Ti @ np.diag(-a) @ T, Ti @ b[:, None], cc[None, :] @ T, np.zeros((1, 1)))
    assert np.max(np.abs(L.A)) > 1e8
    np.testing.assert_allclose(h2_norm(L), exact, rtol=1e-10)
    # gains far from 1 neither overflow nor underflow
    for f in (1e150, 1e-150):
        Lf = LoopChannel(L.A, f * L.B, f * L.C, L.D)
        np.testing.assert_allclose(h2_norm(Lf), exact * f * f, rtol=1e-10)


def test_an_ill_conditioned_h2_verification_is_refused_not_returned(monkeypatch: pytest.MonkeyPatch) -> None:
    """A Lyapunov equation the solver must perturb is NotConverged in h2_norm, and the h2
    design that depends on it NotVerified (no number that was not verified)."""
    from app.engine.core.errors import NotConvergedError
    from app.engine.synthesis import VerificationError, design
    from app.engine.synthesis.verify import LoopChannel, h2_norm

    marginal = LoopChannel(np.array([[0.0, 1.0], [-1.0, 0.0]]), np.array([[0.0], [1.0]]),
                           np.array([[1.0, 0.0]]), np.zeros((1, 1)))
    with pytest.raises(NotConvergedError) as e:
        h2_norm(marginal)
    assert e.value.field == "controller" and "ill-conditioned" in e.value.detail

    def refuse(L: LoopChannel) -> float:
        raise NotConvergedError("the closed loop's H2 norm cannot be verified: test", field="controller")

    monkeypatch.setattr(design, "h2_norm", refuse)
    with pytest.raises(VerificationError) as v:
        synthesize(plant_from_dict(SGC), "h2")
    assert v.value.code == "NotVerified" and "cannot be verified" in v.value.detail
    # an hinf design is still verified (H2 is only reported there), without an H2 number
    r = synthesize(plant_from_dict(SGC), "hinf")
    assert r.verified and r.metrics["h2"] is None


@pytest.mark.parametrize(("over", "field"), [
    ({"C1": [[1e100, 0.0], [0.0, 0.0]]}, "plant.C1"),  # overflowed the Riccati solver's balancing
    ({"D12": [[0.0], [1e150]]}, "plant.D12"),  # was a NotVerified gain disagreement
])
def test_lqr_refuses_a_dynamic_range_before_the_riccati_equation(over: dict[str, object], field: str) -> None:
    plant = {"A": [[0, 1], [-4, -0.4]], "B1": [[0], [1]], "B2": [[0], [1]], "C1": [[1, 0], [0, 0]],
             "D12": [[0], [1]], "C2": [[1, 0], [0, 1]]}
    assert synthesize(plant_from_dict(plant), "lqr").verified
    with pytest.raises(InvalidParameterError) as e:
        synthesize(plant_from_dict({**plant, **over}), "lqr")
    assert e.value.field == field
