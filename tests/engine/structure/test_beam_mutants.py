"""Beam-element behaviours found unpinned by mutation testing (issue 18, docs/testing.md).

Expected values come from an independent computation: the element matrices of eq. (5.1)
integrated here from the cubic Hermite shape functions by Gauss quadrature
(M_ij = rho A int N_i N_j dx, K_ij = EI int N_i'' N_j'' dx), the strain energy as
1/2 xi^T K xi of the assembled matrix, and the closed forms of the damping ratios.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from app.engine.core.errors import InvalidParameterError
from app.engine.structure.beam import (
    BeamChain,
    element_matrices,
    modal_damping,
    rayleigh_damping,
    reduce_dofs,
)


def hermite(s: np.ndarray, le: float) -> tuple[np.ndarray, np.ndarray]:
    """Shape functions N(x) and N''(x) at x = s le, shape (4, len(s))."""
    n = np.array([1 - 3 * s**2 + 2 * s**3, le * (s - 2 * s**2 + s**3), 3 * s**2 - 2 * s**3,
                  le * (-(s**2) + s**3)])
    d2 = np.array([-6 + 12 * s, le * (-4 + 6 * s), 6 - 12 * s, le * (-2 + 6 * s)]) / le**2
    return n, d2


def integrated_element(le: float, EI: float, rhoA: float) -> tuple[np.ndarray, np.ndarray]:
    # 5-point Gauss-Legendre integrates the degree-6 products N_i N_j exactly
    x, wq = np.polynomial.legendre.leggauss(5)
    s = 0.5 * (x + 1.0)
    wq = 0.5 * wq * le
    n, d2 = hermite(s, le)
    return rhoA * (n * wq) @ n.T, EI * (d2 * wq) @ d2.T


@pytest.mark.parametrize("le, EI, rhoA", [(0.37, 42.0, 2.5), (1.9, 0.3, 11.0), (0.05, 7e3, 0.2)])
def test_element_matrices_equal_the_integrated_hermite_element(le: float, EI: float, rhoA: float) -> None:
    M, K = element_matrices(le, EI, rhoA)
    M_ref, K_ref = integrated_element(le, EI, rhoA)
    np.testing.assert_allclose(M, M_ref, rtol=1e-12, atol=1e-14 * np.abs(M_ref).max())
    np.testing.assert_allclose(K, K_ref, rtol=1e-12, atol=1e-12 * np.abs(K_ref).max())


def stepped_chain() -> BeamChain:
    return BeamChain.from_segments([0.3, 0.12, 0.5], [2, 1, 3], [40.0, 900.0, 3.0], [1.2, 7.0, 0.4])


def test_assembly_is_the_sum_of_integrated_elements_over_shared_nodes() -> None:
    chain = stepped_chain()
    M, K = chain.assemble()
    assert sp.issparse(M) and sp.issparse(K)
    n = chain.n_dofs
    M_ref, K_ref = np.zeros((n, n)), np.zeros((n, n))
    for e, (le, EI, rhoA) in enumerate([(0.15, 40.0, 1.2)] * 2 + [(0.12, 900.0, 7.0)] + [(0.5 / 3, 3.0, 0.4)] * 3):
        Me, Ke = integrated_element(le, EI, rhoA)
        M_ref[2 * e:2 * e + 4, 2 * e:2 * e + 4] += Me
        K_ref[2 * e:2 * e + 4, 2 * e:2 * e + 4] += Ke
    np.testing.assert_allclose(M.toarray(), M_ref, rtol=1e-12, atol=1e-14 * np.abs(M_ref).max())
    np.testing.assert_allclose(K.toarray(), K_ref, rtol=1e-12, atol=1e-12 * np.abs(K_ref).max())
    # the per-element accessor and the stack are the same elements
    for e in range(chain.n_elements):
        np.testing.assert_allclose(chain.element_matrices(e)[1], chain.element_stiffness_stack()[e], rtol=0)


def test_chain_geometry_from_segments() -> None:
    chain = stepped_chain()
    assert (chain.n_elements, chain.n_nodes, chain.n_dofs) == (6, 7, 14)
    np.testing.assert_array_equal(chain.segment_of_element, [0, 0, 1, 2, 2, 2])
    assert chain.segment_of_element.dtype == np.int64
    np.testing.assert_allclose(chain.length_m, [0.15, 0.15, 0.12, 0.5 / 3, 0.5 / 3, 0.5 / 3], rtol=1e-15)
    np.testing.assert_allclose(chain.EI_Nm2, [40.0, 40.0, 900.0, 3.0, 3.0, 3.0], rtol=0)
    np.testing.assert_allclose(chain.rhoA_kg_per_m, [1.2, 1.2, 7.0, 0.4, 0.4, 0.4], rtol=0)
    np.testing.assert_allclose(chain.node_positions_m, [0, 0.15, 0.3, 0.42, 0.42 + 0.5 / 3, 0.42 + 1 / 3, 0.92],
                               rtol=1e-14, atol=1e-15)
    assert chain.total_length_m == pytest.approx(0.92, rel=1e-14)
    assert chain.total_mass_kg == pytest.approx(0.3 * 1.2 + 0.12 * 7.0 + 0.5 * 0.4, rel=1e-14)


@pytest.mark.parametrize("args, field", [
    (([], [], [], []), "segments"),
    (([1.0], [1, 2], [1.0], [1.0]), "segments"),
    (([1.0], [1], [1.0, 2.0], [1.0]), "segments"),
    (([1.0], [1], [1.0], [1.0, 1.0]), "segments"),
    (([1.0, 2.0], [1], [1.0], [1.0]), "segments"),
    (([1.0], [1], [1.0], [0.0]), "segments[0].rhoA_kg_per_m"),
    (([1.0, 1.0], [1, 1], [1.0, 1.0], [1.0, -1e-9]), "segments[1].rhoA_kg_per_m"),
    (([1.0, np.nan], [1, 1], [1.0, 1.0], [1.0, 1.0]), "segments[1].length_m"),
    (([1.0], [1], [np.inf], [1.0]), "segments[0].EI_Nm2"),
    (([1.0], [1], [0.0], [1.0]), "segments[0].EI_Nm2"),
    (([-1.0], [1], [1.0], [1.0]), "segments[0].length_m"),
    (([1.0], [-3], [1.0], [1.0]), "segments[0].elements"),
])
def test_chain_refusals_name_the_field(args: tuple, field: str) -> None:
    with pytest.raises(InvalidParameterError) as err:
        BeamChain.from_segments(*args)
    assert err.value.field == field
    if field != "segments":
        s, name = field[len("segments["):].split("].")
        assert f"segment {s} has {name} = " in str(err.value) and "must be positive" in str(err.value)


def test_a_tiny_positive_segment_is_accepted() -> None:
    chain = BeamChain.from_segments([1e-300], [1], [1e-300], [1e-300])
    assert chain.n_elements == 1


def test_element_strain_energy_sums_to_the_quadratic_form() -> None:
    chain = stepped_chain()
    _, K = chain.assemble()
    Kd = K.toarray()
    rng = np.random.default_rng(3)
    X = rng.standard_normal((chain.n_dofs, 3)) + 1j * rng.standard_normal((chain.n_dofs, 3))
    E = chain.element_strain_energy(X)
    assert E.shape == (chain.n_elements, 3)
    for k in range(3):
        np.testing.assert_allclose(E[:, k].sum(), 0.5 * np.real(np.conj(X[:, k]) @ Kd @ X[:, k]), rtol=1e-12)
        # element by element: the element's own quadratic form
        for e in range(chain.n_elements):
            xe = X[2 * e:2 * e + 4, k]
            Ke = integrated_element(float(chain.length_m[e]), float(chain.EI_Nm2[e]),
                                    float(chain.rhoA_kg_per_m[e]))[1]
            np.testing.assert_allclose(E[e, k], 0.5 * np.real(np.conj(xe) @ Ke @ xe), rtol=1e-11)
    single = chain.element_strain_energy(X[:, 1].real)
    assert single.shape == (chain.n_elements,)
    np.testing.assert_allclose(single.sum(), 0.5 * X[:, 1].real @ Kd @ X[:, 1].real, rtol=1e-12)
    # a given stack is used as it is
    doubled = chain.element_strain_energy(X[:, 1].real, stack=2.0 * chain.element_stiffness_stack())
    np.testing.assert_allclose(doubled, 2.0 * single, rtol=1e-14)
    # a rigid rotation stores no energy
    x = chain.node_positions_m
    rot = np.column_stack([x, np.ones_like(x)]).ravel()
    assert np.all(np.abs(chain.element_strain_energy(rot)) < 1e-10 * np.abs(single).max())


def test_shape_vector_is_the_hermite_row_and_a_unit_vector_at_nodes() -> None:
    chain = stepped_chain()
    nodes = chain.node_positions_m
    for i, xn in enumerate(nodes):
        expected = np.zeros(chain.n_dofs)
        expected[2 * i] = 1.0
        np.testing.assert_array_equal(chain.shape_vector(xn), expected)
        # within the tolerance 1e-9 of the total length it snaps to the node
        for dx in (4e-10 * 0.92, -4e-10 * 0.92):
            np.testing.assert_array_equal(chain.shape_vector(xn + dx), expected)
    # inside element 3 (from 0.42 to 0.42 + 0.5/3): the Hermite functions of the element
    le = 0.5 / 3
    for s in (0.2, 0.5, 0.9):
        c = chain.shape_vector(0.42 + s * le)
        expected = np.zeros(chain.n_dofs)
        expected[6:10] = hermite(np.array([s]), le)[0][:, 0]
        np.testing.assert_allclose(c, expected, rtol=1e-10, atol=1e-13)


@pytest.mark.parametrize("position", [-1e-6, 0.92 * (1 + 2e-9), np.nan, np.inf, -np.inf])
def test_shape_vector_refuses_positions_outside(position: float) -> None:
    chain = stepped_chain()
    with pytest.raises(InvalidParameterError) as err:
        chain.shape_vector(position)
    assert err.value.field == "position_m"


def test_shape_vector_just_outside_within_tolerance_is_the_end_node() -> None:
    chain = stepped_chain()
    tip = np.zeros(chain.n_dofs)
    tip[-2] = 1.0
    np.testing.assert_array_equal(chain.shape_vector(0.92 * (1 + 5e-10)), tip)
    base = np.zeros(chain.n_dofs)
    base[0] = 1.0
    np.testing.assert_array_equal(chain.shape_vector(-0.92 * 5e-10), base)


def test_shape_vector_between_nodes_needs_the_right_element() -> None:
    # a point just past a node (beyond the tolerance) belongs to the next element
    chain = BeamChain.from_segments([1.0], [4], [1.0], [1.0])
    c = chain.shape_vector(0.25 + 1e-6)
    assert np.flatnonzero(c).min() >= 2  # element 1 owns DOFs 2..5
    assert c[2] == pytest.approx(1.0, abs=1e-4)
    c = chain.shape_vector(0.75 - 1e-6)
    assert np.flatnonzero(c).max() <= 7
    assert c[6] == pytest.approx(1.0, abs=1e-4)


@pytest.mark.parametrize("sparse", [True, False])
def test_reduce_dofs_keeps_the_other_rows_and_columns(sparse: bool) -> None:
    rng = np.random.default_rng(5)
    A = rng.standard_normal((6, 6))
    B = rng.standard_normal((6, 6))
    Mi, Ki = (sp.csr_matrix(A), sp.csr_matrix(B)) if sparse else (A, B)
    Mr, Kr, kept = reduce_dofs(Mi, Ki, [0, 3])
    np.testing.assert_array_equal(kept, [1, 2, 4, 5])
    assert kept.dtype == np.int64
    np.testing.assert_array_equal(Mr, A[np.ix_([1, 2, 4, 5], [1, 2, 4, 5])])
    np.testing.assert_array_equal(Kr, B[np.ix_([1, 2, 4, 5], [1, 2, 4, 5])])
    assert isinstance(Mr, np.ndarray) and Mr.dtype == np.float64
    Mr, _, kept = reduce_dofs(A, B, [])
    np.testing.assert_array_equal(Mr, A)
    np.testing.assert_array_equal(kept, np.arange(6))


def test_rayleigh_damping_refuses_negative_coefficients_and_accepts_zero() -> None:
    M, K = np.eye(2), np.diag([4.0, 9.0])
    np.testing.assert_array_equal(rayleigh_damping(M, K, 0.0, 0.0), np.zeros((2, 2)))
    np.testing.assert_allclose(rayleigh_damping(M, K, 3.0, 0.5), 3.0 * M + 0.5 * K, rtol=0)
    for a, b in ((-1e-12, 0.0), (0.0, -1e-12)):
        with pytest.raises(InvalidParameterError) as err:
            rayleigh_damping(M, K, a, b)
        assert err.value.field == "damping"


def test_modal_damping_on_a_two_mass_chain_in_closed_form() -> None:
    # M = diag(m1, m2), K coupling: the modal damping matrix must give each undamped mode
    # 2 zeta omega in modal coordinates, and keep a rigid-body mode (omega = 0) undamped
    M = np.diag([2.0, 0.5])
    K = np.array([[3.0, -1.0], [-1.0, 1.0]])
    zeta = np.array([0.03, 0.2])
    C = modal_damping(M, K, zeta)
    np.testing.assert_array_equal(C, C.T)
    w2, Phi = np.linalg.eig(np.linalg.solve(M, K))
    order = np.argsort(w2)
    w, Phi = np.sqrt(w2[order]), Phi[:, order]
    Phi = Phi / np.sqrt(np.einsum("ir,ij,jr->r", Phi, M, Phi))
    np.testing.assert_allclose(Phi.T @ C @ Phi, np.diag(2 * zeta * w), atol=1e-12)
    free = modal_damping(M, np.array([[1.0, -1.0], [-1.0, 1.0]]) - 1e-15 * np.eye(2), [0.5, 0.1])
    ones = np.ones(2)
    assert abs(ones @ free @ ones) < 1e-12  # the rigid mode (round-off negative w2) stays undamped


def test_shape_vector_tolerance_is_relative_to_the_length() -> None:
    # 1e-9 of a 10 m structure is 1e-8 m: a point 5e-9 m past the tip is the tip
    chain = BeamChain.from_segments([4.0, 6.0], [2, 3], [1.0, 1.0], [1.0, 1.0])
    tip = np.zeros(chain.n_dofs)
    tip[-2] = 1.0
    np.testing.assert_array_equal(chain.shape_vector(10.0 + 5e-9), tip)
    with pytest.raises(InvalidParameterError):
        chain.shape_vector(10.0 + 2e-8)


def test_reduce_dofs_returns_float_matrices_for_integer_input() -> None:
    A = np.arange(16).reshape(4, 4)
    Mr, Kr, _ = reduce_dofs(A, A.T, [1])
    assert Mr.dtype == np.float64 and Kr.dtype == np.float64
    np.testing.assert_array_equal(Kr, A.T[np.ix_([0, 2, 3], [0, 2, 3])])
