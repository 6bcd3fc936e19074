"""Scaling a generalised plant before the LMIs are solved, and mapping back.

The rig models (eq. 5.14, 5.20) mix stiffness entries of 1e5 with damping entries of
1e0 and have modes damped at 1-20 %; written directly, the LMIs' entries span ten
orders of magnitude and interior-point solvers stop early or report
"optimal_inaccurate". Three exact changes of variables make them O(1):

* **time**: t = tau / omega_0 with omega_0 the largest pole magnitude, so the scaled
  poles lie in the unit disk. Frequency responses satisfy G_s(j nu) = G(j omega_0 nu):
  H-infinity norms and b_max are unchanged, H2 norms scale by 1/sqrt(omega_0), pole
  regions scale by 1/omega_0.
* **state**: x = T x_s with T the real modal form (one 2x2 block per complex pair,
  eq. (5.11) of the source), each mode rescaled so that its input and output
  couplings have equal norms. When the eigenvectors are ill-conditioned (defective or
  nearly defective A) a diagonal balancing (LAPACK gebal) is used instead.
* **control and measurement**: u = S_u u_s, y = S_y y_s with diagonal S_u, S_y giving
  the scaled B2 columns and C2 rows unit norm.

The disturbance and performance channels are *not* rescaled here (that would change
the norms); each LMI channel is normalised by a scalar in :mod:`lmi` instead, and the
bound is divided back.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import scipy.linalg

from app.engine.core.errors import InvalidParameterError
from app.engine.synthesis.plant import MATRIX_NAMES, MAX_ENTRY, Channel, GeneralizedPlant

FloatArray = npt.NDArray[np.float64]

#: Largest eigenvector condition number for which the modal coordinates are used.
MODAL_COND_LIMIT = 1e6
#: Largest factor (and smallest reciprocal) of the state, control and measurement
#: scalings. The controller is mapped back through them, so the closed loop of plant
#: and controller spans up to SCALE_LIMIT**2 in its entries; beyond 1e30 (1e60 in the
#: loop) its balancing, eigenvalues and norms are no longer computed reliably, and the
#: plant's couplings differ by more than any physical unit system explains.
SCALE_LIMIT = 1e30


@dataclass(frozen=True)
class Scaling:
    """x = T x_s, t = tau / omega0, u = Su u_s, y = Sy y_s."""

    omega0: float
    T: FloatArray
    Tinv: FloatArray
    Su: FloatArray
    Sy: FloatArray
    kind: str

    def channel(self, ch: Channel) -> Channel:
        """A channel in scaled coordinates; its input and output stay in original units.

        Raises
        ------
        InvalidParameterError
            A scaled block not representable (entries beyond ``MAX_ENTRY``);
            ``field`` names the original matrix (``plant.B1``, ``plant.C1``, ...).
        """
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            out = Channel(
                self.Tinv @ ch.Bw / self.omega0,
                np.asarray(np.linalg.solve(self.Sy, ch.Dw21), dtype=np.float64),
                ch.Cz @ self.T,
                ch.Dzw,
                ch.Dzu @ self.Su,
                ch.name,
            )
        for name, m in (("B1", out.Bw), ("D21", out.Dw21), ("C1", out.Cz), ("D11", out.Dzw), ("D12", out.Dzu)):
            _representable(m, name)
        return out

    def plant(self, p: GeneralizedPlant) -> GeneralizedPlant:
        """The scaled plant (same channel names).

        Raises
        ------
        InvalidParameterError
            A scaled matrix not representable (the plant's dynamic range is beyond what
            the scaling can bring to O(1) in float64); ``field`` names the matrix.
        """
        syi = np.linalg.inv(self.Sy)
        cut = self.channel(p.cutting) if p.cutting is not None else None
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            sp = GeneralizedPlant(
                self.Tinv @ p.A @ self.T / self.omega0,
                self.Tinv @ p.B1 / self.omega0,
                self.Tinv @ p.B2 @ self.Su / self.omega0,
                p.C1 @ self.T,
                syi @ p.C2 @ self.T,
                p.D11,
                p.D12 @ self.Su,
                syi @ p.D21,
                syi @ p.D22 @ self.Su,
                p.w_names, p.u_names, p.z_names, p.y_names, cut, p.units,
            )
        for name in MATRIX_NAMES:
            _representable(getattr(sp, name), name)
        return sp

    def controller_back(
        self, Ak: FloatArray, Bk: FloatArray, Ck: FloatArray, Dk: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """A controller y_s -> u_s in scaled time back to y -> u in seconds."""
        syi = np.linalg.inv(self.Sy)
        return (
            self.omega0 * Ak,
            self.omega0 * Bk @ syi,
            self.Su @ Ck,
            self.Su @ Dk @ syi,
        )

    def state_gain_back(self, Ks: FloatArray) -> FloatArray:
        """u_s = Ks x_s  ->  u = K x."""
        return self.Su @ Ks @ self.Tinv


def _representable(m: FloatArray, name: str) -> None:
    """A scaled matrix must be finite and within ``MAX_ENTRY`` (else the LMIs overflow)."""
    if m.size and not (np.all(np.isfinite(m)) and float(np.max(np.abs(m))) <= MAX_ENTRY):
        raise InvalidParameterError(
            f"{name} cannot be represented after scaling the plant to O(1) (entries beyond {MAX_ENTRY:.0e}): "
            "the plant's dynamic range is too wide for float64; rescale the units",
            field=f"plant.{name}",
        )


def _largest(p: GeneralizedPlant, names: tuple[str, ...]) -> str:
    """The one of ``names`` with the largest entry (the matrix to blame for an overflow)."""
    return max(names, key=lambda k: float(np.max(np.abs(getattr(p, k)))) if getattr(p, k).size else 0.0)


def _real_modal(A: FloatArray) -> FloatArray | None:
    """Columns [p1 q1 p2 q2 ... v_real] of the real modal form (eq. 5.11), or None."""
    lam, V = np.linalg.eig(A)
    if not np.all(np.isfinite(V)) or np.linalg.cond(V) > MODAL_COND_LIMIT:
        return None
    cols: list[FloatArray] = []
    used = np.zeros(lam.size, dtype=bool)
    order = np.argsort(np.abs(lam))
    for i in order:
        if used[i]:
            continue
        used[i] = True
        v = V[:, i]
        if abs(lam[i].imag) <= 1e-12 * max(1.0, abs(lam[i])):
            r = np.real(v) if np.linalg.norm(np.real(v)) >= np.linalg.norm(np.imag(v)) else np.imag(v)
            cols.append(r / np.linalg.norm(r))
            continue
        # its conjugate partner
        j = int(np.argmin(np.where(used, np.inf, np.abs(lam - np.conj(lam[i])))))
        used[j] = True
        if lam[i].imag < 0:
            v = np.conj(v)
        nrm = np.linalg.norm(v)
        cols.append(np.real(v) / nrm)
        cols.append(np.imag(v) / nrm)
    T = np.column_stack(cols)
    if np.linalg.cond(T) > MODAL_COND_LIMIT:
        return None
    return T


def choose_scaling(p: GeneralizedPlant) -> Scaling:
    """The scaling described in the module docstring, for plant ``p``.

    Raises
    ------
    InvalidParameterError
        A scaling that is not representable in float64 (an overflow in the couplings'
        norms or in the factors): ``field`` names the matrix with the largest entries.
    """
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        S = _choose_scaling(p)
    for what, m, names in (
        ("the state scaling", S.T, ("A", "B1", "B2", "C1", "C2")),
        ("the state scaling", S.Tinv, ("A", "B1", "B2", "C1", "C2")),
        ("the control scaling", S.Su, ("B2", "D12")),
        ("the measurement scaling", S.Sy, ("C2", "D21")),
    ):
        ok = bool(np.all(np.isfinite(m))) and float(np.max(np.abs(m))) <= SCALE_LIMIT
        if ok and m.shape[0] and m.shape[0] == m.shape[1] and np.count_nonzero(m - np.diag(np.diag(m))) == 0:
            ok = float(np.min(np.abs(np.diag(m)))) >= 1.0 / SCALE_LIMIT
        if not ok:
            name = _largest(p, names)
            raise InvalidParameterError(
                f"{what} of the plant needs factors beyond {SCALE_LIMIT:.0e}: the couplings' dynamic range is "
                f"too wide to bring to O(1) in float64 (the largest entries are in {name}); rescale the units",
                field=f"plant.{name}",
            )
    if not (np.isfinite(S.omega0) and S.omega0 > 0):
        raise InvalidParameterError("the plant's time scale (largest pole) is not representable", field="plant.A")
    return S


def _choose_scaling(p: GeneralizedPlant) -> Scaling:
    A = p.A
    n = p.n
    lam = np.linalg.eigvals(A)
    omega0 = float(np.max(np.abs(lam))) if lam.size else 1.0
    if not np.isfinite(omega0) or omega0 <= 1e-12 * max(1.0, float(np.linalg.norm(A, 1))):
        omega0 = max(float(np.linalg.norm(A, 1)), 1.0)
    T = _real_modal(A)
    kind = "modal"
    if T is None:
        kind = "balanced"
        # separate=True returns (scale, permutation): the scale vector is the first
        _, (sc, _perm) = scipy.linalg.matrix_balance(A, separate=True, permute=False)
        T = np.diag(np.asarray(sc, dtype=np.float64))
    Tinv = np.linalg.inv(T)
    # per-mode (block) rescaling to balance input and output couplings
    B = np.hstack([p.B1, p.B2])
    C = np.vstack([p.C1, p.C2])
    Bs = Tinv @ B
    Cs = C @ T
    blocks = _blocks(Tinv @ A @ T) if kind == "modal" else [[i] for i in range(n)]
    d = np.ones(n)
    for blk in blocks:
        nb = float(np.linalg.norm(Bs[blk, :]))
        nc = float(np.linalg.norm(Cs[:, blk]))
        if nb > 0 and nc > 0:
            d[blk] = np.sqrt(nb / nc)
    T = T * d[None, :]
    Tinv = Tinv / d[:, None]
    B2s = Tinv @ p.B2 / omega0
    C2s = p.C2 @ T
    su = np.array([1.0 / n_ if (n_ := float(np.linalg.norm(B2s[:, j]))) > 0 else 1.0 for j in range(p.nu)])
    sy = np.array([n_ if (n_ := float(np.linalg.norm(C2s[i, :]))) > 0 else 1.0 for i in range(p.ny)])
    return Scaling(omega0, T, Tinv, np.diag(su), np.diag(sy), kind)


def _blocks(Am: FloatArray) -> list[list[int]]:
    """Index groups of the 1x1 and 2x2 diagonal blocks of a real modal matrix."""
    n = Am.shape[0]
    out: list[list[int]] = []
    i = 0
    while i < n:
        if i + 1 < n and abs(Am[i, i + 1]) > 1e-9 * max(1.0, abs(Am[i, i])):
            out.append([i, i + 1])
            i += 2
        else:
            out.append([i])
            i += 1
    return out


def identity_scaling(p: GeneralizedPlant) -> Scaling:
    """No scaling (for comparisons in the docs and tests)."""
    return Scaling(1.0, np.eye(p.n), np.eye(p.n), np.eye(p.nu), np.eye(p.ny), "none")
