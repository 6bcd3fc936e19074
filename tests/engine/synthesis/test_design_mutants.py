"""Mutation-driven tests of app.engine.synthesis.design: the parts that need no LMI solve
(docs/testing.md): the constraints' validation, the request checks with their fields, the
channel normalisation, the scaled-to-original maps, the back-off values, the D22 fix-up
against the loop it must reproduce, the region values against their definitions.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from app.engine.core.errors import InvalidParameterError, NotConvergedError
from app.engine.synthesis import design as d
from app.engine.synthesis.design import Check, Constraints
from app.engine.synthesis.plant import NotDetectableError, NotStabilisableError, plant_from_arrays
from app.engine.synthesis.verify import LoopChannel

RNG = np.random.default_rng(908)


def test_constraints_from_dict_and_back() -> None:
    c = Constraints.from_dict({"min_damping": 0.3, "min_decay_rate": "2", "max_natural_frequency_rad_s": 10,
                               "max_control_gain": None, "max_control_hinf": 1.5, "max_hinf": 4.0})
    assert c.to_dict() == {"min_damping": 0.3, "min_decay_rate": 2.0, "max_natural_frequency_rad_s": 10.0,
                           "max_control_gain": None, "max_control_hinf": 1.5, "max_hinf": 4.0}
    assert isinstance(c.min_decay_rate, float)
    assert c.region_names() == ["min_damping", "min_decay_rate", "max_natural_frequency_rad_s"]
    assert Constraints.from_dict(None) == Constraints()
    assert Constraints.from_dict({}).region_names() == []
    assert Constraints.from_dict({"max_natural_frequency_rad_s": 3.0}).region_names() == ["max_natural_frequency_rad_s"]
    assert Constraints.from_dict({"min_damping": 0.999}).min_damping == 0.999


@pytest.mark.parametrize("data,field,text", [
    ({"max_gain": 1.0}, "constraints.max_gain", "unknown constraint 'max_gain'; the constraints are ['min_damping'"),
    ({"min_decay_rate": "x"}, "constraints.min_decay_rate", "min_decay_rate must be a number"),
    ({"min_decay_rate": [1.0]}, "constraints.min_decay_rate", "must be a number"),
    ({"max_hinf": 0.0}, "constraints.max_hinf", "max_hinf must be a finite number > 0, got 0.0"),
    ({"max_hinf": -1.0}, "constraints.max_hinf", "> 0"),
    ({"max_hinf": float("inf")}, "constraints.max_hinf", "> 0"),
    ({"max_hinf": float("nan")}, "constraints.max_hinf", "> 0"),
    ({"min_damping": 1.0}, "constraints.min_damping", "min_damping must be below 1"),
    ({"min_damping": 1.5}, "constraints.min_damping", "below 1"),
])
def test_constraint_refusals(data: dict[str, Any], field: str, text: str) -> None:
    with pytest.raises(InvalidParameterError) as exc:
        Constraints.from_dict(data)
    assert exc.value.field == field and text in exc.value.detail


def test_max_values_of_one_or_more_are_allowed_for_other_constraints() -> None:
    assert Constraints.from_dict({"max_control_gain": 1.0}).max_control_gain == 1.0
    assert Constraints.from_dict({"min_decay_rate": 5.0}).min_decay_rate == 5.0


def test_check_to_dict() -> None:
    assert Check("bmax", math.inf, 3.0, True, "n").to_dict() == {"name": "bmax", "bound": None, "achieved": 3.0,
                                                                  "ok": True, "note": "n"}
    assert Check("h2", 2.0, math.nan, False).to_dict() == {"name": "h2", "bound": 2.0, "achieved": None, "ok": False,
                                                            "note": ""}
    assert Check("stability", None, -1.0, True).to_dict()["bound"] is None


def _sf_plant(**kw: Any) -> Any:
    A = np.array([[0.0, 1.0], [-4.0, -0.4]])
    args: dict[str, Any] = dict(B1=[[0.0], [1.0]], B2=[[0.0], [1.0]], C1=[[1.0, 0.0], [0.0, 0.0]], C2=np.eye(2),
                                D12=[[0.0], [1.0]], cutting=(0, 0))
    args.update(kw)
    return plant_from_arrays(kw.pop("A", A), **{k: v for k, v in args.items() if k != "A"})


def test_checked_request_defaults_and_structure() -> None:
    p = _sf_plant()
    cons, of = d._checked_request(p, "hinf", "clarabel", 0.005, None)
    assert cons == Constraints() and of is False
    cons, of = d._checked_request(p, "bmax", "scs", 0.1, {})
    band = 2.0 * float(np.max(np.abs(np.linalg.eigvals(p.A))))
    assert cons.max_control_hinf == 1.0 and cons.max_natural_frequency_rad_s == pytest.approx(band, rel=1e-12)
    # a given gain bound replaces the default effort bound; a given band is kept
    cons, _ = d._checked_request(p, "bmax", "clarabel", 0.005, {"max_control_gain": 3.0,
                                                                "max_natural_frequency_rad_s": 7.0})
    assert cons.max_control_hinf is None and cons.max_natural_frequency_rad_s == 7.0
    cons, _ = d._checked_request(p, "bmax", "clarabel", 0.005, Constraints(max_control_hinf=0.5))
    assert cons.max_control_hinf == 0.5
    q = _sf_plant(C2=[[1.0, 0.0]])
    assert d._checked_request(q, "h2", "clarabel", 0.005, None)[1] is True
    assert d._checked_request(p, "mixed", "clarabel", 0.005, {"max_hinf": 3.0})[0].max_hinf == 3.0


@pytest.mark.parametrize("kw,field,text", [
    (dict(method="mu"), "method", "unknown method 'mu'; choose one of ['hinf', 'h2', 'lqr', 'mixed', 'bmax']"),
    (dict(solver="mosek"), "solver", "unknown solver 'mosek'; choose one of ['clarabel', 'scs']"),
    (dict(backoff=0.0), "backoff", "backoff must be in (0, 0.2)"),
    (dict(backoff=0.2), "backoff", "backoff must be in (0, 0.2)"),
    (dict(backoff=-0.1), "backoff", "(0, 0.2)"),
    (dict(constraints={"max_hinf": 2.0}), "constraints.max_hinf", "max_hinf is the mixed method's constraint"),
    (dict(constraints={"foo": 2.0}), "constraints.foo", "unknown constraint"),
])
def test_checked_request_refusals(kw: dict[str, Any], field: str, text: str) -> None:
    args = dict(method="hinf", solver="clarabel", backoff=0.005, constraints=None)
    args.update(kw)
    with pytest.raises(InvalidParameterError) as exc:
        d._checked_request(_sf_plant(), args["method"], args["solver"], args["backoff"], args["constraints"])
    assert exc.value.field == field and text in exc.value.detail


def test_checked_request_structure_refusals() -> None:
    with pytest.raises(InvalidParameterError) as exc:
        d._checked_request(_sf_plant(cutting=None), "bmax", "clarabel", 0.005, None)
    assert exc.value.field == "plant.cutting" and "bmax needs a cutting channel" in exc.value.detail
    d._checked_request(_sf_plant(cutting=None), "hinf", "clarabel", 0.005, None)
    with pytest.raises(InvalidParameterError) as exc:
        d._checked_request(_sf_plant(C2=[[1.0, 0.0]]), "hinf", "clarabel", 0.005, {"max_control_gain": 1.0})
    assert exc.value.field == "constraints.max_control_gain" and "state feedback only" in exc.value.detail
    d._checked_request(_sf_plant(), "hinf", "clarabel", 0.005, {"max_control_gain": 1.0})
    # a MIMO cutting channel is refused for bmax (a GeneralizedPlant built with a 2-row channel)
    from dataclasses import replace
    p = _sf_plant()
    wide = replace(p, cutting=replace(p.cutting, Cz=np.eye(2), Dzw=np.zeros((2, 1)), Dzu=np.zeros((2, 1))))
    with pytest.raises(InvalidParameterError) as exc:
        d._checked_request(wide, "bmax", "clarabel", 0.005, None)
    assert exc.value.field == "roles.cutting_output" and "single-input single-output" in exc.value.detail
    tall = replace(p, cutting=replace(p.cutting, Bw=np.ones((2, 2)), Dw21=np.zeros((2, 2)), Dzw=np.zeros((1, 2))))
    with pytest.raises(InvalidParameterError):
        d._checked_request(tall, "bmax", "clarabel", 0.005, None)
    d._checked_request(wide, "hinf", "clarabel", 0.005, None)
    # unstable and unreachable / unseen
    with pytest.raises(NotStabilisableError):
        d._checked_request(_sf_plant(A=np.diag([1.0, -1.0]), B2=[[0.0], [1.0]]), "hinf", "clarabel", 0.005, None)
    with pytest.raises(NotDetectableError):
        d._checked_request(_sf_plant(A=np.diag([1.0, -1.0]), B2=[[1.0], [1.0]], C2=[[0.0, 1.0]]), "hinf",
                           "clarabel", 0.005, None)
    # unseen but state measured: not checked for detectability (state feedback)
    d._checked_request(_sf_plant(A=np.diag([1.0, -1.0]), B2=[[1.0], [1.0]]), "hinf", "clarabel", 0.005, None)


def test_normalise_divides_input_and_output_sides() -> None:
    from app.engine.synthesis.plant import Channel
    ch = Channel(np.array([[3.0], [4.0]]), np.array([[0.0]]), np.array([[0.0, 12.0]]), np.array([[10.0]]),
                 np.array([[5.0]]), "c")
    out, f = d._normalise(ch)
    cw = 5.0                       # max(||Bw||, ||Dw21||)
    cz = max(12.0, 5.0, 10.0 / cw)  # max(||Cz||, ||Dzu||, ||Dzw|| / cw)
    assert f == cz * cw and out.name == "c"
    np.testing.assert_allclose(out.Bw, ch.Bw / cw)
    np.testing.assert_allclose(out.Cz, ch.Cz / cz)
    np.testing.assert_allclose(out.Dzw, ch.Dzw / (cz * cw))
    np.testing.assert_allclose(out.Dzu, ch.Dzu / cz)
    # the transfer function is divided by the factor exactly: G_out = G / f
    A = -np.eye(2)
    G = ch.Cz @ np.linalg.solve(2j * np.eye(2) - A, ch.Bw) + ch.Dzw
    Go = out.Cz @ np.linalg.solve(2j * np.eye(2) - A, out.Bw) + out.Dzw
    np.testing.assert_allclose(Go * f, G, rtol=1e-14)
    # the D21 side and the Dzu/Dzw sides dominate when larger
    ch2 = Channel(np.array([[0.1], [0.0]]), np.array([[2.0]]), np.array([[0.0, 0.1]]), np.array([[40.0]]),
                  np.array([[0.5]]), "c")
    o2, f2 = d._normalise(ch2)
    assert f2 == max(0.1, 0.5, 40.0 / 2.0) * 2.0
    np.testing.assert_allclose(o2.Dw21, [[1.0]])
    # a channel with no input coupling: the input side's floor 1e-300 (the output side is the Cz norm)
    z = Channel(np.zeros((2, 1)), np.zeros((1, 1)), np.array([[0.0, 2.0]]), np.zeros((1, 1)), np.zeros((1, 1)), "z")
    out_z, f_z = d._normalise(z)
    assert f_z == 2.0 * 1e-300 and np.all(out_z.Bw == 0.0)


class _Pr:
    def __init__(self, main_f: float, cutting_f: float, omega0: float) -> None:
        self.main_f, self.cutting_f = main_f, cutting_f
        self.S = type("S", (), {"omega0": omega0})()


def test_to_original_and_backoff_values() -> None:
    pr = _Pr(3.0, 0.5, 4.0)
    assert d._to_original(pr, "hinf", 2.0) == 6.0   # type: ignore[arg-type]
    # H2: sqrt of the trace, times main_f, times sqrt(omega0) (time scaling)
    assert d._to_original(pr, "h2", 9.0) == pytest.approx(3.0 * 3.0 * 2.0, rel=1e-15)   # type: ignore[arg-type]
    assert d._to_original(pr, "mixed", 4.0) == pytest.approx(2.0 * 3.0 * 2.0, rel=1e-15)   # type: ignore[arg-type]
    assert d._to_original(pr, "h2", -1e-12) == 0.0   # type: ignore[arg-type]
    # bmax: 1 / (eta cutting_f), infinite for eta <= 0
    assert d._to_original(pr, "bmax", 4.0) == 0.5   # type: ignore[arg-type]
    assert d._to_original(pr, "bmax", 0.0) == math.inf   # type: ignore[arg-type]
    assert d._to_original(pr, "bmax", -1.0) == math.inf   # type: ignore[arg-type]
    with pytest.raises(AssertionError):
        d._to_original(pr, "lqr", 1.0)   # type: ignore[arg-type]
    assert d._backoff_value("hinf", 2.0, 0.1) == pytest.approx(2.2, rel=1e-15)
    assert d._backoff_value("h2", 2.0, 0.1) == pytest.approx(2.0 * 1.21, rel=1e-15)
    assert d._backoff_value("mixed", 2.0, 0.1) == pytest.approx(2.0 * 1.21, rel=1e-15)
    assert d._backoff_value("bmax", -2.0, 0.1) == pytest.approx(-2.0 + 0.2 + 1e-9, rel=1e-15)
    assert d._backoff_value("bmax", 2.0, 0.1) == pytest.approx(2.0 + 0.2 + 1e-9, rel=1e-15)


def test_undo_d22_reproduces_the_loop() -> None:
    # a controller designed for y~ = y - D22 u, turned into one on y: u(s) must be the same
    Ak, Bk, Ck, Dk = -np.eye(2) + 0.2 * RNG.standard_normal((2, 2)), RNG.standard_normal((2, 3)), \
        RNG.standard_normal((2, 2)), 0.3 * RNG.standard_normal((2, 3))
    D22 = 0.2 * RNG.standard_normal((3, 2))
    A2, B2, C2, D2 = d._undo_d22(Ak, Bk, Ck, Dk, D22)
    s = 1.5j
    K = Ck @ np.linalg.solve(s * np.eye(2) - Ak, Bk) + Dk          # u = K y~
    K2 = C2 @ np.linalg.solve(s * np.eye(2) - A2, B2) + D2          # u = K2 y
    # y~ = y - D22 u  =>  u = K (y - D22 u)  =>  u = (I + K D22)^-1 K y
    np.testing.assert_allclose(K2, np.linalg.solve(np.eye(2) + K @ D22, K), rtol=1e-11)
    np.testing.assert_array_equal(d._sym(np.array([[1.0, 2.0], [4.0, 3.0]])), [[1.0, 3.0], [3.0, 3.0]])


def test_region_values() -> None:
    poles = np.array([-1.0 + 2.0j, -1.0 - 2.0j, -3.0 + 0.0j, -0.5 + 0.0j])
    np.testing.assert_allclose(d._region_value(poles, "min_damping"), 1.0 / math.sqrt(5.0), rtol=1e-15)
    assert d._region_value(poles, "min_decay_rate") == 0.5
    np.testing.assert_allclose(d._region_value(poles, "max_natural_frequency_rad_s"), 3.0, rtol=1e-15)
    # a pole at the origin has damping 1 by convention (no division by zero)
    assert d._region_value(np.array([0.0 + 0.0j, -2.0 + 0.0j]), "min_damping") == 1.0


def test_h2_or_nan() -> None:
    L = LoopChannel(np.array([[-2.0]]), np.array([[1.0]]), np.array([[3.0]]), np.zeros((1, 1)))
    h, note = d._h2_or_nan(L)
    np.testing.assert_allclose(h, 3.0 / math.sqrt(4.0), rtol=1e-12)   # |c b| / sqrt(2 |a|)
    assert note == ""
    # a feedthrough: the H2 norm is infinite; the verification's reason is kept
    Lf = LoopChannel(np.array([[-2.0]]), np.array([[1.0]]), np.array([[3.0]]), np.ones((1, 1)))
    try:
        h, note = d._h2_or_nan(Lf)
    except NotConvergedError:   # pragma: no cover - h2_norm returns inf instead
        raise
    assert (math.isnan(h) and note) or h == math.inf


def test_small_values_in_the_maps() -> None:
    # eta = 1 * 0.5 = 0.5 (below 1): b = 2
    assert d._to_original(_Pr(1.0, 0.5, 1.0), "bmax", 1.0) == 2.0   # type: ignore[arg-type]
    # poles slower than 1 rad/s: zeta = 0.3 / 0.5; a pole at the origin alone: damping 1
    np.testing.assert_allclose(d._region_value(np.array([-0.3 + 0.4j, -0.3 - 0.4j]), "min_damping"), 0.6,
                               rtol=1e-15)
    assert d._region_value(np.array([0.0 + 0.0j]), "min_damping") == 1.0


def test_normalise_output_side_small_or_feedthrough_dominated() -> None:
    from app.engine.synthesis.plant import Channel
    # ||Dzu|| dominates the output side
    ch = Channel(np.array([[1.0], [0.0]]), np.zeros((1, 1)), np.array([[0.0, 0.1]]), np.zeros((1, 1)),
                 np.array([[7.0]]), "c")
    out, f = d._normalise(ch)
    assert f == 7.0 and out.Dzu[0, 0] == 1.0
    # every output norm below 1: the factor is that norm, not 1
    ch2 = Channel(np.array([[1.0], [0.0]]), np.zeros((1, 1)), np.array([[0.0, 0.1]]), np.zeros((1, 1)),
                  np.array([[0.05]]), "c")
    out2, f2 = d._normalise(ch2)
    assert f2 == 0.1 and out2.Cz[0, 1] == 1.0
