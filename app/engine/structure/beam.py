"""Euler-Bernoulli beam finite elements for a chain of segments (seed sections 5.1).

A rig structure is a serial chain of beam elements bending in one plane. Each node
carries a transverse displacement ``v`` and a rotation ``theta``; node ``i`` (0-based
here, 1-based in the source) owns global DOFs ``2 i`` and ``2 i + 1``, so the global
nodal vector is ``xi = [v_1, theta_1, ..., v_{n+1}, theta_{n+1}]`` as in eq. (5.3).

The element matrices are the consistent mass and stiffness matrices of eq. (5.1);
assembly over shared nodes (eq. 5.2) is a sparse COO sum, which is exact and linear
in the number of elements. The assembled matrices are banded (half-bandwidth 3): the
eigen-analysis of a 92-DOF chain is done dense in the rig module, where a dense
symmetric solver is faster than any sparse one at this size (see docs/rig.md).

Examples
--------
>>> import numpy as np
>>> from app.engine.structure.beam import element_matrices
>>> M, K = element_matrices(length_m=0.5, EI_Nm2=2.0, rhoA_kg_per_m=3.0)
>>> round(float(M[0, 0] + M[0, 2] + M[2, 0] + M[2, 2]), 12)  # translational mass = rho A l
1.5
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp

from app.engine.core.errors import InvalidParameterError

FloatArray = npt.NDArray[np.float64]


def element_matrices(length_m: float, EI_Nm2: float, rhoA_kg_per_m: float) -> tuple[FloatArray, FloatArray]:
    """Consistent mass and stiffness matrices of one Euler-Bernoulli element, eq. (5.1).

    Parameters
    ----------
    length_m
        Element length l_i (m), > 0.
    EI_Nm2
        Bending stiffness E_i I_i (N m^2), > 0.
    rhoA_kg_per_m
        Mass per unit length rho_i A_i (kg/m), > 0.

    Returns
    -------
    M, K : ndarray, shape (4, 4)
        In the element DOF order ``[v_i, theta_i, v_{i+1}, theta_{i+1}]`` (m, rad).

    References
    ----------
    Seed chapter 5, eq. (5.1).
    """
    le = float(length_m)
    m = rhoA_kg_per_m * le / 420.0
    M = m * np.array(
        [
            [156.0, 22.0 * le, 54.0, -13.0 * le],
            [22.0 * le, 4.0 * le * le, 13.0 * le, -3.0 * le * le],
            [54.0, 13.0 * le, 156.0, -22.0 * le],
            [-13.0 * le, -3.0 * le * le, -22.0 * le, 4.0 * le * le],
        ]
    )
    k = EI_Nm2 / le**3
    K = k * np.array(
        [
            [12.0, 6.0 * le, -12.0, 6.0 * le],
            [6.0 * le, 4.0 * le * le, -6.0 * le, 2.0 * le * le],
            [-12.0, -6.0 * le, 12.0, -6.0 * le],
            [6.0 * le, 2.0 * le * le, -6.0 * le, 4.0 * le * le],
        ]
    )
    return M, K


@dataclass(frozen=True)
class BeamChain:
    """A serial chain of beam elements, element ``e`` joining nodes ``e`` and ``e + 1``.

    Attributes
    ----------
    length_m, EI_Nm2, rhoA_kg_per_m
        Per-element arrays, shape (n_elements,).
    segment_of_element
        Index of the description segment each element belongs to, shape (n_elements,).
    """

    length_m: FloatArray
    EI_Nm2: FloatArray
    rhoA_kg_per_m: FloatArray
    segment_of_element: npt.NDArray[np.int64]

    @classmethod
    def from_segments(
        cls,
        lengths_m: Sequence[float],
        elements: Sequence[int],
        EI_Nm2: Sequence[float],
        rhoA_kg_per_m: Sequence[float],
    ) -> BeamChain:
        """Split each segment into ``elements[s]`` equal elements.

        Raises
        ------
        InvalidParameterError
            Non-positive length, element count, stiffness or mass per length, with
            ``field`` naming the segment (``"segments[3].length_m"``).
        """
        n = len(lengths_m)
        if not (len(elements) == len(EI_Nm2) == len(rhoA_kg_per_m) == n) or n == 0:
            raise InvalidParameterError("a beam chain needs at least one segment", field="segments")
        le: list[float] = []
        ei: list[float] = []
        ra: list[float] = []
        seg: list[int] = []
        for s in range(n):
            checks = (
                ("length_m", lengths_m[s]), ("elements", elements[s]),
                ("EI_Nm2", EI_Nm2[s]), ("rhoA_kg_per_m", rhoA_kg_per_m[s]),
            )
            for name, value in checks:
                if not np.isfinite(value) or value <= 0:
                    raise InvalidParameterError(
                        f"segment {s} has {name} = {value}; it must be positive", field=f"segments[{s}].{name}"
                    )
            count = int(elements[s])
            le += [float(lengths_m[s]) / count] * count
            ei += [float(EI_Nm2[s])] * count
            ra += [float(rhoA_kg_per_m[s])] * count
            seg += [s] * count
        return cls(np.array(le), np.array(ei), np.array(ra), np.array(seg, dtype=np.int64))

    @property
    def n_elements(self) -> int:
        return int(self.length_m.size)

    @property
    def n_nodes(self) -> int:
        return self.n_elements + 1

    @property
    def n_dofs(self) -> int:
        return 2 * self.n_nodes

    @property
    def node_positions_m(self) -> FloatArray:
        """Distance of each node from the base (m), shape (n_nodes,)."""
        return np.concatenate([[0.0], np.cumsum(self.length_m)])

    @property
    def total_length_m(self) -> float:
        return float(np.sum(self.length_m))

    @property
    def total_mass_kg(self) -> float:
        return float(np.sum(self.rhoA_kg_per_m * self.length_m))

    def element_matrices(self, e: int) -> tuple[FloatArray, FloatArray]:
        """Eq. (5.1) for element ``e``."""
        return element_matrices(float(self.length_m[e]), float(self.EI_Nm2[e]), float(self.rhoA_kg_per_m[e]))

    def assemble(self) -> tuple[sp.csr_matrix, sp.csr_matrix]:
        """Global mass and stiffness matrices, eqs. (5.2) and (5.3), sparse.

        Returns
        -------
        M, K : scipy.sparse.csr_matrix, shape (2 n_nodes, 2 n_nodes)
            Symmetric; K is positive semi-definite with the two rigid-body modes of the
            free beam in its null space until a support is applied.
        """
        n_e = self.n_elements
        le = self.length_m[:, None, None]
        m_unit = np.array([
            [156.0, 22.0, 54.0, -13.0], [22.0, 4.0, 13.0, -3.0],
            [54.0, 13.0, 156.0, -22.0], [-13.0, -3.0, -22.0, 4.0],
        ])
        k_unit = np.array([
            [12.0, 6.0, -12.0, 6.0], [6.0, 4.0, -6.0, 2.0],
            [-12.0, -6.0, 12.0, -6.0], [6.0, 2.0, -6.0, 4.0],
        ])
        # entry (r, c) of eq. (5.1) carries l^(number of rotational indices among r, c)
        rot = np.array([0, 1, 0, 1])
        power = (rot[:, None] + rot[None, :])[None, :, :]
        scale_l = le**power
        Me = (self.rhoA_kg_per_m * self.length_m / 420.0)[:, None, None] * m_unit[None] * scale_l
        Ke = (self.EI_Nm2 / self.length_m**3)[:, None, None] * k_unit[None] * scale_l
        dofs = 2 * np.arange(n_e)[:, None] + np.arange(4)[None, :]
        rows = np.repeat(dofs, 4, axis=1).ravel()
        cols = np.tile(dofs, (1, 4)).ravel()
        n = self.n_dofs
        M = sp.coo_matrix((Me.ravel(), (rows, cols)), shape=(n, n)).tocsr()
        K = sp.coo_matrix((Ke.ravel(), (rows, cols)), shape=(n, n)).tocsr()
        return M, K

    def element_stiffness_stack(self) -> FloatArray:
        """Every element's stiffness matrix of eq. (5.1), shape (n_elements, 4, 4)."""
        return np.stack([self.element_matrices(e)[1] for e in range(self.n_elements)])

    def element_strain_energy(self, xi: npt.ArrayLike, stack: FloatArray | None = None) -> FloatArray:
        """Strain energy 1/2 xi_e^H K_e xi_e of every element for global nodal vectors.

        ``xi`` is the full nodal vector (all 2 n_nodes DOFs, clamped ones zero), shape
        (n_dofs,) or (n_dofs, k) for k vectors; complex mode shapes give the energy of
        the complex amplitude. Returns shape (n_elements,) or (n_elements, k).
        """
        x = np.asarray(xi)
        single = x.ndim == 1
        if single:
            x = x[:, None]
        Ke = self.element_stiffness_stack() if stack is None else stack
        idx = 2 * np.arange(self.n_elements)[:, None] + np.arange(4)[None, :]
        xe = x[idx]  # (n_e, 4, k)
        out = 0.5 * np.real(np.einsum("eik,eij,ejk->ek", np.conj(xe), Ke, xe))
        return out[:, 0] if single else out

    def shape_vector(self, position_m: float) -> FloatArray:
        """Row vector c with ``v(x) = c @ xi``: Hermite interpolation at ``position_m``.

        At a node this is the unit vector of that node's displacement DOF; between
        nodes it holds the cubic Hermite shape functions, which are also the consistent
        nodal loads of a point force there (so E = c^T and K_s = k_s c^T c, eq. 5.5).

        Raises
        ------
        InvalidParameterError
            A position outside [0, total length] (``field="position_m"``).
        """
        x = float(position_m)
        total = self.total_length_m
        tol = 1e-9 * total
        if not np.isfinite(x) or x < -tol or x > total + tol:
            raise InvalidParameterError(
                f"position {x} m is outside the structure (0 to {total:.6g} m)", field="position_m"
            )
        x = min(max(x, 0.0), total)
        nodes = self.node_positions_m
        c = np.zeros(self.n_dofs)
        near = int(np.argmin(np.abs(nodes - x)))
        if abs(nodes[near] - x) <= tol:
            c[2 * near] = 1.0
            return c
        e = int(np.searchsorted(nodes, x) - 1)
        le = float(self.length_m[e])
        s = (x - nodes[e]) / le
        c[2 * e : 2 * e + 4] = [
            1 - 3 * s**2 + 2 * s**3,
            le * (s - 2 * s**2 + s**3),
            3 * s**2 - 2 * s**3,
            le * (-(s**2) + s**3),
        ]
        return c


