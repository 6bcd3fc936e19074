"""Mutation-driven tests of app.engine.synthesis.plant (docs/testing.md).

The generalised plant's blocks against their definition (module docstring: z = [W_p y_p;
rho u], the unweighted cutting channel, the effort channel), the default control weight
against the closed-form peak gain of a one-mode model, the PBH tests against modes built
uncontrollable/unobservable, and every refusal with its field.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from app.engine.core.errors import (
    DimensionMismatchError,
    InvalidParameterError,
    NonFiniteError,
    UnknownChannelError,
)
from app.engine.core.statespace import StateSpace
from app.engine.synthesis import plant as P
from app.engine.synthesis.plant import (
    NotDetectableError,
    NotStabilisableError,
    UnknownRoleError,
    check_detectable,
    check_roles,
    check_stabilisable,
    from_model,
    plant_from_arrays,
    plant_from_dict,
)

RNG = np.random.default_rng(577)


def _arrays(n: int = 3, nw: int = 2, nu: int = 1, nz: int = 2, ny: int = 4) -> dict[str, np.ndarray]:
    return {"A": -np.eye(n) + 0.1 * RNG.standard_normal((n, n)), "B1": RNG.standard_normal((n, nw)),
            "B2": RNG.standard_normal((n, nu)), "C1": RNG.standard_normal((nz, n)),
            "C2": RNG.standard_normal((ny, n)), "D11": RNG.standard_normal((nz, nw)),
            "D12": RNG.standard_normal((nz, nu)), "D21": RNG.standard_normal((ny, nw)),
            "D22": RNG.standard_normal((ny, nu))}


# --------------------------------------------------------------------------- plant_from_arrays

def test_blocks_sizes_names_and_cutting_channel() -> None:
    a = _arrays()
    p = plant_from_arrays(**a, cutting=(1, 0))
    assert (p.n, p.nw, p.nu, p.nz, p.ny) == (3, 2, 1, 2, 4)
    for k in P.MATRIX_NAMES:
        np.testing.assert_array_equal(getattr(p, k), a[k])
        assert getattr(p, k).dtype == np.float64
    assert p.w_names == ("w1", "w2") and p.u_names == ("u1",) and p.z_names == ("z1", "z2")
    assert p.y_names == ("y1", "y2", "y3", "y4")
    c = p.cutting
    assert c is not None and c.name == "cutting"
    np.testing.assert_array_equal(c.Bw, a["B1"][:, [1]])
    np.testing.assert_array_equal(c.Dw21, a["D21"][:, [1]])
    np.testing.assert_array_equal(c.Cz, a["C1"][[0], :])
    np.testing.assert_array_equal(c.Dzw, a["D11"][[0]][:, [1]])
    np.testing.assert_array_equal(c.Dzu, a["D12"][[0], :])
    assert c.Dzw.shape == (1, 1) and c.Dzu.shape == (1, 1) and c.Bw.shape == (3, 1)
    assert p.units is None
    # the last valid indices
    q = plant_from_arrays(**a, cutting=(1, 1))
    np.testing.assert_array_equal(q.cutting.Cz, a["C1"][[1], :])
    assert plant_from_arrays(**a).cutting is None


def test_missing_d_blocks_are_zero_and_names_are_kept() -> None:
    a = _arrays()
    p = plant_from_arrays(a["A"], a["B1"], a["B2"], a["C1"], a["C2"], w_names=["f", "g"], u_names=["u"],
                          z_names=["a", "b"], y_names=["p", "q", "r", "s"])
    for k, shape in (("D11", (2, 2)), ("D12", (2, 1)), ("D21", (4, 2)), ("D22", (4, 1))):
        np.testing.assert_array_equal(getattr(p, k), np.zeros(shape))
    assert (p.w_names, p.u_names, p.z_names, p.y_names) == (("f", "g"), ("u",), ("a", "b"), ("p", "q", "r", "s"))
    # a scalar is a 1x1 matrix
    s = plant_from_arrays(-2.0, 1.0, 1.0, 1.0, 1.0)
    assert s.A.shape == (1, 1) and s.A[0, 0] == -2.0


@pytest.mark.parametrize("kind,n", [("w", 1), ("u", 2), ("z", 3), ("y", 1)])
def test_wrong_number_of_names(kind: str, n: int) -> None:
    a = _arrays()
    with pytest.raises(DimensionMismatchError) as exc:
        plant_from_arrays(**a, **{f"{kind}_names": [f"x{i}" for i in range(n)]})
    assert exc.value.field == f"plant.{kind}"
    assert f"{n} {kind} names for" in exc.value.detail


@pytest.mark.parametrize("name,value,field,text", [
    ("A", np.zeros((2, 3)), "plant.A", "A must be square and non-empty, got 2x3"),
    ("A", np.zeros((0, 0)), "plant.A", "A must be square and non-empty, got 0x0"),
    ("B1", np.zeros((2, 2)), "plant.B1", "B1 has 2 rows but A is 3x3"),
    ("B2", np.zeros((4, 1)), "plant.B2", "B2 has 4 rows but A is 3x3"),
    ("C1", np.zeros((2, 2)), "plant.C1", "C1 has 2 columns but A is 3x3"),
    ("C2", np.zeros((4, 4)), "plant.C2", "C2 has 4 columns but A is 3x3"),
    ("B1", np.zeros((3, 0)), "plant.B1", "B1 must not be empty"),
    ("B2", np.zeros((3, 0)), "plant.B2", "B2 must not be empty"),
    ("C1", np.zeros((0, 3)), "plant.C1", "C1 must not be empty"),
    ("C2", np.zeros((0, 3)), "plant.C2", "C2 must not be empty"),
    ("D11", np.zeros((2, 3)), "plant.D11", "D11 is 2x3 but the other blocks make it 2x2"),
    ("D12", np.zeros((1, 1)), "plant.D12", "D12 is 1x1 but the other blocks make it 2x1"),
    ("D21", np.zeros((4, 1)), "plant.D21", "D21 is 4x1 but the other blocks make it 4x2"),
    ("D22", np.zeros((4, 2)), "plant.D22", "D22 is 4x2 but the other blocks make it 4x1"),
    ("A", [[1.0, "x"], [0.0, 1.0]], "plant.A", "A must be a matrix of numbers"),
    ("B1", np.zeros((3, 2, 1)), "plant.B1", "B1 must be a list of rows (2-D), got 3-D"),
    ("B1", [1.0, 2.0, 3.0], "plant.B1", "B1 must be a list of rows (2-D), got 1-D"),
])
def test_blocks_that_do_not_fit(name: str, value: Any, field: str, text: str) -> None:
    a: dict[str, Any] = _arrays()
    a[name] = value
    with pytest.raises(DimensionMismatchError) as exc:
        plant_from_arrays(**a)
    assert exc.value.field == field
    assert text in exc.value.detail


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_entries(bad: float) -> None:
    a = _arrays()
    a["D21"][2, 1] = bad
    with pytest.raises(NonFiniteError) as exc:
        plant_from_arrays(**a)
    assert exc.value.field == "plant.D21" and "D21 has NaN or infinite entries" in exc.value.detail


def test_entries_beyond_max_entry_are_refused_by_position() -> None:
    a = _arrays()
    a["C1"][1, 2] = -2e150
    with pytest.raises(InvalidParameterError) as exc:
        plant_from_arrays(**a)
    assert exc.value.field == "plant.C1"
    assert "C1[1][2] = -2e+150" in exc.value.detail and "1e+150" in exc.value.detail
    a["C1"][1, 2] = 1e150  # the bound itself is allowed
    assert plant_from_arrays(**a).C1[1, 2] == 1e150
    a["C1"][1, 2] = -1e150
    assert plant_from_arrays(**a).C1[1, 2] == -1e150


@pytest.mark.parametrize("cut", [(-1, 0), (2, 0), (0, -1), (0, 2)])
def test_cutting_channel_out_of_range(cut: tuple[int, int]) -> None:
    with pytest.raises(InvalidParameterError) as exc:
        plant_from_arrays(**_arrays(), cutting=cut)
    assert exc.value.field == "roles.cutting_output"
    assert f"(w {cut[0]}, z {cut[1]}) is out of range" in exc.value.detail


# --------------------------------------------------------------------------- the plant's methods

def test_state_measured() -> None:
    a = _arrays(n=2, ny=2)
    a["D21"][:] = 0.0
    a["D22"][:] = 0.0
    a["C2"] = np.array([[1.0, 2.0], [0.0, 3.0]])
    assert plant_from_arrays(**a).state_measured()
    for k in ("D21", "D22"):
        b = dict(a)
        b[k] = a[k].copy()
        b[k][1, 0] = 1e-300
        assert not plant_from_arrays(**b).state_measured()
    b = dict(a)
    b["C2"] = np.array([[1.0, 1.0], [1.0, 1.0 + 1e-12]])  # condition about 4e12
    assert not plant_from_arrays(**b).state_measured()
    b["C2"] = np.array([[1.0, 1.0], [1.0, 1.0 + 1e-8]])  # condition about 4e8
    assert plant_from_arrays(**b).state_measured()
    c = _arrays(n=2, ny=3)
    c["D21"][:] = 0.0
    c["D22"][:] = 0.0
    assert not plant_from_arrays(**c).state_measured()


def test_main_and_effort_channels_and_to_dict() -> None:
    a = _arrays(nu=2)
    p = plant_from_arrays(**a, w_names=["f", "g"])
    m = p.main_channel()
    for x, y in ((m.Bw, a["B1"]), (m.Dw21, a["D21"]), (m.Cz, a["C1"]), (m.Dzw, a["D11"]), (m.Dzu, a["D12"])):
        np.testing.assert_array_equal(x, y)
    assert m.name == "z"
    e = p.effort_channel()
    np.testing.assert_array_equal(e.Bw, a["B1"])
    np.testing.assert_array_equal(e.Dw21, a["D21"])
    np.testing.assert_array_equal(e.Cz, np.zeros((2, 3)))
    np.testing.assert_array_equal(e.Dzw, np.zeros((2, 2)))
    np.testing.assert_array_equal(e.Dzu, np.eye(2))
    assert e.name == "u"
    d = p.to_dict()
    assert set(d) == set(P.MATRIX_NAMES) | {"w", "u", "z", "y"}
    for k in P.MATRIX_NAMES:
        assert d[k] == a[k].tolist()
    assert d["w"] == ["f", "g"] and d["u"] == ["u1", "u2"] and d["z"] == ["z1", "z2"] and d["y"] == ["y1", "y2", "y3",
                                                                                                      "y4"]
    # round trip through the JSON body
    q = plant_from_dict(d)
    for k in P.MATRIX_NAMES:
        np.testing.assert_array_equal(getattr(q, k), a[k])
    assert q.w_names == ("f", "g")


# --------------------------------------------------------------------------- plant_from_dict

def test_plant_from_dict_with_cutting_and_names() -> None:
    a = _arrays()
    body: dict[str, Any] = {k: v.tolist() for k, v in a.items()}
    body.update(w=["f", "g"], u=["u"], z=["a", "b"], y=["p", "q", "r", "s"], cutting={"w": 1, "z": 1})
    p = plant_from_dict(body)
    assert p.w_names == ("f", "g") and p.y_names == ("p", "q", "r", "s") and p.u_names == ("u",)
    assert p.z_names == ("a", "b")
    np.testing.assert_array_equal(p.cutting.Bw, a["B1"][:, [1]])
    np.testing.assert_array_equal(p.cutting.Cz, a["C1"][[1], :])
    np.testing.assert_array_equal(p.D22, a["D22"])
    # the indices default to 0
    body["cutting"] = {}
    q = plant_from_dict(body)
    np.testing.assert_array_equal(q.cutting.Bw, a["B1"][:, [0]])
    np.testing.assert_array_equal(q.cutting.Cz, a["C1"][[0], :])
    body["cutting"] = {"z": 1}
    np.testing.assert_array_equal(plant_from_dict(body).cutting.Cz, a["C1"][[1], :])
    body["cutting"] = {"w": 1}
    np.testing.assert_array_equal(plant_from_dict(body).cutting.Bw, a["B1"][:, [1]])
    # without D blocks: zeros
    r = plant_from_dict({k: body[k] for k in ("A", "B1", "B2", "C1", "C2")})
    assert np.all(r.D11 == 0) and r.cutting is None and r.w_names == ("w1", "w2")


@pytest.mark.parametrize("cut", [[1, 0], "w", {"w": "x"}, {"w": None}])
def test_plant_from_dict_bad_cutting(cut: Any) -> None:
    body: dict[str, Any] = {k: v.tolist() for k, v in _arrays().items()}
    body["cutting"] = cut
    with pytest.raises(InvalidParameterError) as exc:
        plant_from_dict(body)
    assert exc.value.field == "plant.cutting"
    assert 'cutting must be {"w": index, "z": index}' in exc.value.detail


def test_plant_from_dict_refusals() -> None:
    body: dict[str, Any] = {k: v.tolist() for k, v in _arrays().items()}
    with pytest.raises(DimensionMismatchError) as exc:
        plant_from_dict([body])  # type: ignore[arg-type]
    assert exc.value.field == "plant" and "plant must be an object of matrices" in exc.value.detail
    with pytest.raises(UnknownRoleError) as exc2:
        plant_from_dict({**body, "E": [[1.0]]})
    assert exc2.value.field == "plant.E" and "unknown plant key 'E'" in exc2.value.detail
    assert "'cutting'" in exc2.value.detail and "'y'" in exc2.value.detail
    for key in ("A", "B1", "B2", "C1", "C2"):
        with pytest.raises(DimensionMismatchError) as exc3:
            plant_from_dict({k: v for k, v in body.items() if k != key})
        assert exc3.value.field == f"plant.{key}" and f"the plant needs {key}" in exc3.value.detail
    assert plant_from_dict({**body, "w": ["a", "b"], "u": ["c"], "z": ["d", "e"], "y": list("fghi")}).n == 3


# --------------------------------------------------------------------------- from_model

def _two_mass(units: dict[str, str] | None = None, D: Any = None) -> StateSpace:
    A = np.array([[0, 0, 1, 0], [0, 0, 0, 1], [-2e4, 1e4, -2, 1], [1e4, -1e4, 1, -1]], dtype=float)
    B = np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    return StateSpace.from_arrays(A, B, np.eye(4), D, ["u", "w"], ["y_a", "y_t", "dy_a", "dy_t"], units)


def _peak_gain(sys: StateSpace, out: int, inp: int) -> float:
    """The largest |G| at the pole magnitudes, |Im|, and 0 (the documented estimate's points)."""
    lam = np.linalg.eigvals(sys.A)
    ws = np.unique(np.concatenate([np.abs(lam), np.abs(lam.imag), [0.0]]))
    return max(abs((sys.C[[out]] @ np.linalg.solve(1j * w * np.eye(4) - sys.A, sys.B[:, [inp]]))[0, 0])
               for w in ws)


def test_from_model_defaults() -> None:
    sys_ = _two_mass({"length": "mm"})
    p = from_model(sys_)
    rho = 0.1 * _peak_gain(sys_, 1, 0)
    np.testing.assert_array_equal(p.A, sys_.A)
    np.testing.assert_array_equal(p.B1, sys_.B[:, [1]])
    np.testing.assert_array_equal(p.B2, sys_.B[:, [0]])
    np.testing.assert_allclose(p.C1, np.vstack([sys_.C[[1]], np.zeros((1, 4))]), rtol=0, atol=0)
    np.testing.assert_allclose(p.D12, [[0.0], [rho]], rtol=1e-12)
    np.testing.assert_array_equal(p.D11, np.zeros((2, 1)))
    np.testing.assert_array_equal(p.C2, sys_.C)
    np.testing.assert_array_equal(p.D21, np.zeros((4, 1)))
    np.testing.assert_array_equal(p.D22, np.zeros((4, 1)))
    assert p.w_names == ("w",) and p.u_names == ("u",) and p.y_names == ("y_a", "y_t", "dy_a", "dy_t")
    assert p.z_names == ("y_t", f"{rho:.4g}*u")
    assert p.units == {"length": "mm", "force": "N", "time": "s"}
    c = p.cutting
    assert c is not None and c.name == "cutting"
    np.testing.assert_array_equal(c.Bw, sys_.B[:, [1]])
    np.testing.assert_array_equal(c.Cz, sys_.C[[1]])
    np.testing.assert_array_equal(c.Dzw, [[0.0]])
    np.testing.assert_array_equal(c.Dzu, [[0.0]])
    np.testing.assert_array_equal(c.Dw21, np.zeros((4, 1)))
    assert p.state_measured()


def test_from_model_roles_and_weights() -> None:
    D = np.zeros((4, 2))
    D[1, 1] = 0.5   # y_t feeds through w
    D[1, 0] = 0.25  # and u
    D[0, 1] = 0.125
    sys_ = _two_mass(D=D)
    p = from_model(sys_, roles={"control": "u", "disturbance": ["w"], "performance": ["y_t", "y_a"],
                                "measured": ["dy_a", "y_a"], "cutting_output": "y_a", "cutting_input": "w"},
                   weights={"performance": {"y_t": 2.0}, "control": 0.3})
    np.testing.assert_allclose(p.C1, np.vstack([2.0 * sys_.C[[1]], sys_.C[[0]], np.zeros((1, 4))]), rtol=0)
    np.testing.assert_allclose(p.D11, [[1.0], [0.125], [0.0]], rtol=0)
    np.testing.assert_allclose(p.D12, [[0.5], [0.0], [0.3]], rtol=0)
    np.testing.assert_array_equal(p.C2, sys_.C[[2, 0]])
    np.testing.assert_array_equal(p.D21, [[0.0], [0.125]])
    np.testing.assert_array_equal(p.D22, [[0.0], [0.0]])
    assert p.z_names == ("2*y_t", "y_a", "0.3*u") and p.y_names == ("dy_a", "y_a")
    # the cutting channel is unweighted, on y_a
    np.testing.assert_array_equal(p.cutting.Cz, sys_.C[[0]])
    np.testing.assert_array_equal(p.cutting.Dzw, [[0.125]])
    np.testing.assert_array_equal(p.cutting.Dzu, [[0.0]])
    np.testing.assert_array_equal(p.cutting.Dw21, [[0.0], [0.125]])
    # one number weights every performance output; the default performance is the weights' keys
    q = from_model(sys_, roles={"performance": ["y_t", "y_a"]}, weights={"performance": 3.0, "control": 1.0})
    np.testing.assert_allclose(q.C1[:2], 3.0 * sys_.C[[1, 0]], rtol=0)
    assert q.z_names == ("3*y_t", "3*y_a", "1*u")
    r = from_model(sys_, weights={"performance": {"y_a": 4.0}, "control": 1.0})
    assert r.z_names == ("4*y_a", "1*u")
    np.testing.assert_array_equal(r.cutting.Cz, sys_.C[[0]])  # the first performance output
    # the default cutting input is the first disturbance
    sys3 = StateSpace.from_arrays(sys_.A, np.hstack([sys_.B, sys_.B[:, [1]] * 2]), sys_.C, None,
                                  ["u", "w", "v"], list(sys_.outputs))
    s3 = from_model(sys3, roles={"disturbance": ["v", "w"]})
    np.testing.assert_array_equal(s3.cutting.Bw, sys3.B[:, [2]])
    s4 = from_model(sys3, roles={"disturbance": ["v", "w"], "cutting_input": "w"})
    np.testing.assert_array_equal(s4.cutting.Bw, sys3.B[:, [1]])
    np.testing.assert_array_equal(s4.B1, sys3.B[:, [2, 1]])


def test_default_control_weight_is_relative_to_the_peak_gain() -> None:
    # one mode, 1/(s^2 + 2 s + 1e4) from u to y, evaluated at |lambda| = 100, |Im lambda| = sqrt(9999) and 0:
    # the largest is at sqrt(9999), 1 / |1 + 2 sqrt(9999) j|
    sys_ = StateSpace.from_arrays([[0.0, 1.0], [-1e4, -2.0]], [[0.0, 0.0], [1.0, 1.0]], [[1.0, 0.0]], None,
                                  ["u", "w"], ["y_t"])
    g = max(1.0 / abs(1e4 - w * w + 2j * w) for w in (100.0, np.sqrt(9999.0), 0.0))
    assert g == 1.0 / abs(1.0 + 2j * np.sqrt(9999.0))
    p = from_model(sys_)
    np.testing.assert_allclose(p.D12[-1, 0], 0.1 * g, rtol=1e-9)
    np.testing.assert_allclose(P._hinf_estimate(sys_.A, sys_.B[:, [0]], sys_.C), g, rtol=1e-9)
    # twice the performance weight: twice the control weight (independent of the units)
    q = from_model(sys_, weights={"performance": 2.0})
    np.testing.assert_allclose(q.D12[-1, 0], 2 * 0.1 * g, rtol=1e-9)
    # a control that does not reach the performance output: the estimate is 0, rho falls back to 0.1
    sys0 = StateSpace.from_arrays([[0.0, 1.0], [-1e4, -2.0]], [[0.0, 0.0], [0.0, 1.0]], [[1.0, 0.0]], None,
                                  ["u", "w"], ["y_t"])
    np.testing.assert_allclose(from_model(sys0).D12[-1, 0], 0.1, rtol=0)


def test_hinf_estimate_points_and_fallback() -> None:
    # first order 3/(s + 2): the largest of |G| at 0 (1.5) and at |lambda| = 2 (1.5/sqrt 2)
    np.testing.assert_allclose(P._hinf_estimate(np.array([[-2.0]]), np.array([[3.0]]), np.array([[1.0]])), 1.5,
                               rtol=1e-12)
    # two channels: the largest singular value
    Bm, Cm = np.array([[1.0, 1.0]]), np.array([[1.0], [2.0]])
    want = np.linalg.norm(Cm @ Bm / 2.0, 2)
    np.testing.assert_allclose(P._hinf_estimate(np.array([[-2.0]]), Bm, Cm), want, rtol=1e-12)
    # every evaluation point is a pole (A = 0): ||C|| ||B|| / max(|lambda|, 1)
    np.testing.assert_allclose(P._hinf_estimate(np.zeros((2, 2)), np.array([[3.0], [4.0]]), np.array([[1.0, 0.0]])),
                               5.0, rtol=1e-12)
    # a pole at 0 skipped, the other points kept: 1/(s (s + 4)) has |G(4j)| = 1/(4 * 4 sqrt 2)
    A = np.array([[0.0, 1.0], [0.0, -4.0]])
    np.testing.assert_allclose(P._hinf_estimate(A, np.array([[0.0], [1.0]]), np.array([[1.0, 0.0]])),
                               1.0 / (16.0 * np.sqrt(2.0)), rtol=1e-9)
    # pure imaginary poles +-5j of 1/(s^2 + 25) and a real pole: the point 5 is skipped (singular)
    A2 = np.array([[0.0, 1.0, 0.0], [-25.0, 0.0, 0.0], [0.0, 0.0, -30.0]])
    est = P._hinf_estimate(A2, np.array([[0.0], [1.0], [1.0]]), np.array([[1.0, 0.0, 0.0]]))
    np.testing.assert_allclose(est, max(1 / 25.0, 1 / abs(25 - 900)), rtol=1e-9)
    # the fallback divides by the largest pole magnitude when it is above 1
    np.testing.assert_allclose(P._hinf_estimate(np.array([[0.0, 1.0], [0.0, 0.0]]) * 0, np.ones((2, 1)),
                                                np.ones((1, 2))), 2.0, rtol=1e-12)


def test_from_model_refuses_huge_entries() -> None:
    sys_ = _two_mass()
    big = StateSpace.from_arrays(sys_.A, sys_.B * 1e151, sys_.C, None, list(sys_.inputs), list(sys_.outputs))
    with pytest.raises(InvalidParameterError) as exc:
        from_model(big, weights={"control": 1.0})
    assert exc.value.field == "model" and "the model's B" in exc.value.detail
    with pytest.raises(InvalidParameterError) as exc:
        from_model(sys_, weights={"performance": 1e151, "control": 1.0})
    assert exc.value.field == "weights.performance" and "weighted performance block C1" in exc.value.detail
    D = np.zeros((4, 2))
    D[1, 1] = 1e-5
    with pytest.raises(InvalidParameterError) as exc:
        from_model(_two_mass(D=D), weights={"performance": 1e156, "control": 1.0})
    assert exc.value.field == "weights.performance"
    with pytest.raises(InvalidParameterError) as exc:
        from_model(sys_, weights={"control": 1e151})
    assert exc.value.field == "weights.control" and "the control weight" in exc.value.detail


@pytest.mark.parametrize("roles,weights,err,field,text", [
    ({"actuator": "u"}, {}, UnknownRoleError, "roles.actuator", "unknown role 'actuator'"),
    ({}, {"effort": 1.0}, UnknownRoleError, "weights.effort", "unknown weight 'effort'"),
    ({"control": "f"}, {}, UnknownChannelError, "roles.control", "control input 'f' is not in the model"),
    ({"disturbance": ["x"]}, {}, UnknownChannelError, "roles.disturbance", "disturbance input 'x'"),
    ({"performance": "z"}, {}, UnknownChannelError, "roles.performance", "performance output 'z'"),
    ({"measured": ["y_a", "q"]}, {}, UnknownChannelError, "roles.measured", "measured output 'q'"),
    ({"performance": "u"}, {}, UnknownChannelError, "roles.performance", "performance output 'u'"),
    ({"control": "y_a"}, {}, UnknownChannelError, "roles.control", "control input 'y_a'"),
    ({"control": "w"}, {}, InvalidParameterError, "roles.disturbance", "an input cannot be both control and disturbance"),
    ({"cutting_output": ["y_t"]}, {}, InvalidParameterError, "roles.cutting_output", "cutting_output must be one output name"),
    ({"cutting_input": ["w"]}, {}, InvalidParameterError, "roles.cutting_input", "cutting_input must be one input name"),
    ({"cutting_output": "y_x"}, {}, UnknownChannelError, "roles.cutting_output", "cutting_output output 'y_x'"),
    ({"cutting_input": "u"}, {}, UnknownChannelError, "roles.cutting_input",
     "cutting_input 'u' must be one of the disturbance inputs ['w']"),
    ({"control": []}, {}, InvalidParameterError, "roles.control", "roles.control must be a channel name or a non-empty"),
    ({"measured": ["y_a", 3]}, {}, InvalidParameterError, "roles.measured", "must be a channel name"),
    ({"disturbance": 5}, {}, InvalidParameterError, "roles.disturbance", "must be a channel name"),
    ({}, {"performance": {"y_a": 1.0}}, None, None, None),
    ({}, {"performance": {"y_q": 1.0}}, UnknownChannelError, "roles.performance", "performance output 'y_q'"),
    ({"performance": "y_t"}, {"performance": {"y_a": 1.0}}, UnknownChannelError, "weights.performance",
     "weight for 'y_a', which is not a performance output ['y_t']"),
    ({}, {"performance": 0.0}, InvalidParameterError, "weights.performance", "must be a finite number > 0, got 0.0"),
    ({}, {"performance": -1.0}, InvalidParameterError, "weights.performance", "> 0"),
    ({}, {"performance": float("inf")}, InvalidParameterError, "weights.performance", "> 0"),
    ({}, {"performance": float("nan")}, InvalidParameterError, "weights.performance", "> 0"),
    ({}, {"performance": "x"}, InvalidParameterError, "weights.performance", "weights.performance must be a number"),
    ({}, {"performance": {"y_t": None}}, InvalidParameterError, "weights.performance", "must be a number"),
    ({}, {"control": 0}, InvalidParameterError, "weights.control", "weights.control must be a finite number > 0"),
    ({}, {"control": [1.0]}, InvalidParameterError, "weights.control", "weights.control must be a number"),
])
def test_role_and_weight_refusals(roles: dict[str, Any], weights: dict[str, Any], err: Any, field: str | None,
                                  text: str | None) -> None:
    sys_ = _two_mass()
    if err is None:
        from_model(sys_, roles, weights)
        check_roles(sys_.inputs, sys_.outputs, roles, weights)
        return
    with pytest.raises(err) as exc:
        from_model(sys_, roles, weights)
    assert exc.value.field == field
    assert text in exc.value.detail
    # the names alone give the same refusal (the control weight's value is checked with the model)
    if field == "weights.control":
        check_roles(list(sys_.inputs), list(sys_.outputs), roles, weights)
        return
    with pytest.raises(err) as exc2:
        check_roles(list(sys_.inputs), list(sys_.outputs), roles, weights)
    assert exc2.value.field == field


def test_check_roles_defaults() -> None:
    check_roles(["u", "w"], ["y_t"])
    with pytest.raises(UnknownChannelError) as exc:
        check_roles(["u", "w"], ["y_a"])  # the default performance y_t is missing
    assert exc.value.field == "roles.performance"
    with pytest.raises(UnknownChannelError) as exc:
        check_roles(["u"], ["y_t"])
    assert exc.value.field == "roles.disturbance"
    with pytest.raises(UnknownChannelError) as exc:
        check_roles(["w"], ["y_t"])
    assert exc.value.field == "roles.control"
    check_roles(["a", "b"], ["c"], {"control": "a", "disturbance": "b", "performance": "c"})


def test_from_model_names_all_outputs_measured_by_default() -> None:
    p = from_model(_two_mass(), roles={"measured": ["dy_t"]})
    assert p.y_names == ("dy_t",)
    assert from_model(_two_mass()).y_names == ("y_a", "y_t", "dy_a", "dy_t")


# --------------------------------------------------------------------------- PBH

def test_fmt() -> None:
    assert P._fmt(complex(-1.5, 0.0)) == "-1.5"
    assert P._fmt(complex(0.25, -3.0)) == "0.25±3j"
    assert P._fmt(complex(2.0, 1e-13)) == "2"
    assert P._fmt(complex(2.0, 1e-11)) == "2±1e-11j"
    assert P._fmt(complex(1e3, 1e-10)) == "1000"   # relative to |p| above 1
    assert P._fmt(complex(1e3, 1e-8)) == "1000±1e-08j"


def _pbh_plant(A: np.ndarray, B2: np.ndarray, C2: np.ndarray) -> Any:
    n = A.shape[0]
    return plant_from_arrays(A, np.ones((n, 1)), B2, np.ones((1, n)), C2)


def test_stabilisable_and_detectable() -> None:
    A = np.diag([1.0, -2.0])
    # the unstable mode 1 is reached: fine; the stable one is not: fine
    p = _pbh_plant(A, np.array([[1.0], [0.0]]), np.array([[1.0, 0.0]]))
    check_stabilisable(p)
    check_detectable(p)
    # the unstable mode not reached by the control
    q = _pbh_plant(A, np.array([[0.0], [1.0]]), np.array([[1.0, 0.0]]))
    with pytest.raises(NotStabilisableError) as exc:
        check_stabilisable(q)
    assert exc.value.field == "plant.B2" and exc.value.code == "NotStabilisable"
    assert "the plant is not stabilisable: the mode at 1 (Re >= 0) is not reached by the control input" in \
        exc.value.detail
    check_detectable(q)
    # not seen by the measurements
    r = _pbh_plant(A, np.array([[1.0], [0.0]]), np.array([[0.0, 1.0]]))
    check_stabilisable(r)
    with pytest.raises(NotDetectableError) as exc2:
        check_detectable(r)
    assert exc2.value.field == "plant.C2" and exc2.value.code == "NotDetectable"
    assert "not detectable: the mode at 1 (Re >= 0) is not reached by the measurements" in exc2.value.detail


def test_marginal_modes_count_as_unstable() -> None:
    # a pole at 0 and an undamped pair at +-3j, neither reached
    A = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 3.0], [0.0, -3.0, 0.0]])
    B2 = np.array([[1.0], [0.0], [0.0]])
    with pytest.raises(NotStabilisableError) as exc:
        check_stabilisable(_pbh_plant(A, B2, np.eye(3)))
    assert "0±3j" in exc.value.detail
    with pytest.raises(NotStabilisableError):
        check_stabilisable(_pbh_plant(A, np.array([[0.0], [1.0], [0.0]]), np.eye(3)))
    # slightly stable beyond the tolerance: skipped; within it: checked
    As = np.diag([-1e-6, -1.0])
    check_stabilisable(_pbh_plant(As, np.array([[0.0], [1.0]]), np.eye(2)))
    with pytest.raises(NotStabilisableError):
        check_stabilisable(_pbh_plant(As, np.array([[0.0], [1.0]]), np.eye(2)), tol=1e-5)
    Ab = np.diag([-1e-10, -1.0])
    with pytest.raises(NotStabilisableError):
        check_stabilisable(_pbh_plant(Ab, np.array([[0.0], [1.0]]), np.eye(2)))
    # the tolerance is relative to |p| above 1: -1e-7 at |p| = 1e3 is within 1e-9 |p|
    Ar = np.array([[-1e-7, 1e3], [-1e3, -1e-7]])
    Ar = np.block([[Ar, np.zeros((2, 1))], [np.zeros((1, 2)), -np.ones((1, 1))]])
    with pytest.raises(NotStabilisableError):
        check_stabilisable(_pbh_plant(Ar, np.array([[0.0], [0.0], [1.0]]), np.eye(3)))
    with pytest.raises(NotDetectableError):
        check_detectable(_pbh_plant(Ar, np.ones((3, 1)), np.array([[0.0, 0.0, 1.0]])))


