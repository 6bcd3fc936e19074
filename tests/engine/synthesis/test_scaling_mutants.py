"""Mutation-driven tests of app.engine.synthesis.scaling (docs/testing.md).

The scaling is three exact changes of variables; the tests check each against its
definition: frequency responses G_s(j nu) = Sy^-1 G(j omega0 nu) Su (channel by channel),
closed-loop poles scaled by omega0 through the controller mapped back, the real modal
form's 2x2 blocks, the balanced couplings and the unit-norm control and measurement
columns/rows, and the refusals for factors beyond SCALE_LIMIT.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from app.engine.core.errors import InvalidParameterError
from app.engine.synthesis import scaling
from app.engine.synthesis.plant import plant_from_arrays
from app.engine.synthesis.scaling import Scaling, choose_scaling, identity_scaling

RNG = np.random.default_rng(1515)
# a lightly damped pair at 50 rad/s and a real pole at -400: omega0 = 400
A3 = np.array([[-0.5, 50.0, 0.0], [-50.0, -0.5, 0.0], [0.0, 0.0, -400.0]])
A3 = np.array([[1.0, 2.0, 0.5], [0.0, 1.0, -1.0], [0.3, 0.0, 1.0]]) @ A3 @ np.linalg.inv(
    np.array([[1.0, 2.0, 0.5], [0.0, 1.0, -1.0], [0.3, 0.0, 1.0]]))


def _plant(A: np.ndarray = A3, **kw: Any) -> Any:
    n = A.shape[0]
    args = dict(B1=RNG.standard_normal((n, 1)), B2=RNG.standard_normal((n, 2)) * [[1e3, 1e-2]],
                C1=RNG.standard_normal((2, n)), C2=RNG.standard_normal((3, n)) * [[1e-3], [1.0], [1e4]],
                D11=RNG.standard_normal((2, 1)), D12=RNG.standard_normal((2, 2)),
                D21=RNG.standard_normal((3, 1)), D22=RNG.standard_normal((3, 2)), cutting=(0, 1))
    args.update(kw)
    return plant_from_arrays(A, **args)


def _G(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, s: complex) -> np.ndarray:
    return C @ np.linalg.solve(s * np.eye(A.shape[0]) - A, B) + D


@pytest.mark.parametrize("kind", ["modal", "balanced"])
def test_scaled_plant_has_the_frequency_responses_of_the_definition(kind: str) -> None:
    if kind == "modal":
        p = _plant()
    else:  # a defective A: Jordan block, so the balanced branch is taken
        p = _plant(np.array([[-3.0, 1e3, 0.0], [0.0, -3.0, 0.0], [0.0, 0.0, -40.0]]))
    S = choose_scaling(p)
    assert S.kind == kind
    sp = S.plant(p)
    Sy_inv = np.linalg.inv(S.Sy)
    for nu_ in (0.05, 0.3, 1.0, 2.5):
        s, so = 1j * nu_, 1j * nu_ * S.omega0
        # w -> z unchanged; u -> z scaled by Su; w -> y by Sy^-1; u -> y by both
        np.testing.assert_allclose(_G(sp.A, sp.B1, sp.C1, sp.D11, s), _G(p.A, p.B1, p.C1, p.D11, so), rtol=1e-9)
        np.testing.assert_allclose(_G(sp.A, sp.B2, sp.C1, sp.D12, s), _G(p.A, p.B2, p.C1, p.D12, so) @ S.Su,
                                   rtol=1e-9)
        np.testing.assert_allclose(_G(sp.A, sp.B1, sp.C2, sp.D21, s), Sy_inv @ _G(p.A, p.B1, p.C2, p.D21, so),
                                   rtol=1e-9)
        np.testing.assert_allclose(_G(sp.A, sp.B2, sp.C2, sp.D22, s),
                                   Sy_inv @ _G(p.A, p.B2, p.C2, p.D22, so) @ S.Su, rtol=1e-9)
        # the cutting channel likewise (w -> its z row, u -> its z row scaled by Su)
        c, cs = p.cutting, sp.cutting
        np.testing.assert_allclose(_G(sp.A, cs.Bw, cs.Cz, cs.Dzw, s), _G(p.A, c.Bw, c.Cz, c.Dzw, so), rtol=1e-9)
        np.testing.assert_allclose(_G(sp.A, sp.B2, cs.Cz, cs.Dzu, s), _G(p.A, p.B2, c.Cz, c.Dzu, so) @ S.Su,
                                   rtol=1e-9)
        np.testing.assert_allclose(cs.Dw21, Sy_inv @ c.Dw21, rtol=1e-12)
    assert (sp.w_names, sp.u_names, sp.z_names, sp.y_names) == (p.w_names, p.u_names, p.z_names, p.y_names)
    assert cs.name == c.name and sp.units == p.units
    # the channel of the plant's own main channel is the scaled plant's
    ch = S.channel(p.main_channel())
    for a, b in ((ch.Bw, sp.B1), (ch.Dw21, sp.D21), (ch.Cz, sp.C1), (ch.Dzw, sp.D11), (ch.Dzu, sp.D12)):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-300)


def test_scaling_normalises_time_modes_controls_and_measurements() -> None:
    p = _plant()
    S = choose_scaling(p)
    lam = np.linalg.eigvals(p.A)
    np.testing.assert_allclose(S.omega0, np.max(np.abs(lam)), rtol=1e-12)
    np.testing.assert_allclose(S.T @ S.Tinv, np.eye(3), atol=1e-12)
    As = S.Tinv @ p.A @ S.T
    # the real modal form: the 50 rad/s pair in a 2x2 block [[s, w], [-w, s]] (first: smaller |lambda|), -400 alone
    np.testing.assert_allclose(As[2, :2], 0.0, atol=1e-9 * 400)
    np.testing.assert_allclose(As[:2, 2], 0.0, atol=1e-9 * 400)
    np.testing.assert_allclose(As[2, 2], -400.0, rtol=1e-10)
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(As[:2, :2]).imag), [-50.0, 50.0], rtol=1e-10)
    np.testing.assert_allclose([As[0, 0], As[1, 1]], [-0.5, -0.5], rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(As[0, 1], -As[1, 0], rtol=1e-8)
    # per mode: the input and output couplings have equal norms
    Bs = S.Tinv @ np.hstack([p.B1, p.B2])
    Cs = np.vstack([p.C1, p.C2]) @ S.T
    for blk in ([0, 1], [2]):
        np.testing.assert_allclose(np.linalg.norm(Bs[blk, :]), np.linalg.norm(Cs[:, blk]), rtol=1e-10)
    # the scaled B2 columns and C2 rows have unit norm
    sp = S.plant(p)
    np.testing.assert_allclose(np.linalg.norm(sp.B2, axis=0), 1.0, rtol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(sp.C2, axis=1), 1.0, rtol=1e-12)
    assert np.count_nonzero(S.Su - np.diag(np.diag(S.Su))) == 0 and np.count_nonzero(S.Sy - np.diag(np.diag(S.Sy))) == 0
    assert S.Su.shape == (2, 2) and S.Sy.shape == (3, 3)
    # scaled poles in the unit disk, the largest on it
    np.testing.assert_allclose(np.max(np.abs(np.linalg.eigvals(sp.A))), 1.0, rtol=1e-12)


def test_balanced_branch_balances_each_state() -> None:
    p = _plant(np.array([[-3.0, 1e3, 0.0], [0.0, -3.0, 0.0], [0.0, 0.0, -40.0]]))
    S = choose_scaling(p)
    assert S.kind == "balanced"
    Bs = S.Tinv @ np.hstack([p.B1, p.B2])
    Cs = np.vstack([p.C1, p.C2]) @ S.T
    for i in range(3):
        np.testing.assert_allclose(np.linalg.norm(Bs[i]), np.linalg.norm(Cs[:, i]), rtol=1e-10)
    assert np.count_nonzero(S.T - np.diag(np.diag(S.T))) == 0


def test_controllers_map_back_exactly() -> None:
    p = _plant(D22=np.zeros((3, 2)))
    S = choose_scaling(p)
    sp = S.plant(p)
    # a dynamic controller in scaled coordinates, mapped back: closed-loop poles scale by omega0
    Ak, Bk, Ck, Dk = -np.eye(2) + 0.3 * RNG.standard_normal((2, 2)), RNG.standard_normal((2, 3)), \
        RNG.standard_normal((2, 2)), 0.1 * RNG.standard_normal((2, 3))

    def cl(pp: Any, ak: np.ndarray, bk: np.ndarray, ck: np.ndarray, dk: np.ndarray) -> np.ndarray:
        return np.block([[pp.A + pp.B2 @ dk @ pp.C2, pp.B2 @ ck], [bk @ pp.C2, ak]])

    lam_s = np.sort_complex(np.linalg.eigvals(cl(sp, Ak, Bk, Ck, Dk)))
    back = S.controller_back(Ak, Bk, Ck, Dk)
    lam = np.sort_complex(np.linalg.eigvals(cl(p, *back)))
    np.testing.assert_allclose(lam, S.omega0 * lam_s, rtol=1e-9)
    np.testing.assert_allclose(back[0], S.omega0 * Ak, rtol=1e-15)
    # and the transfer function y -> u: K(s) = Su K_s(s / omega0) Sy^-1
    s = 3.0j
    Ks = _G(Ak, Bk, Ck, Dk, s / S.omega0)
    np.testing.assert_allclose(_G(*back, s), S.Su @ Ks @ np.linalg.inv(S.Sy), rtol=1e-10)
    # a state gain: u_s = Ks x_s  ->  u = K x, A + B2 K similar to omega0 (A_s + B2_s Ks)
    Kst = RNG.standard_normal((2, 3))
    K = S.state_gain_back(Kst)
    np.testing.assert_allclose(K @ S.T, S.Su @ Kst, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(p.A + p.B2 @ K)),
                               np.sort_complex(S.omega0 * np.linalg.eigvals(sp.A + sp.B2 @ Kst)), rtol=1e-9)


def test_identity_scaling_changes_nothing() -> None:
    p = _plant()
    S = identity_scaling(p)
    assert S.kind == "none" and S.omega0 == 1.0
    for M, n in ((S.T, 3), (S.Tinv, 3), (S.Su, 2), (S.Sy, 3)):
        np.testing.assert_array_equal(M, np.eye(n))
    sp = S.plant(p)
    for k in ("A", "B1", "B2", "C1", "C2", "D11", "D12", "D21", "D22"):
        np.testing.assert_array_equal(getattr(sp, k), getattr(p, k))


@pytest.mark.parametrize("A,omega0", [
    (np.array([[0.0, 5.0], [0.0, 0.0]]), 5.0),       # nilpotent: all poles at 0, the 1-norm instead
    (np.zeros((2, 2)), 1.0),                         # at least 1
    (np.array([[0.0, 0.2], [0.0, 0.0]]), 1.0),
    (np.array([[-1e-13, 0.0], [0.0, -2e-13]]), 1.0),   # poles below 1e-12 of the norm... norm also tiny: 1
])
def test_time_scale_of_a_plant_without_pole_magnitude(A: np.ndarray, omega0: float) -> None:
    p = plant_from_arrays(A, [[1.0], [1.0]], [[0.0], [1.0]], [[1.0, 0.0]], [[1.0, 1.0]])
    assert choose_scaling(p).omega0 == omega0


def test_time_scale_just_above_the_floor() -> None:
    # |lambda| = 1e-11 > 1e-12 max(1, ||A||_1): the pole magnitude is used
    A = np.diag([-1e-11, -5e-12])
    p = plant_from_arrays(A, [[1.0], [1.0]], [[0.0], [1.0]], [[1.0, 0.0]], [[1.0, 1.0]])
    np.testing.assert_allclose(choose_scaling(p).omega0, 1e-11, rtol=1e-12)


def test_blocks_of_a_real_modal_matrix() -> None:
    Am = np.array([[-1.0, 2.0, 0.0, 0.0], [-2.0, -1.0, 0.0, 0.0], [0.0, 0.0, -3.0, 0.0], [0.0, 0.0, 0.0, -4.0]])
    assert scaling._blocks(Am) == [[0, 1], [2], [3]]
    Am2 = np.array([[-3.0, 0.0, 0.0], [0.0, -1.0, 2.0], [0.0, -2.0, -1.0]])
    assert scaling._blocks(Am2) == [[0], [1, 2]]
    # an off-diagonal entry below 1e-9 of max(1, |a_ii|) is not a block
    Am3 = np.array([[-1e3, 5e-7], [0.0, -2.0]])
    assert scaling._blocks(Am3) == [[0], [1]]
    Am4 = np.array([[-1e3, 2e-6], [-2e-6, -1e3]])
    assert scaling._blocks(Am4) == [[0, 1]]
    Am5 = np.array([[-0.5, 5e-10], [0.0, -0.5]])
    assert scaling._blocks(Am5) == [[0], [1]]
    Am6 = np.array([[-0.5, 2e-9], [-2e-9, -0.5]])
    assert scaling._blocks(Am6) == [[0, 1]]
    assert scaling._blocks(np.array([[-1.0]])) == [[0]]


def test_real_modal_form() -> None:
    T = scaling._real_modal(A3)
    assert T is not None and T.shape == (3, 3)
    Am = np.linalg.solve(T, A3 @ T)
    np.testing.assert_allclose(Am[2, 2], -400.0, rtol=1e-10)
    np.testing.assert_allclose(np.abs(Am[0, 1]), 50.0, rtol=1e-10)
    np.testing.assert_allclose(Am[0, 1], -Am[1, 0], rtol=1e-10)
    # the real eigenvector column has unit norm; each pair's columns are Re v, Im v of a unit v
    np.testing.assert_allclose(np.linalg.norm(T[:, 2]), 1.0, rtol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(T[:, 0]) ** 2 + np.linalg.norm(T[:, 1]) ** 2, 1.0, rtol=1e-12)
    # a defective matrix has no modal form
    assert scaling._real_modal(np.array([[-1.0, 1.0], [0.0, -1.0]])) is None
    # two real poles, and two pairs, in order of |lambda|
    A = np.diag([-5.0, -1.0])
    T2 = scaling._real_modal(A)
    assert T2 is not None
    np.testing.assert_allclose(np.abs(T2), [[0.0, 1.0], [1.0, 0.0]], atol=1e-15)
    Ap = np.zeros((4, 4))
    Ap[:2, :2] = [[-1.0, 30.0], [-30.0, -1.0]]
    Ap[2:, 2:] = [[-2.0, 3.0], [-3.0, -2.0]]
    T4 = scaling._real_modal(Ap)
    assert T4 is not None
    Am4 = np.linalg.solve(T4, Ap @ T4)
    np.testing.assert_allclose(np.abs(np.linalg.eigvals(Am4[:2, :2])), np.hypot(2.0, 3.0), rtol=1e-10)
    np.testing.assert_allclose(Am4[:2, 2:], 0.0, atol=1e-12)
    np.testing.assert_allclose(Am4[2:, :2], 0.0, atol=1e-12)


def test_real_modal_form_refuses_near_defective() -> None:
    # eigenvector condition about 1 / 1e-8 > MODAL_COND_LIMIT = 1e6
    A = np.array([[-1.0, 1.0], [0.0, -1.0 - 1e-8]])
    assert scaling._real_modal(A) is None
    # well below the limit: kept
    assert scaling._real_modal(np.array([[-1.0, 1.0], [0.0, -1.1]])) is not None


def _small(B2: Any = None, C2: Any = None, D12: Any = None, B1: Any = None, C1: Any = None) -> Any:
    A = np.array([[-1.0, 10.0], [-10.0, -1.0]])
    return plant_from_arrays(A, B1 if B1 is not None else [[1.0], [0.0]], B2 if B2 is not None else [[0.0], [1.0]],
                             C1 if C1 is not None else [[1.0, 0.0]], C2 if C2 is not None else [[1.0, 1.0]],
                             D12=D12)


@pytest.mark.parametrize("kw,field,what", [
    (dict(B2=[[0.0], [1e-40]]), "plant.B2", "control scaling"),
    (dict(B2=[[0.0], [1e-40]], D12=[[3.0]]), "plant.D12", "control scaling"),
    (dict(C2=[[1e-40, 0.0]]), "plant.C2", "measurement scaling"),
    (dict(B1=[[1e70], [0.0]], C1=[[1e-70, 0.0]]), "plant.B1", "state scaling"),
])
def test_factors_beyond_the_limit_are_refused(kw: dict[str, Any], field: str, what: str) -> None:
    with pytest.raises(InvalidParameterError) as exc:
        choose_scaling(_small(**kw))
    assert exc.value.field == field
    assert what in exc.value.detail and field.split(".")[1] in exc.value.detail


def test_factors_within_the_limit_are_accepted() -> None:
    p = _small(B2=[[0.0], [1e-25]], C2=[[1e-25, 0.0]])
    S = choose_scaling(p)
    sp = S.plant(p)
    np.testing.assert_allclose(np.linalg.norm(sp.B2), 1.0, rtol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(sp.C2), 1.0, rtol=1e-12)


def test_unrepresentable_scaled_blocks_name_the_matrix() -> None:
    p = _small()
    big = Scaling(1.0, np.eye(2), 1e200 * np.eye(2), np.eye(1), np.eye(1), "test")
    with pytest.raises(InvalidParameterError) as exc:
        big.channel(p.main_channel())
    assert exc.value.field == "plant.B1" and "B1 cannot be represented" in exc.value.detail
    with pytest.raises(InvalidParameterError) as exc:
        big.plant(p)
    assert exc.value.field == "plant.A"
    tiny_t = Scaling(1.0, 1e200 * np.eye(2), np.eye(2), np.eye(1), np.eye(1), "test")
    with pytest.raises(InvalidParameterError) as exc:
        tiny_t.channel(p.main_channel())
    assert exc.value.field == "plant.C1"
    su = Scaling(1.0, np.eye(2), np.eye(2), 1e200 * np.eye(1), np.eye(1), "test")
    with pytest.raises(InvalidParameterError) as exc:
        su.channel(_small(D12=[[1.0]]).main_channel())
    assert exc.value.field == "plant.D12"
    sy = Scaling(1.0, np.eye(2), np.eye(2), np.eye(1), 1e-200 * np.eye(1), "test")
    p2 = plant_from_arrays(p.A, p.B1, p.B2, p.C1, p.C2, D21=[[1.0]])
    with pytest.raises(InvalidParameterError) as exc:
        sy.channel(p2.main_channel())
    assert exc.value.field == "plant.D21"
    # exactly at MAX_ENTRY is representable
    edge = Scaling(1.0, np.eye(2), 1e150 * np.eye(2), np.eye(1), np.eye(1), "test")
    assert edge.channel(p.main_channel()).Bw[0, 0] == 1e150


def test_largest_names_the_matrix_with_the_largest_entry() -> None:
    p = plant_from_arrays([[-1.0]], [[2.0]], [[-7.0]], [[3.0]], [[1.0]], D12=[[5.0]])
    assert scaling._largest(p, ("B1", "B2", "C1")) == "B2"
    assert scaling._largest(p, ("B1", "D12")) == "D12"
    assert scaling._largest(p, ("B1", "C1")) == "C1"


def test_inverse_state_scaling_beyond_the_limit_names_the_largest_matrix() -> None:
    # tiny input couplings, huge output couplings on a lightly damped pair: d = sqrt(nb / nc) ~ 1e-70,
    # T (not diagonal: the pair's real modal columns) is tiny and passes, T^-1 ~ 1e70 does not
    A = np.array([[-1.0, 10.0], [-10.0, -1.0]])
    p = plant_from_arrays(A, [[1e-70], [0.0]], [[0.0], [1e-70]], [[1e70, 3e69]], [[2e69, 1e69]])
    with pytest.raises(InvalidParameterError) as exc:
        choose_scaling(p)
    assert exc.value.field == "plant.C1" and "the state scaling" in exc.value.detail


def test_overflowing_coupling_ratio_is_refused_without_warnings() -> None:
    # nb / nc overflows float64 (1e150 / 1e-160): the factors are inf/nan, refused by name (no RuntimeWarning,
    # which the test configuration turns into an error)
    p = plant_from_arrays(np.diag([-1.0, -2.0]), [[1e150], [0.0]], [[0.0], [1.0]], [[1e-160, 0.0]], [[1.0, 1.0]])
    with pytest.raises(InvalidParameterError) as exc:
        choose_scaling(p)
    assert exc.value.field.startswith("plant.")


def test_time_scale_floor_is_relative_to_the_norm() -> None:
    # poles of 2e-9 next to a 1e6 coupling: below 1e-12 ||A||_1 = 1e-6, so the 1-norm is the time scale
    A = np.array([[-1e-9, 1e6], [0.0, -2e-9]])
    p = plant_from_arrays(A, [[1.0], [1.0]], [[0.0], [1.0]], [[1.0, 0.0]], [[1.0, 1.0]])
    np.testing.assert_allclose(choose_scaling(p).omega0, 1e6 + 2e-9, rtol=1e-15)


@pytest.mark.parametrize("A,omega0", [
    (np.array([[0.0, 3.0, 4.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]), 4.0),   # nilpotent: the 1-norm (4), not 5
    (np.array([[-4.5e-6, 3e6, 4e6], [0.0, -4.5e-6, 0.0], [0.0, 0.0, -4.5e-6]]), 4.5e-6),  # above 1e-12 ||A||_1
    (np.diag([-1.5e-12, -1e-13, -1e-13]), 1.5e-12),   # above the floor 1e-12 max(1, ||A||_1)
])
def test_time_scale_norms(A: np.ndarray, omega0: float) -> None:
    p = plant_from_arrays(A, np.ones((3, 1)), np.ones((3, 1)), np.ones((1, 3)), np.ones((1, 3)))
    np.testing.assert_allclose(choose_scaling(p).omega0, omega0, rtol=1e-6)


def test_uncoupled_modes_and_channels_are_left_unscaled() -> None:
    # mode 2 is neither reached (zero rows of B1, B2) nor, separately, seen (zero columns of C1, C2):
    # its factor stays 1; a zero control column and a zero measurement row keep factor 1
    A = np.diag([-1.0, -2.0, -3.0])
    B1 = np.array([[1.0], [0.0], [0.3]])
    B2 = np.array([[0.5, 0.0], [0.0, 0.0], [0.2, 0.0]])
    C1 = np.array([[0.2, 0.0, 0.0]])
    C2 = np.array([[0.1, 0.0, 0.0], [0.0, 0.0, 0.0]])
    p = plant_from_arrays(A, B1, B2, C1, C2)
    S = choose_scaling(p)
    assert S.Su[1, 1] == 1.0 and S.Sy[1, 1] == 1.0
    # modes 1 (reached and seen) is balanced with small couplings (norms below 1)
    Bs = S.Tinv @ np.hstack([B1, B2])
    Cs = np.vstack([C1, C2]) @ S.T
    np.testing.assert_allclose(np.linalg.norm(Bs[[0]]), np.linalg.norm(Cs[:, [0]]), rtol=1e-12)
    assert np.all(np.isfinite(S.T)) and np.all(np.isfinite(S.Tinv))
    # mode 3: reached but not seen: factor 1 (its column of T is the unit eigenvector)
    k = int(np.argmax(np.abs(S.T[2])))
    assert k == 2 and abs(abs(S.T[2, 2]) - 1.0) < 1e-15


def test_channel_overflow_and_zero_time_scale_are_refused_without_warnings() -> None:
    from app.engine.synthesis.plant import Channel
    ch = Channel(np.array([[1e10], [-1e10]]), np.zeros((1, 1)), np.ones((1, 2)), np.zeros((1, 1)), np.zeros((1, 1)),
                 "c")
    over = Scaling(1.0, np.eye(2), np.array([[1e300, 1e300], [0.0, 1.0]]), np.eye(1), np.eye(1), "t")
    with pytest.raises(InvalidParameterError) as exc:
        over.channel(ch)   # 1e310 - 1e310: overflow and an invalid inf - inf
    assert exc.value.field == "plant.B1"
    zero = Scaling(0.0, np.eye(2), np.eye(2), np.eye(1), np.eye(1), "t")
    ch0 = Channel(np.array([[1.0], [0.0]]), np.zeros((1, 1)), np.ones((1, 2)), np.zeros((1, 1)), np.zeros((1, 1)), "c")
    with pytest.raises(InvalidParameterError) as exc:
        zero.channel(ch0)  # 1 / 0 and 0 / 0
    assert exc.value.field == "plant.B1"


def test_real_modal_form_pairs_each_pole_with_its_conjugate() -> None:
    # two close pairs: -1 +- 10j and -1.5 +- 10.5j; -1.5 + 10.5j is nearer to -conj(-1 + 10j) than the
    # true partner, so only the conjugate gives the right pairing
    Ap = np.zeros((4, 4))
    Ap[:2, :2] = [[-1.0, 10.0], [-10.0, -1.0]]
    Ap[2:, 2:] = [[-1.5, 10.5], [-10.5, -1.5]]
    M = np.array([[1.0, 0.2, 0.0, 0.1], [0.0, 1.0, 0.3, 0.0], [0.2, 0.0, 1.0, 0.0], [0.0, 0.1, 0.0, 1.0]])
    A = M @ Ap @ np.linalg.inv(M)
    T = scaling._real_modal(A)
    assert T is not None
    Am = np.linalg.solve(T, A @ T)
    np.testing.assert_allclose(Am[:2, 2:], 0.0, atol=1e-10)
    np.testing.assert_allclose(Am[2:, :2], 0.0, atol=1e-10)
    np.testing.assert_allclose(np.sort(np.abs(np.linalg.eigvals(Am[:2, :2]))), [np.hypot(1.0, 10.0)] * 2, rtol=1e-10)


def test_scaled_plant_keeps_units_and_refuses_overflow_without_warnings() -> None:
    from dataclasses import replace
    p = replace(_small(), units={"length": "mm", "force": "N", "time": "s"})
    assert choose_scaling(p).plant(p).units == {"length": "mm", "force": "N", "time": "s"}
    q = plant_from_arrays([[-1.0, 10.0], [-1.0, -10.0]], [[1.0], [0.0]], [[0.0], [1.0]], [[1.0, 0.0]], [[1.0, 1.0]])
    # 1e308 * 10 - 1e308 * 10: overflow and inf - inf in T^-1 A
    over = Scaling(1.0, np.eye(2), np.array([[1e308, 1e308], [0.0, 1.0]]), np.eye(1), np.eye(1), "t")
    with pytest.raises(InvalidParameterError) as exc:
        over.plant(q)
    assert exc.value.field == "plant.A"
    zero = Scaling(0.0, np.eye(2), np.eye(2), np.eye(1), np.eye(1), "t")
    with pytest.raises(InvalidParameterError) as exc:
        zero.plant(q)   # division by a zero time scale
    assert exc.value.field == "plant.A"