def reduce_dofs(
    M: sp.spmatrix | FloatArray, K: sp.spmatrix | FloatArray, fixed: Sequence[int]
) -> tuple[FloatArray, FloatArray, npt.NDArray[np.int64]]:
    """Remove fixed DOFs (the clamped first node, section 5.1) and return dense matrices.

    Returns
    -------
    M_r, K_r : ndarray
        The retained rows and columns, dense.
    kept : ndarray of int
        Global indices of the retained DOFs, in order.
    """
    Md = np.asarray(M.toarray() if sp.issparse(M) else M, dtype=np.float64)  # type: ignore[union-attr]
    Kd = np.asarray(K.toarray() if sp.issparse(K) else K, dtype=np.float64)  # type: ignore[union-attr]
    n = Md.shape[0]
    mask = np.ones(n, dtype=bool)
    mask[list(fixed)] = False
    kept = np.flatnonzero(mask).astype(np.int64)
    return Md[np.ix_(kept, kept)], Kd[np.ix_(kept, kept)], kept


def rayleigh_damping(M: FloatArray, K: FloatArray, alpha_per_s: float, beta_s: float) -> FloatArray:
    """Proportional damping C = alpha M + beta K (section 5.1, after eq. 5.4).

    A mode of natural frequency omega then has damping ratio
    zeta = alpha / (2 omega) + beta omega / 2.
    """
    if alpha_per_s < 0 or beta_s < 0:
        raise InvalidParameterError("Rayleigh alpha and beta must be >= 0", field="damping")
    return alpha_per_s * M + beta_s * K


def modal_damping(M: FloatArray, K: FloatArray, zeta: npt.ArrayLike) -> FloatArray:
    """Damping matrix giving undamped mode r the ratio ``zeta[r]`` exactly.

    With mass-normalised modes Phi (Phi^T M Phi = I, Phi^T K Phi = diag(omega^2)),
    C = M Phi diag(2 zeta omega) Phi^T M, so Phi^T C Phi = diag(2 zeta omega) and the
    structure keeps classical (proportional) damping in the sense of eq. (5.4).

    Parameters
    ----------
    M, K
        Dense, symmetric; M positive definite, K positive semi-definite.
    zeta
        One ratio per mode (shape (n,)), >= 0.
    """
    import scipy.linalg

    z = np.asarray(zeta, dtype=np.float64)
    w2, Phi = scipy.linalg.eigh(K, M)
    omega = np.sqrt(np.clip(w2, 0.0, None))
    MPhi = M @ Phi
    C = (MPhi * (2.0 * z * omega)[None, :]) @ MPhi.T
    return 0.5 * (C + C.T)