def test_weakly_reached_unstable_mode_is_judged_by_the_relative_rank() -> None:
    A = np.diag([1.0, -2.0])
    # reached with 1e-6 of the scale: rank full (sigma_min 1e-6 > 1e-9 scale)
    check_stabilisable(_pbh_plant(A, np.array([[1e-6], [1.0]]), np.eye(2)))
    # reached with 1e-12: numerically not reached
    with pytest.raises(NotStabilisableError):
        check_stabilisable(_pbh_plant(A, np.array([[1e-12], [1.0]]), np.eye(2)))
    # the scale is the larger of ||A|| and ||B||: a big B2 makes 1e-3 small
    with pytest.raises(NotStabilisableError):
        check_stabilisable(_pbh_plant(A, np.array([[1e-3], [1e7]]), np.eye(2)))
    check_stabilisable(_pbh_plant(A * 1e7, np.array([[1e-1], [1.0]]), np.eye(2)))


def test_complex_unstable_pair_reached_by_a_real_input() -> None:
    A = np.array([[0.1, 5.0], [-5.0, 0.1]])
    check_stabilisable(_pbh_plant(A, np.array([[0.0], [1.0]]), np.array([[1.0, 0.0]])))
    check_detectable(_pbh_plant(A, np.array([[0.0], [1.0]]), np.array([[1.0, 0.0]])))


