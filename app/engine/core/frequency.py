"""Frequency responses G(j omega) = C (j omega I - A)^-1 B + D of large models, fast.

One dense complex solve per frequency costs O(n^3) each: at 200 states and 10,000
frequencies that is seconds. Here A is decomposed once:

* **modal path**: A = V diag(lambda) V^-1, so G(j omega) = sum_k (C v_k)(w_k^T B) /
  (j omega - lambda_k) + D, O(n p m) per frequency. It is used only when the
  eigenvector matrix is well conditioned, and then spot-checked against a direct
  solve at the frequencies where the response is largest; on any doubt,
* **Schur path**: A = Z T Z^H (complex Schur, backward stable), and each frequency is
  a triangular back-substitution, vectorised over all frequencies at once, O(n^2 m)
  per frequency.

Examples
--------
>>> import numpy as np
>>> from app.engine.core.statespace import StateSpace
>>> from app.engine.core.frequency import frequency_response
>>> sys = StateSpace.from_arrays([[0, 1], [-100.0, -2.0]], [[0], [1.0]], [[1.0, 0]])
>>> g = frequency_response(sys, [0.0 + 1e-9, 10.0])
>>> g.shape
(1, 1, 2)
>>> round(float(abs(g[0, 0, 1])), 6)  # 1 / |100 - 100 + 20j| at resonance
0.05
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt
import scipy.linalg

from app.engine.core.errors import InvalidParameterError, NonFiniteError
from app.engine.core.statespace import ComplexArray, FloatArray, StateSpace

#: Largest eigenvector-matrix condition number for which the modal path is tried.
MODAL_COND_LIMIT = 1e7
#: Relative error against a direct solve above which the modal path is abandoned.
MODAL_CHECK_RTOL = 1e-11


@dataclass(frozen=True)
class FrequencyEvaluator:
    """A model decomposed once for repeated frequency-response evaluation.

    Build with :func:`evaluator`; call :meth:`at` with frequencies in rad/s.
    """

    method: Literal["modal", "schur"]
    D: FloatArray
    # modal path
    poles: ComplexArray | None = None
    left: ComplexArray | None = None  # C V, (p, n)
    right: ComplexArray | None = None  # V^-1 B, (n, m)
    # schur path
    T: ComplexArray | None = None
    ZhB: ComplexArray | None = None
    CZ: ComplexArray | None = None

    def at_s(self, s: npt.ArrayLike) -> ComplexArray:
        """G(s) at complex points s, shape (p, m, len(s))."""
        s = np.atleast_1d(np.asarray(s, dtype=np.complex128))
        p, m = self.D.shape
        out = np.empty((p, m, s.size), dtype=np.complex128)
        chunk = max(1, 2_000_000 // max(1, self._n()))
        for start in range(0, s.size, chunk):
            sl = slice(start, min(s.size, start + chunk))
            out[:, :, sl] = self._eval(s[sl])
        out += self.D[:, :, None]
        return out

    def at(self, omega_rad_s: npt.ArrayLike) -> ComplexArray:
        """G(j omega), shape (p, m, len(omega))."""
        return self.at_s(1j * np.atleast_1d(np.asarray(omega_rad_s, dtype=np.float64)))

    def _n(self) -> int:
        if self.poles is not None:
            return int(self.poles.size)
        assert self.T is not None
        return int(self.T.shape[0])

    def _eval(self, s: ComplexArray) -> ComplexArray:
        if self.method == "modal":
            assert self.poles is not None and self.left is not None and self.right is not None
            resolvent = 1.0 / (s[:, None] - self.poles[None, :])  # (F, n)
            return np.einsum("pk,fk,km->pmf", self.left, resolvent, self.right, optimize=True)
        assert self.T is not None and self.ZhB is not None and self.CZ is not None
        return _schur_solve(self.T, self.ZhB, self.CZ, s)


def _schur_solve(T: ComplexArray, ZhB: ComplexArray, CZ: ComplexArray, s: ComplexArray) -> ComplexArray:
    """C Z (s I - T)^-1 Z^H B for upper-triangular T, by back substitution over all s."""
    n, m = ZhB.shape
    f = s.size
    X = np.zeros((n, m, f), dtype=np.complex128)
    diag = np.diag(T)
    for k in range(n - 1, -1, -1):
        rhs = np.broadcast_to(ZhB[k, :, None], (m, f)).copy()
        if k < n - 1:
            # (sI - T) x = b  =>  (s - T_kk) x_k = b_k + sum_{j>k} T_kj x_j
            rhs += np.tensordot(T[k, k + 1 :], X[k + 1 :], axes=(0, 0))
        X[k] = rhs / (s[None, :] - diag[k])
    return np.tensordot(CZ, X, axes=(1, 0))


def direct_response(sys: StateSpace, s: complex) -> ComplexArray:
    """G(s) by one dense solve: the reference the fast paths are checked against."""
    n = sys.n_states
    x = np.linalg.solve(s * np.eye(n) - sys.A, sys.B.astype(np.complex128))
    out: ComplexArray = np.asarray(sys.C @ x + sys.D, dtype=np.complex128)
    return out


def balanced(sys: StateSpace) -> StateSpace:
    """The model after diagonal balancing of A (powers of two, so exact); G is unchanged.

    FE models in first-order form mix displacement and velocity states whose scales
    differ by the square of the highest natural frequency (the seed rig's A has entries
    up to 2e18); a backward-stable Schur form of the raw A then carries an absolute
    error of eps ||A|| that swamps the low modes. Balancing (as LAPACK's dgeev does for
    eigenvalues) shrinks ||A|| by orders of magnitude without changing G.
    """
    _, (scale, _perm) = scipy.linalg.matrix_balance(sys.A, permute=False, separate=True)
    if np.all(scale == 1.0):
        return sys
    d = scale.astype(np.float64)
    return StateSpace.from_arrays(sys.A * (1.0 / d)[:, None] * d[None, :], sys.B / d[:, None],
                                  sys.C * d[None, :], sys.D, sys.inputs, sys.outputs, sys.units)


def evaluator(sys: StateSpace, method: Literal["auto", "modal", "schur"] = "auto") -> FrequencyEvaluator:
    """Decompose ``sys`` once for fast frequency-response evaluation.

    Parameters
    ----------
    sys
        The model.
    method
        ``"auto"`` (modal when safe, else Schur), or force one path.

    Returns
    -------
    FrequencyEvaluator
    """
    # A diagonal similarity changes nothing in G but brings the mixed displacement and
    # velocity scales of FE models (entries up to 1e18) together before any decomposition.
    sys = balanced(sys)
    if method in ("auto", "modal"):
        lam, V = np.linalg.eig(sys.A)
        cond = np.linalg.cond(V)
        if method == "modal" or (np.isfinite(cond) and cond < MODAL_COND_LIMIT):
            try:
                right = np.linalg.solve(V, sys.B.astype(np.complex128))
            except np.linalg.LinAlgError:
                right = None
            if right is not None:
                ev = FrequencyEvaluator("modal", sys.D, poles=lam, left=sys.C @ V, right=right)
                if method == "modal" or _modal_is_accurate(sys, ev):
                    return ev
    T, Z = scipy.linalg.schur(sys.A.astype(np.complex128), output="complex")
    return FrequencyEvaluator(
        "schur", sys.D, T=T, ZhB=Z.conj().T @ sys.B, CZ=sys.C @ Z
    )


def _modal_is_accurate(sys: StateSpace, ev: FrequencyEvaluator) -> bool:
    """Spot-check the modal path against direct solves near the lightest-damped poles."""
    assert ev.poles is not None
    lam = ev.poles
    # frequencies where the modal sum is most delicate: at lightly damped resonances
    candidates = np.abs(lam.imag[lam.imag > 0])
    if candidates.size == 0:
        candidates = np.abs(lam)
    pick = np.unique(np.concatenate([np.sort(candidates)[:2], np.sort(candidates)[-1:], [1.0]]))
    for w in pick:
        s = 1j * float(w)
        if np.any(np.abs(s - lam) == 0):
            continue
        ref = direct_response(sys, s)
        got = ev.at_s(np.array([s]))[:, :, 0]
        scale = max(float(np.max(np.abs(ref))), 1e-300)
        if float(np.max(np.abs(got - ref))) > MODAL_CHECK_RTOL * scale * max(1.0, np.sqrt(sys.n_states)):
            return False
    return True


def frequency_response(
    sys: StateSpace,
    omega_rad_s: npt.ArrayLike,
    outputs: Sequence[str] | None = None,
    inputs: Sequence[str] | None = None,
    method: Literal["auto", "modal", "schur"] = "auto",
) -> ComplexArray:
    """Complex frequency response of ``sys`` at ``omega_rad_s``.

    Parameters
    ----------
    sys
        The model.
    omega_rad_s
        Frequencies (rad/s), shape (F,); finite and non-negative.
    outputs, inputs
        Channel names to keep (all when None).
    method
        See :func:`evaluator`.

    Returns
    -------
    ndarray of complex, shape (p, m, F)

    Raises
    ------
    NonFiniteError, InvalidParameterError
        For NaN, infinite or negative frequencies (``field="omega_rad_s"``).
    UnknownChannelError
        For a channel name the model does not have.
    """
    w = np.atleast_1d(np.asarray(omega_rad_s, dtype=np.float64))
    if w.ndim != 1:
        raise InvalidParameterError("omega_rad_s must be a list of numbers", field="omega_rad_s")
    if not np.all(np.isfinite(w)):
        raise NonFiniteError("omega_rad_s entries must be finite", field="omega_rad_s")
    if np.any(w < 0):
        raise InvalidParameterError("omega_rad_s entries must be >= 0", field="omega_rad_s")
    sub = sys if outputs is None and inputs is None else sys.select(outputs, inputs)
    return evaluator(sub, method).at(w)


def frequency_grid(
    omega_min: float, omega_max: float, points: int, spacing: Literal["log", "linear"] = "log"
) -> FloatArray:
    """A frequency grid in rad/s, validated (``field`` names the bad parameter).

    ``points`` values from ``omega_min`` to ``omega_max`` (both exactly), log or linearly
    spaced; a one-point grid is ``[omega_min]`` on either spacing (numpy's convention).
    """
    for name, v in (("omega_min", omega_min), ("omega_max", omega_max)):
        if not np.isfinite(v):
            raise NonFiniteError(f"{name} must be finite", field=name)
    if points < 1:
        raise InvalidParameterError("points must be at least 1", field="points")
    if spacing == "log":
        if omega_min <= 0:
            raise InvalidParameterError("omega_min must be > 0 for log spacing", field="omega_min")
    elif spacing == "linear":
        if omega_min < 0:
            raise InvalidParameterError("omega_min must be >= 0", field="omega_min")
    else:
        raise InvalidParameterError(f"spacing must be 'log' or 'linear', not {spacing!r}", field="spacing")
    if omega_max < omega_min or (points > 1 and omega_max == omega_min):
        raise InvalidParameterError("omega_max must be greater than omega_min", field="omega_max")
    if spacing == "log":
        grid = np.logspace(np.log10(omega_min), np.log10(omega_max), points)
        # 10**log10(x) is not always x: make the ends exactly the values asked for
        grid[0] = omega_min
        if points > 1:
            grid[-1] = omega_max
        return grid
    return np.linspace(omega_min, omega_max, points)


@dataclass(frozen=True)
class FrequencyResponse:
    """A computed frequency response, per (output, input) channel.

    Attributes
    ----------
    omega_rad_s
        (F,) frequencies, rad/s, in the order asked for.
    outputs, inputs
        Channel names; ``response[k, l]`` is from ``inputs[l]`` to ``outputs[k]``.
    response
        (p, m, F) complex G(j omega).
    method
        ``"modal"`` or ``"schur"``: the decomposition used (see :func:`evaluator`).
    """

    omega_rad_s: FloatArray
    outputs: tuple[str, ...]
    inputs: tuple[str, ...]
    response: ComplexArray
    method: str

    def to_dict(self) -> dict[str, object]:
        """``{"omega_rad_s", "method", "channels": [{"output", "input", "real", "imag",
        "magnitude", "phase_deg"}]}``, the API and CLI shape (phase wrapped to (-180, 180])."""
        chans = []
        for k, o in enumerate(self.outputs):
            for m, i in enumerate(self.inputs):
                g = self.response[k, m]
                chans.append({
                    "output": o, "input": i, "real": g.real.tolist(), "imag": g.imag.tolist(),
                    "magnitude": np.abs(g).tolist(), "phase_deg": np.degrees(np.angle(g)).tolist(),
                })
        return {"omega_rad_s": self.omega_rad_s.tolist(), "method": self.method, "channels": chans}


def response(
    sys: StateSpace,
    omega_rad_s: npt.ArrayLike,
    outputs: Sequence[str] | None = None,
    inputs: Sequence[str] | None = None,
) -> FrequencyResponse:
    """:func:`frequency_response` with the channel names and the method used.

    Raises the same errors, and InvalidParameterError for an empty frequency list.
    """
    w = np.atleast_1d(np.asarray(omega_rad_s, dtype=np.float64))
    if w.ndim != 1 or w.size == 0:
        raise InvalidParameterError("omega_rad_s must be a non-empty list of numbers", field="omega_rad_s")
    if not np.all(np.isfinite(w)):
        raise NonFiniteError("omega_rad_s entries must be finite", field="omega_rad_s")
    if np.any(w < 0):
        raise InvalidParameterError("omega_rad_s entries must be >= 0", field="omega_rad_s")
    sub = sys if outputs is None and inputs is None else sys.select(outputs, inputs)
    ev = evaluator(sub)
    # at a pole on the imaginary axis (an integrator at omega = 0) G is infinite, and
    # near one it can exceed the float range: refuse rather than return inf or nan
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        g = ev.at(w)
    bad = ~np.all(np.isfinite(g), axis=(0, 1))
    if np.any(bad):
        k = int(np.flatnonzero(bad)[0])
        raise InvalidParameterError(
            f"G(j omega) is not finite at omega = {w[k]:g} rad/s (a pole on the imaginary axis there, or a "
            "response beyond the float range); choose frequencies away from it",
            field="omega_rad_s",
        )
    return FrequencyResponse(w, sub.outputs, sub.inputs, g, ev.method)
