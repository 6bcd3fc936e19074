"""Euler-Bernoulli elements and assembly against beam theory (eqs. 5.1-5.4)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
import scipy.optimize
from hypothesis import example, given, settings
from hypothesis import strategies as st

from app.engine.core.errors import InvalidParameterError
from app.engine.structure.beam import (
    BeamChain,
    element_matrices,
    modal_damping,
    rayleigh_damping,
    reduce_dofs,
)

# Roots of cos(bL) cosh(bL) = -1, the clamped-free Euler-Bernoulli beam, solved here
BETA_L = [scipy.optimize.brentq(lambda x: np.cos(x) * np.cosh(x) + 1.0, a, b)
          for a, b in ((1.5, 2.5), (4.0, 5.0), (7.5, 8.2))]


def uniform_cantilever(n_el: int, L: float = 0.8, EI: float = 350.0, rhoA: float = 2.1) -> BeamChain:
    return BeamChain.from_segments([L], [n_el], [EI], [rhoA])


def test_characteristic_roots_are_the_textbook_values() -> None:
    np.testing.assert_allclose(BETA_L, [1.87510, 4.69409, 7.85476], atol=5e-6)


def test_cantilever_first_three_frequencies_converge_with_20_elements() -> None:
    L, EI, rhoA = 0.8, 350.0, 2.1
    chain = uniform_cantilever(20, L, EI, rhoA)
    M, K = chain.assemble()
    Mr, Kr, _ = reduce_dofs(M, K, [0, 1])
    w = np.sqrt(scipy.linalg.eigh(Kr, Mr, eigvals_only=True)[:3])
    exact = np.array([(b / L) ** 2 * np.sqrt(EI / rhoA) for b in BETA_L])
    np.testing.assert_allclose(w, exact, rtol=5e-4)
    # and the error shrinks with refinement (convergence, not a coincidence)
    chain5 = uniform_cantilever(5, L, EI, rhoA)
    M5, K5 = chain5.assemble()
    Mr5, Kr5, _ = reduce_dofs(M5, K5, [0, 1])
    w5 = np.sqrt(scipy.linalg.eigh(Kr5, Mr5, eigvals_only=True)[:3])
    assert np.all(np.abs(w - exact) < np.abs(w5 - exact))


@pytest.mark.parametrize("n_el", [1, 3, 10])
def test_static_tip_deflection_is_PL3_over_3EI(n_el: int) -> None:
    L, EI, P = 0.37, 42.0, 13.0
    chain = BeamChain.from_segments([L], [n_el], [EI], [1.0])
    _, K = chain.assemble()
    _, Kr, kept = reduce_dofs(K, K, [0, 1])
    f = np.zeros(kept.size)
    f[-2] = P  # transverse force at the tip node
    u = np.linalg.solve(Kr, f)
    np.testing.assert_allclose(u[-2], P * L**3 / (3 * EI), rtol=1e-10)
    np.testing.assert_allclose(u[-1], P * L**2 / (2 * EI), rtol=1e-10)  # tip slope


def test_stepped_cantilever_tip_deflection_matches_integration() -> None:
    # two segments of different EI: tip deflection by the unit-load method, exact for cubics
    L1, L2, EI1, EI2, P = 0.2, 0.3, 80.0, 20.0, 5.0
    chain = BeamChain.from_segments([L1, L2], [3, 4], [EI1, EI2], [1.0, 1.0])
    _, K = chain.assemble()
    _, Kr, kept = reduce_dofs(K, K, [0, 1])
    f = np.zeros(kept.size)
    f[-2] = P
    u = np.linalg.solve(Kr, f)
    L = L1 + L2
    # integral of M(x) m(x) / EI with M = P (L - x), m = (L - x)
    part = lambda a, b, EI: ((L - a) ** 3 - (L - b) ** 3) / (3 * EI)  # noqa: E731
    expected = P * (part(0.0, L1, EI1) + part(L1, L, EI2))
    np.testing.assert_allclose(u[-2], expected, rtol=1e-10)


def test_consistent_mass_carries_the_total_mass() -> None:
    chain = BeamChain.from_segments([0.1, 0.25, 0.05], [2, 5, 1], [10.0, 30.0, 5.0], [1.5, 3.0, 0.7])
    M, _ = chain.assemble()
    # a rigid unit translation v = 1, theta = 0 everywhere has kinetic mass t^T M t
    t = np.zeros(chain.n_dofs)
    t[0::2] = 1.0
    np.testing.assert_allclose(t @ (M @ t), 0.1 * 1.5 + 0.25 * 3.0 + 0.05 * 0.7, rtol=1e-13)
    np.testing.assert_allclose(chain.total_mass_kg, 0.1 * 1.5 + 0.25 * 3.0 + 0.05 * 0.7, rtol=1e-13)


def test_free_beam_has_two_rigid_body_modes() -> None:
    chain = uniform_cantilever(6)
    _, K = chain.assemble()
    x = chain.node_positions_m
    translation = np.zeros(chain.n_dofs)
    translation[0::2] = 1.0
    rotation = np.zeros(chain.n_dofs)
    rotation[0::2] = x
    rotation[1::2] = 1.0
    Kd = K.toarray()
    assert np.max(np.abs(Kd @ translation)) < 1e-9 * np.max(np.abs(Kd))
    assert np.max(np.abs(Kd @ rotation)) < 1e-9 * np.max(np.abs(Kd))


def test_element_matrices_are_eq_5_1() -> None:
    M, K = element_matrices(2.0, 8.0, 420.0)
    assert M[0, 0] == pytest.approx(2.0 * 156.0)
    assert M[1, 1] == pytest.approx(2.0 * 4.0 * 4.0)
    assert M[0, 3] == pytest.approx(2.0 * -13.0 * 2.0)
    assert K[0, 0] == pytest.approx(1.0 * 12.0)
    assert K[1, 3] == pytest.approx(1.0 * 2.0 * 4.0)


chains = st.lists(
    st.tuples(st.floats(1e-3, 0.5), st.integers(1, 6), st.floats(1e-2, 1e4), st.floats(1e-2, 50.0)),
    min_size=1, max_size=5,
)


@settings(max_examples=40, deadline=None, derandomize=True)
# a stiff stub, one soft 0.5 m element, a stiff tip: the two soft modes of the joint are a
# genuine 1.0e-9 of the largest scaled eigenvalue (round-off there is ~1e-14), so a fixed
# 1e-9 "zero" threshold counted three zero modes
@example(segs=[(0.001953125, 6, 1374.0, 1.0), (0.5, 1, 1.0, 1.0), (0.001953125, 1, 11.0, 1.0)])
@given(segs=chains)
def test_assembled_matrices_symmetric_and_definite(segs: list[tuple[float, int, float, float]]) -> None:
    chain = BeamChain.from_segments([s[0] for s in segs], [s[1] for s in segs], [s[2] for s in segs],
                                    [s[3] for s in segs])
    M, K = chain.assemble()
    Md, Kd = M.toarray(), K.toarray()
    n = Kd.shape[0]
    eps = np.finfo(float).eps
    np.testing.assert_allclose(Md, Md.T, rtol=0, atol=1e-12 * np.max(np.abs(Md)))
    np.testing.assert_allclose(Kd, Kd.T, rtol=0, atol=1e-12 * np.max(np.abs(Kd)))
    # M positive definite (Cholesky succeeds); free K semi-definite with exactly 2 zero modes
    # (rigid translation and rotation); clamped K positive definite. Checked on the
    # diagonally scaled matrices, with "zero" meaning round-off: eigvalsh is backward stable,
    # so each computed eigenvalue is within ~n eps ||Ks|| of the exact one; 8 n eps ev.max().
    np.linalg.cholesky(Md)
    d = 1.0 / np.sqrt(np.diag(Kd))
    Ks = d[:, None] * Kd * d[None, :]
    ev = np.linalg.eigvalsh(Ks)
    tol = 8 * n * eps * ev.max()
    assert np.all(ev >= -tol), (ev.min(), tol)
    assert np.sum(ev <= tol) >= 2  # the two rigid-body modes sit at round-off ...
    x = chain.node_positions_m
    for u in (np.column_stack([np.ones_like(x), np.zeros_like(x)]).ravel(),  # translation
              np.column_stack([x, np.ones_like(x)]).ravel()):  # rotation: w = x, w' = 1
        assert np.linalg.norm(Kd @ u) <= 10 * n * eps * np.linalg.norm(Kd, 2) * np.linalg.norm(u)
    # ... and no third one: the clamped matrix is the principal submatrix without DOFs 0, 1,
    # so by Cauchy interlacing ev[2] >= its smallest eigenvalue. Where the chain's stiffness
    # contrast leaves that above round-off (every chain double precision can resolve,
    # including the example above), K has exactly two zero modes and K_r is definite.
    _, Kr, _ = reduce_dofs(M, K, [0, 1])
    np.testing.assert_array_equal(Kr, Kd[2:, 2:])
    ev_r = np.linalg.eigvalsh(Ks[2:, 2:])
    if ev_r.min() > 2 * tol:
        assert np.sum(ev <= tol) == 2, ev[:3]
        assert ev[2] >= ev_r.min() - tol
        np.linalg.cholesky(Kr)
    # the mass matrix's energy of a rigid translation is the chain's mass
    t = np.zeros(chain.n_dofs)
    t[0::2] = 1.0
    np.testing.assert_allclose(t @ Md @ t, chain.total_mass_kg, rtol=1e-10)


def test_shape_vector_interpolates_cubics_exactly() -> None:
    chain = BeamChain.from_segments([0.3, 0.2], [2, 3], [1.0, 1.0], [1.0, 1.0])
    x = chain.node_positions_m
    poly = lambda s: 2.0 - s + 3.0 * s**2 - 5.0 * s**3  # noqa: E731
    dpoly = lambda s: -1.0 + 6.0 * s - 15.0 * s**2  # noqa: E731
    xi = np.zeros(chain.n_dofs)
    xi[0::2], xi[1::2] = poly(x), dpoly(x)
    for pos in [0.0, 0.05, 0.15, 0.3, 0.41, 0.5]:
        assert chain.shape_vector(pos) @ xi == pytest.approx(poly(pos), rel=1e-12, abs=1e-12)
    with pytest.raises(InvalidParameterError) as err:
        chain.shape_vector(0.51)
    assert err.value.field == "position_m"


def test_modal_damping_gives_the_requested_ratios() -> None:
    chain = uniform_cantilever(8)
    M, K = chain.assemble()
    Mr, Kr, _ = reduce_dofs(M, K, [0, 1])
    zeta = np.linspace(0.01, 0.05, Mr.shape[0])
    C = modal_damping(Mr, Kr, zeta)
    n = Mr.shape[0]
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-np.linalg.solve(Mr, Kr), -np.linalg.solve(Mr, C)]])
    lam = np.linalg.eigvals(A)
    lam = lam[lam.imag > 0]
    lam = lam[np.argsort(np.abs(lam))]
    np.testing.assert_allclose(-lam.real / np.abs(lam), zeta, rtol=1e-6)
    # Rayleigh: zeta(omega) = alpha / (2 omega) + beta omega / 2
    w = np.sqrt(scipy.linalg.eigh(Kr, Mr, eigvals_only=True))
    C = rayleigh_damping(Mr, Kr, 2.0, 1e-5)
    A[n:, n:] = -np.linalg.solve(Mr, C)
    lam = np.linalg.eigvals(A)
    lam = lam[lam.imag > 0]
    lam = lam[np.argsort(np.abs(lam))][:3]
    np.testing.assert_allclose(-lam.real / np.abs(lam), 1.0 / w[:3] + 0.5e-5 * w[:3], rtol=1e-6)


@pytest.mark.parametrize("bad", [
    ([0.0], [1], [1.0], [1.0], "segments[0].length_m"),
    ([1.0], [0], [1.0], [1.0], "segments[0].elements"),
    ([1.0, 1.0], [1, 1], [1.0, -2.0], [1.0, 1.0], "segments[1].EI_Nm2"),
])
def test_chain_refuses_non_physical_segments(bad: tuple) -> None:
    *args, field = bad
    with pytest.raises(InvalidParameterError) as err:
        BeamChain.from_segments(*args)
    assert err.value.field == field