def test_fmt_threshold_is_relative_above_one_only() -> None:
    assert P._fmt(complex(1.0, 1.5e-12)) == "1±1.5e-12j"
    assert P._fmt(complex(0.5, 0.9e-12)) == "0.5"


def test_pbh_checks_every_pole_whatever_the_order() -> None:
    # the stable pole first in eig's order: the unstable one after it is still checked
    with pytest.raises(NotStabilisableError):
        check_stabilisable(_pbh_plant(np.diag([-2.0, 1.0]), np.array([[1.0], [0.0]]), np.eye(2)))


def test_pbh_tolerance_floor_and_scale() -> None:
    # a pole at -1.5e-9 (|p| < 1): stable beyond tol * max(1, |p|) = 1e-9, not checked
    check_stabilisable(_pbh_plant(np.diag([-1.5e-9, -1.0]), np.array([[0.0], [1.0]]), np.eye(2)))
    # small A and B (norms below 1): the scale is theirs, not 1: sigma_min ~ 1e-11 > 1e-9 * 2e-3
    check_stabilisable(_pbh_plant(np.diag([1e-3, -2e-3]), np.array([[1e-11], [1e-3]]), np.eye(2)))
    # ||A|| = 1e6 dominates: sigma_min ~ 1e-4 < 1e-9 * 1e6 (numerically unreached)
    with pytest.raises(NotStabilisableError):
        check_stabilisable(_pbh_plant(np.diag([1.0, -1e6]), np.array([[1e-4], [1.0]]), np.eye(2)))
    # the spectral norm, not the Frobenius norm (1.73e6 here): sigma_min ~ 1.3e-3 > 1e-9 * 1e6
    A = np.diag([1.0, -1e6, -1e6, -1e6])
    check_stabilisable(_pbh_plant(A, np.array([[1.3e-3], [1.0], [1.0], [1.0]]) * [[1.0], [1e-9], [1e-9], [1e-9]],
                                  np.eye(4)))
    # ||B|| = 1e6 dominates: sigma_min ~ 3e-8 < 1e-9 * 1e6
    with pytest.raises(NotStabilisableError):
        check_stabilisable(_pbh_plant(np.diag([1.0, -2.0]), np.array([[1e-2], [1e6]]), np.eye(2)))


def test_hinf_estimate_is_the_largest_singular_value_and_its_fallback() -> None:
    # G(0) = diag(1, 0.5) (full rank): the spectral norm 1, not the Frobenius norm
    A = -np.diag([1.0, 2.0])
    np.testing.assert_allclose(P._hinf_estimate(A, np.eye(2), np.eye(2)), 1.0, rtol=1e-12)
    # every evaluation point singular (poles at 0 and +-5j; points 0 and 5): ||C||_2 ||B||_2 / 5
    A3 = np.zeros((3, 3))
    A3[:2, :2] = [[0.0, 5.0], [-5.0, 0.0]]
    Bm = np.array([[1.0, 0.0], [0.0, 2.0], [0.0, 0.0]])
    Cm = np.array([[3.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    np.testing.assert_allclose(P._hinf_estimate(A3, Bm, Cm), 3.0 * 2.0 / 5.0, rtol=1e-12)


@pytest.mark.parametrize("name", P.MATRIX_NAMES)
def test_every_block_is_named_in_its_refusal(name: str) -> None:
    a: dict[str, Any] = {k: v.tolist() for k, v in _arrays().items()}
    a[name][0][0] = float("nan")
    with pytest.raises(NonFiniteError) as exc:
        plant_from_arrays(**a)
    assert exc.value.field == f"plant.{name}" and exc.value.detail.startswith(f"{name} has NaN")
    a[name][0][0] = "x"
    with pytest.raises(DimensionMismatchError) as exc2:
        plant_from_arrays(**a)
    assert exc2.value.field == f"plant.{name}" and exc2.value.detail.startswith(f"{name} must be a matrix")


def test_performance_role_must_be_names() -> None:
    with pytest.raises(InvalidParameterError) as exc:
        from_model(_two_mass(), roles={"performance": []})
    assert exc.value.field == "roles.performance" and exc.value.detail.startswith("roles.performance must be")


def test_measured_feedthrough_of_the_control_and_two_controls() -> None:
    D = np.zeros((4, 2))
    D[1, 0] = 0.25   # y_t sees u directly
    p = from_model(_two_mass(D=D), roles={"measured": ["y_t", "y_a"]}, weights={"control": 1.0})
    np.testing.assert_array_equal(p.D22, [[0.25], [0.0]])
    sys_ = _two_mass()
    two = StateSpace.from_arrays(sys_.A, np.hstack([sys_.B[:, [0]], sys_.B[:, [0]] * 0.5, sys_.B[:, [1]]]), sys_.C,
                                 None, ["u1", "u2", "w"], list(sys_.outputs))
    q = from_model(two, roles={"control": ["u1", "u2"]}, weights={"control": 0.3})
    np.testing.assert_array_equal(q.D12, [[0.0, 0.0], [0.3, 0.0], [0.0, 0.3]])
    assert q.z_names == ("y_t", "0.3*u1", "0.3*u2") and q.C1.shape == (3, 4)
