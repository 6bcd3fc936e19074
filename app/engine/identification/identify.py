"""Continuous-time state-space identification from measured frequency responses.

Section 5.5 of the source identifies the rig from its measured FRFs with MATLAB's
System Identification Toolbox (an 8th-order model that fits best, a 4th-order one for
synthesis, eq. 5.18-5.20). python-control has no identification; this module fits

    G(s) = sum_k [ c_k b_k^T / (s - lambda_k) + conj(c_k) conj(b_k)^T / (s - conj(lambda_k)) ]
           + sum_j r_j q_j^T / (s - sigma_j)

to all chosen channels at once: every pole is shared by all channels and each residue
has rank one, so an order-n model is an n-state model (as ``ssest`` with order n), not
the n * inputs states of plain vector fitting.

Method
------
1. **Initial poles** by relaxed vector fitting with common poles (Gustavsen and Semlyen
   1999; relaxation of Gustavsen 2006; the channel-by-channel QR of Deschrijver et al.
   2008), starting from lightly damped pairs spread over the band, unstable poles flipped
   into the left half plane at every iteration. No power-of-s (Levy) polynomial is
   formed. The full-rank residues vector fitting gives are cut to rank one by SVD.
2. **Refinement** by weighted nonlinear least squares (``scipy.optimize.least_squares``)
   of the complex residual in a parameterisation that is stable and real by
   construction: each pair by ``log omega_n`` and ``logit zeta`` (0 < zeta < 1), each
   real pole by ``log(-sigma)``, and the input directions ``b_k`` with one entry fixed
   to 1. The output directions ``c_k`` enter linearly and are eliminated by variable
   projection (Golub and Pereyra 1973), which halves the nonlinear search and removes
   most local minima. With ``relative_degree=2`` the linear step is constrained to
   ``C B = sum_k 2 Re(c_k b_k^T) + sum_j r_j q_j^T = 0``, so a displacement model also
   gives velocities ``C A x``.
3. **Checks**: the model is realised in real modal form and evaluated by
   :mod:`app.engine.core.frequency` (not by the fitting code) for the fit report; poles
   outside the measured band, non-convergence, and structure left in the residual
   beyond the noise (a light mode the order does not cover) become warnings.
4. **State form**: ``"modal"`` (2 x 2 blocks per pair) or ``"measured_outputs"``, the
   transformation x = C_id x_id of eq. (5.19) that makes the states the measured outputs
   and C = I, as in eq. (5.20).

References
----------
B. Gustavsen and A. Semlyen, "Rational approximation of frequency domain responses by
vector fitting", IEEE Trans. Power Delivery 14(3), 1999.
B. Gustavsen, "Improving the pole relocating properties of vector fitting", IEEE Trans.
Power Delivery 21(3), 2006.
D. Deschrijver, M. Mrozowski, T. Dhaene and D. De Zutter, "Macromodeling of multiport
systems using a fast implementation of the vector fitting method", IEEE MWCL 18(6), 2008.
G. Golub and V. Pereyra, "The differentiation of pseudo-inverses and nonlinear least
squares problems whose variables separate", SIAM J. Numer. Anal. 10(2), 1973.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import scipy.optimize
import scipy.special

from app.engine.core.errors import InvalidParameterError, NotConvergedError
from app.engine.core.fdata import FrequencyData
from app.engine.core.frequency import evaluator
from app.engine.core.statespace import (
    ComplexArray,
    FloatArray,
    StateSpace,
    natural_frequency_damping,
)
from app.engine.core.threads import blas_threads
from app.engine.identification.fitmetrics import (
    FitMetrics,
    finite_or_none,
    fit_metrics,
    model_response_on,
)
from app.engine.identification.noise import NoiseEstimate, estimate_noise

Weighting = Literal["auto", "std", "relative", "estimated", "none"]
StateForm = Literal["modal", "measured_outputs"]

#: Highest order accepted unless the caller sets ``max_order``.
DEFAULT_MAX_ORDER = 20
#: Relative weighting floor: weights are 1 / max(|G|, floor * max|G|) per channel.
RELATIVE_FLOOR = 1e-2
#: Vector-fitting pole-relocation iterations.
VF_ITERATIONS = 12
#: Automatic order stops this many orders past the best once that best is at the noise.
AUTO_PATIENCE = 3
#: chi^2 per degree of freedom counted as "at the noise floor" for stopping.
AUTO_FLOOR_CHI2 = 1.3
#: Largest number of residual evaluations of one nonlinear refinement.
MAX_NFEV = 200
#: chi^2 per degree of freedom above which the misfit is reported as more than noise.
CHI2_WARN = 1.5
#: A mode whose total contribution is below this share of the noise energy is reported.
WEAK_MODE_SHARE = 0.05
#: Relative noise level above which the report says the data hold little to identify.
NOISE_WARN = 0.3
#: Largest damping ratio of a residual mode reported as "a light mode left out".
LIGHT_MODE_ZETA = 0.2
#: Share of the excess misfit a single extra mode must explain to be reported.
LIGHT_MODE_SHARE = 0.3


# --------------------------------------------------------------------------- results


@dataclass(frozen=True)
class Candidate:
    """One order tried by automatic order selection."""

    order: int
    n_params: int
    nrmse: float
    chi2_per_dof: float | None
    aic: float | None
    bic: float | None
    converged: bool
    error: str | None = None

    def to_dict(self) -> dict[str, Any]:
        f = finite_or_none
        return {
            "order": self.order, "n_params": self.n_params, "nrmse": f(self.nrmse),
            "chi2_per_dof": f(self.chi2_per_dof), "aic": f(self.aic), "bic": f(self.bic),
            "converged": self.converged, "error": self.error,
        }


@dataclass(frozen=True)
class IdentificationResult:
    """An identified model and its fit report.

    Attributes
    ----------
    model
        The identified :class:`StateSpace`, named by the measurement's outputs and inputs
        (plus ``d<name>`` velocity outputs with ``velocity_outputs=True``).
    fit
        :class:`FitMetrics` of ``model`` on the fitted channels and band.
    order
        Number of states.
    poles
        ``[{"omega_n_rad_s", "zeta", "real"}]``, sorted by natural frequency, one entry
        per pair (or real pole).
    n_params
        Free real parameters (gauge removed, constraints subtracted).
    aic, bic
        ``chi2_w + 2 n_params`` and ``chi2_w + n_params ln N``, where chi2_w is the fit's
        own weighted residual sum divided by the noise variance in the same weighted
        units (the ordinary chi-square when the weights are 1 / sigma).
    iterations, converged
        Nonlinear least-squares iterations and whether it met its tolerance.
    weighting
        Weighting actually used (``"std"``, ``"coherence"``, ``"relative"``, ``"none"``).
    noise
        The noise estimate the report is judged against.
    warnings
        What the report is not sure of, in words.
    candidates
        Every order tried when the order was ``"auto"``, else empty.
    """

    model: StateSpace
    fit: FitMetrics
    order: int
    poles: tuple[dict[str, Any], ...]
    n_params: int
    aic: float
    bic: float
    iterations: int
    converged: bool
    weighting: str
    noise: NoiseEstimate
    warnings: tuple[str, ...]
    state_form: str
    relative_degree: int
    band_rad_s: tuple[float, float]
    criterion: str = "bic"
    candidates: tuple[Candidate, ...] = ()
    elapsed_s: float = 0.0

    def fit_dict(self) -> dict[str, Any]:
        """The fit report of the API's ``"fit"`` field."""
        from app.engine.identification.units_check import identified_units_check

        fit = self.fit.to_dict()
        return {
            "order": self.order, "nrmse": fit["nrmse"], "fit_percent": fit["fit_percent"],
            "db_rms": fit["db_rms"], "phase_rms_deg": fit["phase_rms_deg"],
            "per_channel": fit["per_channel"],
            "poles": [dict(p) for p in self.poles], "n_params": self.n_params,
            "n_data": fit["n_data"], "aic": finite_or_none(self.aic), "bic": finite_or_none(self.bic),
            "chi2_per_dof": fit["chi2_per_dof"],
            "iterations": self.iterations, "converged": self.converged,
            "weighting": self.weighting, "noise_level": self.noise.level,
            "noise": self.noise.to_dict(), "warnings": list(self.warnings),
            "state_form": self.state_form, "relative_degree": self.relative_degree,
            "band_rad_s": list(self.band_rad_s), "criterion": self.criterion,
            "candidates": [c.to_dict() for c in self.candidates],
            # the model is fitted in the measurement's declared units and states them (issue 13)
            "units": dict(self.model.units), "units_check": identified_units_check(self.model.units),
        }

    def to_dict(self) -> dict[str, Any]:
        return {"model": self.model.to_dict(), "fit": self.fit_dict()}


# ------------------------------------------------------------------ vector fitting


def _split_poles(poles: ComplexArray) -> tuple[ComplexArray, FloatArray]:
    """Complex poles with Im > 0 (one per pair) and real poles, from a conjugate-closed set."""
    p = np.asarray(poles, dtype=np.complex128)
    scale = np.maximum(np.abs(p), 1e-300)
    is_real = np.abs(p.imag) <= 1e-9 * scale
    upper = p[(~is_real) & (p.imag > 0)]
    return np.sort_complex(upper), np.sort(p[is_real].real)


def _vf_basis(s: ComplexArray, pairs: ComplexArray, reals: FloatArray) -> ComplexArray:
    """Real-coefficient partial-fraction basis (F, 2 n_c + n_r) of Gustavsen (1999)."""
    phi = 1.0 / (s[:, None] - pairs[None, :])
    psi = 1.0 / (s[:, None] - np.conj(pairs)[None, :])
    cols = np.empty((s.size, 2 * pairs.size + reals.size), dtype=np.complex128)
    cols[:, 0 : 2 * pairs.size : 2] = phi + psi
    cols[:, 1 : 2 * pairs.size : 2] = 1j * (phi - psi)
    cols[:, 2 * pairs.size :] = 1.0 / (s[:, None] - reals[None, :])
    return cols


def _realify(a: ComplexArray) -> FloatArray:
    """Stack real and imaginary parts along the row axis (axis -2)."""
    return np.concatenate([a.real, a.imag], axis=-2)


def _starting_poles(order: int, lo: float, hi: float) -> tuple[ComplexArray, FloatArray]:
    n_c, n_r = order // 2, order % 2
    if n_c:
        beta = np.logspace(math.log10(lo), math.log10(hi), n_c) if hi > 1.5 * lo else np.linspace(lo, hi, n_c)
    else:
        beta = np.zeros(0)
    pairs = -beta / 100.0 + 1j * beta
    reals = -np.array([math.sqrt(lo * hi)] * n_r)
    return pairs.astype(np.complex128), reals.astype(np.float64)


def vector_fit_poles(
    s: ComplexArray,
    data: ComplexArray,
    weights: FloatArray,
    order: int,
    iterations: int = VF_ITERATIONS,
) -> tuple[ComplexArray, FloatArray, int]:
    """Common poles of K responses by relaxed vector fitting.

    Parameters
    ----------
    s
        (F,) points j omega.
    data
        (K, F) responses.
    weights
        (K, F) real weights.
    order
        Number of poles.
    iterations
        Pole-relocation iterations.

    Returns
    -------
    pairs, reals, iterations_done
        Poles with Im > 0 (one per pair) and real poles, all with Re < 0.

    References
    ----------
    Gustavsen and Semlyen (1999), eq. (5)-(12); Gustavsen (2006), eq. (8)-(10)
    (relaxed sigma with free constant); Deschrijver et al. (2008) (one QR per channel).
    """
    w_abs = np.abs(s.imag)
    pairs, reals = _starting_poles(order, float(w_abs.min()), float(w_abs.max()))
    k_ch, f_pts = data.shape
    last = np.concatenate([pairs, reals.astype(complex)])
    done = 0
    for it in range(iterations):
        phi = _vf_basis(s, pairs, reals)  # (F, N)
        n = phi.shape[1]
        a1 = weights[:, :, None] * phi[None, :, :]  # (K, F, N)
        phi1 = np.concatenate([phi, np.ones((f_pts, 1))], axis=1)  # sigma has a free constant
        a2 = -(weights * data)[:, :, None] * phi1[None, :, :]  # (K, F, N + 1)
        a = _realify(np.concatenate([a1, a2], axis=2))  # (K, 2F, 2N + 1)
        r = np.asarray(np.linalg.qr(a, mode="r"))  # (K, 2N+1, 2N+1)
        rows = r[:, n:, n:].reshape(-1, n + 1)
        scale = math.sqrt(float(np.sum(np.abs(weights * data) ** 2))) / f_pts
        relax = scale * np.sum(phi1, axis=0).real[None, :]
        lhs = np.vstack([rows, relax])
        rhs = np.zeros(lhs.shape[0])
        rhs[-1] = scale * f_pts
        x, *_ = np.linalg.lstsq(lhs, rhs, rcond=None)
        c_t, d_t = x[:n], float(x[n])
        if abs(d_t) < 1e-8 * max(1.0, float(np.max(np.abs(c_t)))):
            # the relaxed constant collapsed: fix it to 1 (non-relaxed VF, Gustavsen 1999)
            x2, *_ = np.linalg.lstsq(rows[:, :n], -rows[:, n], rcond=None)
            c_t, d_t = x2, 1.0
        # zeros of sigma: eig(A - b c~^T / d~) in the real block form of the basis
        A = np.zeros((n, n))
        b = np.zeros(n)
        for k, p in enumerate(pairs):
            A[2 * k : 2 * k + 2, 2 * k : 2 * k + 2] = [[p.real, p.imag], [-p.imag, p.real]]
            b[2 * k] = 2.0
        for j, p in enumerate(reals):
            A[2 * pairs.size + j, 2 * pairs.size + j] = p
            b[2 * pairs.size + j] = 1.0
        z = np.linalg.eigvals(A - np.outer(b, c_t) / d_t)
        z = np.where(z.real > 0, -z.real + 1j * z.imag, z)  # flip unstable poles
        z = np.where(np.abs(z.real) < 1e-9 * np.abs(z), -1e-6 * np.abs(z) + 1j * z.imag, z)
        pairs, reals = _split_poles(np.asarray(z, dtype=np.complex128))
        done = it + 1
        now = np.concatenate([pairs, reals.astype(complex)])
        if now.size == last.size and np.max(np.abs(np.sort_complex(now) - np.sort_complex(last))
                                            / np.maximum(np.abs(np.sort_complex(now)), 1e-300)) < 1e-9:
            break
        last = now
    return pairs, reals, done


def _vf_residues(
    s: ComplexArray, data: ComplexArray, weights: FloatArray, pairs: ComplexArray, reals: FloatArray
) -> tuple[ComplexArray, FloatArray]:
    """Per-channel residues (K, n_c) complex and (K, n_r) real for fixed poles, no constant."""
    phi = _vf_basis(s, pairs, reals)
    a = _realify(weights[:, :, None] * phi[None, :, :])
    y = _realify((weights * data)[:, :, None])[:, :, 0]
    x = np.stack([np.linalg.lstsq(a[k], y[k], rcond=None)[0] for k in range(data.shape[0])])
    nc = pairs.size
    return x[:, 0 : 2 * nc : 2] + 1j * x[:, 1 : 2 * nc : 2], x[:, 2 * nc :]


# ---------------------------------------------------------- rank-one pole-residue model


def _orth(X: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Thin QR of a stack (p, rows, n) of tall matrices: X = Q R.

    Cholesky QR applied twice (Yamamoto et al. 2015) is accurate to working precision
    while cond(X) < 1e7 and costs two small Gram matrices, far less than Householder QR
    on this machine; worse-conditioned stacks fall back to Householder.
    """
    try:
        scale = np.sqrt(np.einsum("pfn,pfn->pn", X, X))
        scale = np.where(scale > 0, scale, 1.0)
        Xs = X / scale[:, None, :]
        L1 = np.linalg.cholesky(np.transpose(Xs, (0, 2, 1)) @ Xs)
        R1 = np.transpose(L1, (0, 2, 1))
        Q1 = Xs @ np.linalg.inv(R1)
        L2 = np.linalg.cholesky(np.transpose(Q1, (0, 2, 1)) @ Q1)
        R2 = np.transpose(L2, (0, 2, 1))
        Q = Q1 @ np.linalg.inv(R2)
        d1, d2 = np.abs(np.diagonal(R1, axis1=1, axis2=2)), np.abs(np.diagonal(R2, axis1=1, axis2=2))
        if np.all(np.isfinite(Q)) and np.min(d1) > 1e-7 * np.max(d1) and np.min(d2) > 0.5:
            return Q, (R2 @ R1) * scale[:, None, :]
    except np.linalg.LinAlgError:
        pass
    Q, R = np.linalg.qr(X)
    return Q, R


@dataclass
class _Problem:
    """A weighted fitting problem on a p x m grid of channels (missing ones weigh 0)."""

    s: ComplexArray  # (F,)
    Y: ComplexArray  # (p, m, F)
    W: FloatArray  # (p, m, F)
    n_c: int
    n_r: int
    gauge_c: list[int]
    gauge_r: list[int]
    relative_degree: int
    yw: FloatArray = field(init=False)  # (p, 2 m F) weighted data, real-stacked
    _cache_theta: FloatArray | None = field(init=False, default=None)
    _cache: dict[str, Any] = field(init=False, default_factory=dict)

    def __post_init__(self) -> None:
        p, m, f = self.Y.shape
        self.yw = _realify((self.W * self.Y).reshape(p, m * f)[:, :, None])[:, :, 0]

    @property
    def p(self) -> int:
        return int(self.Y.shape[0])

    @property
    def m(self) -> int:
        return int(self.Y.shape[1])

    def n_theta(self) -> int:
        return 2 * self.n_c + self.n_r + 2 * self.n_c * (self.m - 1) + self.n_r * (self.m - 1)

    def unpack(self, theta: FloatArray) -> tuple[ComplexArray, FloatArray, ComplexArray, FloatArray]:
        nc, nr, m = self.n_c, self.n_r, self.m
        wn = np.exp(theta[:nc])
        zeta = scipy.special.expit(theta[nc : 2 * nc])
        lam = wn * (-zeta + 1j * np.sqrt(1.0 - zeta**2))
        sig = -np.exp(theta[2 * nc : 2 * nc + nr])
        k0 = 2 * nc + nr
        Bc = np.ones((nc, m), dtype=np.complex128)
        free_c = theta[k0 : k0 + 2 * nc * (m - 1)].reshape(nc, m - 1, 2)
        for k in range(nc):
            idx = [i for i in range(m) if i != self.gauge_c[k]]
            Bc[k, idx] = free_c[k, :, 0] + 1j * free_c[k, :, 1]
        k1 = k0 + 2 * nc * (m - 1)
        Br = np.ones((nr, m))
        free_r = theta[k1 : k1 + nr * (m - 1)].reshape(nr, m - 1)
        for j in range(nr):
            idx = [i for i in range(m) if i != self.gauge_r[j]]
            Br[j, idx] = free_r[j]
        return lam, sig, Bc, Br

    def pack(self, lam: ComplexArray, sig: FloatArray, Bc: ComplexArray, Br: FloatArray) -> FloatArray:
        wn, zeta = np.abs(lam), -lam.real / np.abs(lam)
        zeta = np.clip(zeta, 1e-8, 1.0 - 1e-8)
        parts = [np.log(wn), scipy.special.logit(zeta), np.log(-sig)]
        for k in range(self.n_c):
            idx = [i for i in range(self.m) if i != self.gauge_c[k]]
            parts.append(np.column_stack([Bc[k, idx].real, Bc[k, idx].imag]).ravel())
        for j in range(self.n_r):
            idx = [i for i in range(self.m) if i != self.gauge_r[j]]
            parts.append(Br[j, idx])
        return np.concatenate([np.atleast_1d(np.asarray(x, dtype=np.float64)) for x in parts])

    def design(self, lam: ComplexArray, sig: FloatArray, Bc: ComplexArray, Br: FloatArray) -> ComplexArray:
        """X (m, F, 2 n_c + n_r): model_oi = X[i] @ x_o with x_o = [Re c, Im c, ..., r]."""
        s = self.s
        phi = 1.0 / (s[:, None] - lam[None, :])  # (F, n_c)
        psi = 1.0 / (s[:, None] - np.conj(lam)[None, :])
        X = np.empty((self.m, s.size, 2 * self.n_c + self.n_r), dtype=np.complex128)
        bp = Bc.T[:, None, :] * phi[None, :, :]  # (m, F, n_c)
        bq = np.conj(Bc).T[:, None, :] * psi[None, :, :]
        X[:, :, 0 : 2 * self.n_c : 2] = bp + bq
        X[:, :, 1 : 2 * self.n_c : 2] = 1j * (bp - bq)
        X[:, :, 2 * self.n_c :] = Br.T[:, None, :] / (s[None, :, None] - sig[None, None, :])
        return X

    def constraint(self, Bc: ComplexArray, Br: FloatArray) -> tuple[FloatArray | None, FloatArray | None]:
        """E with E x_o = (C B)_o, and an orthonormal basis N of {x : E x = 0}.

        Both None when the model is only strictly proper (relative degree one).
        """
        if self.relative_degree < 2:
            return None, None
        E = np.zeros((self.m, 2 * self.n_c + self.n_r))
        E[:, 0 : 2 * self.n_c : 2] = 2.0 * Bc.real.T
        E[:, 1 : 2 * self.n_c : 2] = -2.0 * Bc.imag.T
        E[:, 2 * self.n_c :] = Br.T
        _, sv, vt = np.linalg.svd(E)
        rank = int(np.sum(sv > 1e-12 * max(float(sv[0]), 1e-300))) if sv.size else 0
        return E, np.ascontiguousarray(vt[rank:].T)

    def state(self, theta: FloatArray) -> dict[str, Any]:
        """Everything the residual and the Jacobian share at ``theta`` (cached)."""
        if self._cache_theta is not None and np.array_equal(theta, self._cache_theta):
            return self._cache
        lam, sig, Bc, Br = self.unpack(theta)
        X = self.design(lam, sig, Bc, Br)  # (m, F, n)
        E, N = self.constraint(Bc, Br)
        Xe = X if N is None else X @ N
        p, m, f = self.W.shape
        Xw = _realify((self.W[:, :, :, None] * Xe[None, :, :, :]).reshape(p, m * f, -1))
        Q, R = _orth(Xw)
        qty = np.einsum("pfn,pf->pn", Q, self.yw)
        r = self.yw - np.einsum("pfn,pn->pf", Q, qty)
        z = np.linalg.solve(R, qty[:, :, None])[:, :, 0]
        x = z if N is None else z @ N.T
        st = {"lam": lam, "sig": sig, "Bc": Bc, "Br": Br, "X": X, "E": E, "N": N,
              "Q": Q, "R": R, "r": r, "z": z, "x": x}
        self._cache_theta, self._cache = np.array(theta, copy=True), st
        return st

    def residual(self, theta: FloatArray) -> FloatArray:
        return np.asarray(self.state(theta)["r"]).ravel()

    def linear(self, theta: FloatArray) -> FloatArray:
        """Output coefficients x_o (p, 2 n_c + n_r) at the optimum of the linear step."""
        return np.asarray(self.state(theta)["x"])

    def _partials(self, st: dict[str, Any]) -> list[tuple[list[int], ComplexArray, FloatArray | None]]:
        """d X / d theta_j for every parameter, as (columns, (m, F, len(columns)), dE or None)."""
        s, m, f = self.s, self.m, self.s.size
        nc, nr = self.n_c, self.n_r
        lam, sig, Bc, Br = st["lam"], st["sig"], st["Bc"], st["Br"]
        n = 2 * nc + nr
        phi = 1.0 / (s[:, None] - lam[None, :])
        psi = 1.0 / (s[:, None] - np.conj(lam)[None, :])
        out: list[tuple[list[int], ComplexArray, FloatArray | None]] = []

        def pole_partial(k: int, dlam: complex) -> ComplexArray:
            dphi, dpsi = phi[:, k] ** 2 * dlam, psi[:, k] ** 2 * np.conj(dlam)
            D = np.empty((m, f, 2), dtype=np.complex128)
            bp, bq = Bc[k][:, None] * dphi[None, :], np.conj(Bc[k])[:, None] * dpsi[None, :]
            D[:, :, 0], D[:, :, 1] = bp + bq, 1j * (bp - bq)
            return D

        zeta = -lam.real / np.abs(lam)
        for k in range(nc):  # log omega_n: d lambda = lambda
            out.append(([2 * k, 2 * k + 1], pole_partial(k, complex(lam[k])), None))
        for k in range(nc):  # logit zeta
            wn, z = float(abs(lam[k])), float(zeta[k])
            dlam = wn * (-1.0 - 1j * z / math.sqrt(1.0 - z * z)) * z * (1.0 - z)
            out.append(([2 * k, 2 * k + 1], pole_partial(k, dlam), None))
        for j in range(nr):  # log(-sigma): d sigma = sigma
            col = 2 * nc + j
            D = (Br[j][:, None] * (sig[j] / (s - sig[j]) ** 2)[None, :])[:, :, None].astype(np.complex128)
            out.append(([col], D, None))
        for k in range(nc):
            for i in (i for i in range(m) if i != self.gauge_c[k]):
                for part in (0, 1):
                    D = np.zeros((m, f, 2), dtype=np.complex128)
                    if part == 0:  # Re b_ki
                        D[i, :, 0], D[i, :, 1] = phi[:, k] + psi[:, k], 1j * (phi[:, k] - psi[:, k])
                    else:  # Im b_ki
                        D[i, :, 0], D[i, :, 1] = 1j * (phi[:, k] - psi[:, k]), -(phi[:, k] + psi[:, k])
                    dE = None
                    if self.relative_degree >= 2:
                        dE = np.zeros((m, n))
                        dE[i, 2 * k + part] = 2.0 if part == 0 else -2.0
                    out.append(([2 * k, 2 * k + 1], D, dE))
        for j in range(nr):
            col = 2 * nc + j
            for i in (i for i in range(m) if i != self.gauge_r[j]):
                D = np.zeros((m, f, 1), dtype=np.complex128)
                D[i, :, 0] = 1.0 / (s - sig[j])
                dE = None
                if self.relative_degree >= 2:
                    dE = np.zeros((m, n))
                    dE[i, col] = 1.0
                out.append(([col], D, dE))
        return out

    def jac(self, theta: FloatArray) -> FloatArray:
        """Exact Jacobian of the variable-projection residual (Golub and Pereyra 1973).

        J_j = -[P_perp dXe_j z + (Xe^+)^T dXe_j^T r], with Xe = W X N and, under the
        C B = 0 constraint, dN_j = -E^+ dE_j N (the null-space basis turns with b).
        """
        st = self.state(theta)
        p, m, f = self.W.shape
        X, N, Q, R, r, z, x, E = st["X"], st["N"], st["Q"], st["R"], st["r"], st["z"], st["x"], st["E"]
        rho = (r[:, : m * f] + 1j * r[:, m * f :]).reshape(p, m, f)
        wrho = self.W * rho  # (p, m, F)
        if N is not None:
            Epinv = np.linalg.pinv(E)
            WXr = np.einsum("imn,pim->pn", np.conj(X), wrho).real  # (p, n)
        parts = self._partials(st)
        J = np.empty((p, 2 * m * f, len(parts)))
        for j, (cols, D, dE) in enumerate(parts):
            v = np.einsum("imc,pc->pim", D, x[:, cols])  # D_j x_o, (p, m, F)
            g_full = np.zeros((p, 2 * self.n_c + self.n_r))
            g_full[:, cols] = np.einsum("imc,pim->pc", np.conj(D), wrho).real
            if N is not None:
                g = g_full @ N
                if dE is not None:
                    dN = -Epinv @ dE @ N
                    v = v + np.einsum("imn,pn->pim", X, z @ dN.T)
                    g = g + WXr @ dN
            else:
                g = g_full
            vw = _realify((self.W * v).reshape(p, m * f)[:, :, None])[:, :, 0]
            t1 = vw - np.einsum("pfn,pn->pf", Q, np.einsum("pfn,pf->pn", Q, vw))
            u = np.linalg.solve(np.transpose(R, (0, 2, 1)), g[:, :, None])[:, :, 0]
            J[:, :, j] = -(t1 + np.einsum("pfn,pn->pf", Q, u))
        return J.reshape(p * 2 * m * f, len(parts))

    def n_params(self) -> int:
        n_lin = 2 * self.n_c + self.n_r
        if self.relative_degree >= 2:
            n_lin -= min(self.m, n_lin)
        return self.n_theta() + self.p * n_lin


def _realise(
    lam: ComplexArray, sig: FloatArray, Bc: ComplexArray, Br: FloatArray, Cc: ComplexArray, Cr: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Real modal realisation: per pair z' = lam z + b^T u, y = c z + conj(c z).

    With x = (Re z, Im z): A_k = [[a, -w], [w, a]], B_k = [Re b^T; Im b^T],
    C_k = [2 Re c, -2 Im c]. Each block is balanced so |B_k| = |C_k|.
    """
    nc, nr = lam.size, sig.size
    n = 2 * nc + nr
    p, m = Cc.shape[0] if nc else Cr.shape[0], Bc.shape[1] if nc else Br.shape[1]
    A = np.zeros((n, n))
    B = np.zeros((n, m))
    C = np.zeros((p, n))
    for k in range(nc):
        b, c = Bc[k], Cc[:, k]
        g = math.sqrt(max(float(np.linalg.norm(c)), 1e-300) * 2.0 / max(float(np.linalg.norm(b)), 1e-300))
        b, c = b * g, c / g
        sl = slice(2 * k, 2 * k + 2)
        A[sl, sl] = [[lam[k].real, -lam[k].imag], [lam[k].imag, lam[k].real]]
        B[2 * k] = b.real
        B[2 * k + 1] = b.imag
        C[:, 2 * k] = 2.0 * c.real
        C[:, 2 * k + 1] = -2.0 * c.imag
    for j in range(nr):
        br, cr = Br[j], Cr[:, j]
        g = math.sqrt(max(float(np.linalg.norm(cr)), 1e-300) / max(float(np.linalg.norm(br)), 1e-300))
        A[2 * nc + j, 2 * nc + j] = sig[j]
        B[2 * nc + j] = br * g
        C[:, 2 * nc + j] = cr / g
    return A, B, C


def _theta_bounds(prob: _Problem, w_lo: float, w_hi: float) -> tuple[FloatArray, FloatArray]:
    """Bounds that keep the exponentials finite: poles within 1e3 of the band, zeta in
    [1e-6, 0.999]; the directions b are free."""
    n = prob.n_theta()
    lo, hi = np.full(n, -np.inf), np.full(n, np.inf)
    nc, nr = prob.n_c, prob.n_r
    lw, hw = math.log(w_lo / 1e3), math.log(w_hi * 1e3)
    lo[:nc], hi[:nc] = lw, hw
    lo[nc : 2 * nc], hi[nc : 2 * nc] = float(scipy.special.logit(1e-6)), float(scipy.special.logit(0.999))
    lo[2 * nc : 2 * nc + nr], hi[2 * nc : 2 * nc + nr] = lw, hw
    return lo, hi


@dataclass(frozen=True)
class _Fit:
    A: FloatArray
    B: FloatArray
    C: FloatArray
    n_params: int
    iterations: int
    converged: bool
    message: str
    cost: float


def _fit_order(
    s: ComplexArray,
    Y: ComplexArray,
    W: FloatArray,
    order: int,
    relative_degree: int,
    max_nfev: int | None = None,
) -> _Fit:
    """Fit one order on the (p, m, F) grid. Y and W are in the orientation to fit."""
    p, m, f = Y.shape
    # rank-one structure: make the nonlinear side the smaller one
    transpose = m > p
    if transpose:
        Y, W = np.transpose(Y, (1, 0, 2)), np.transpose(W, (1, 0, 2))
        p, m = m, p
    flat_y, flat_w = Y.reshape(p * m, f), W.reshape(p * m, f)
    measured = np.any(flat_w > 0, axis=1)
    try:
        pairs, reals, _ = vector_fit_poles(s, flat_y[measured], flat_w[measured], order)
        rc, rr = _vf_residues(s, flat_y[measured], flat_w[measured], pairs, reals)
    except np.linalg.LinAlgError as exc:
        raise NotConvergedError(
            f"order {order}: vector fitting could not place the starting poles ({exc})", field="order"
        ) from exc
    full_c = np.zeros((p * m, pairs.size), dtype=np.complex128)
    full_r = np.zeros((p * m, reals.size))
    full_c[measured], full_r[measured] = rc, rr
    Bc = np.ones((pairs.size, m), dtype=np.complex128)
    Br = np.ones((reals.size, m))
    gauge_c, gauge_r = [], []
    for k in range(pairs.size):
        R = full_c[:, k].reshape(p, m)
        u, sv, vh = np.linalg.svd(R)
        b = np.conj(vh[0]) if sv[0] > 0 else np.ones(m, dtype=np.complex128)
        g = int(np.argmax(np.abs(b)))
        Bc[k] = b / b[g]
        gauge_c.append(g)
    for j in range(reals.size):
        R = full_r[:, j].reshape(p, m)
        u, sv, vh = np.linalg.svd(R)
        b = vh[0] if sv[0] > 0 else np.ones(m)
        g = int(np.argmax(np.abs(b)))
        Br[j] = b / b[g]
        gauge_r.append(g)
    prob = _Problem(s, Y, W, pairs.size, reals.size, gauge_c, gauge_r, relative_degree)
    lo, hi = _theta_bounds(prob, float(np.min(np.abs(s))), float(np.max(np.abs(s))))
    fin_lo, fin_hi = np.isfinite(lo), np.isfinite(hi)
    inner_lo = np.where(fin_lo, lo + 1e-6 * np.where(fin_lo, np.abs(lo) + 1.0, 0.0), -np.inf)
    inner_hi = np.where(fin_hi, hi - 1e-6 * np.where(fin_hi, np.abs(hi) + 1.0, 0.0), np.inf)
    theta0 = np.clip(prob.pack(pairs, reals, Bc, Br), inner_lo, inner_hi)
    nfev = max_nfev if max_nfev is not None else MAX_NFEV
    try:
        sol = scipy.optimize.least_squares(
            prob.residual, theta0, jac=prob.jac, bounds=(lo, hi), method="trf", x_scale="jac",
            ftol=1e-10, xtol=1e-10, gtol=1e-10, max_nfev=nfev,
        )
    except np.linalg.LinAlgError as exc:
        raise NotConvergedError(
            f"order {order}: the least-squares problem became singular ({exc}); the data does not "
            "support this many states",
            field="order",
        ) from exc
    theta = sol.x
    lam, sig, Bc, Br = prob.unpack(theta)
    x = prob.linear(theta)  # (p, n_lin)
    Cc = x[:, 0 : 2 * prob.n_c : 2] + 1j * x[:, 1 : 2 * prob.n_c : 2]
    Cr = x[:, 2 * prob.n_c :]
    A, B, C = _realise(lam, sig, Bc, Br, Cc, Cr)
    if transpose:
        # G^T = B^T (sI - A^T)^-1 C^T: the dual realisation
        A, B, C = A.T.copy(), C.T.copy(), B.T.copy()
    return _Fit(
        A, B, C, prob.n_params(), int(sol.njev or sol.nfev), bool(sol.status > 0), str(sol.message),
        float(2.0 * sol.cost),
    )


# ------------------------------------------------------------------------- the API


def _weights(fd: FrequencyData, weighting: str, noise: NoiseEstimate) -> tuple[FloatArray, str]:
    """(K, F) weights and the name of the weighting used.

    ``"auto"``: 1 / std from the std column, else 1 / sigma from the coherence column,
    else ``"relative"``. ``"std"``: the std or coherence column, refused without one.
    ``"relative"``: 1 / max(|G|, 1 % of the channel's peak |G|), so every channel and
    every decade counts alike down to 40 dB below the peak. ``"estimated"``: 1 / sigma
    of the noise estimated from the data's roughness (the maximum-likelihood weights when
    that noise model, additive or proportional, is right). ``"none"``: unweighted, as
    ``tfest``/``ssest`` without a weighting filter.
    """
    if weighting not in ("auto", "std", "relative", "estimated", "none"):
        raise InvalidParameterError(
            f"weighting must be auto, std, relative, estimated or none, not {weighting!r}",
            field="weighting",
        )
    g = np.abs(fd.response)
    if weighting in ("auto", "std"):
        if fd.std is not None:
            return 1.0 / fd.std, "std"
        if fd.coherence is not None:
            # the number of averages only scales all weights alike
            sig = estimate_noise(fd, n_averages=1.0, method="coherence").sigma
            return 1.0 / sig, "coherence"
        if weighting == "std":
            raise InvalidParameterError(
                "weighting 'std' needs a std or coherence column in the measurement", field="weighting"
            )
    if weighting in ("auto", "relative"):
        floor = RELATIVE_FLOOR * np.max(g, axis=1, keepdims=True)
        floor = np.where(floor > 0, floor, 1.0)
        return 1.0 / np.maximum(g, floor), "relative"
    if weighting == "estimated":
        return 1.0 / noise.sigma, "estimated"
    return np.ones(g.shape), "none"


def _grid(fd: FrequencyData, w: FloatArray) -> tuple[ComplexArray, FloatArray, list[str], list[str]]:
    outs, ins = list(fd.outputs), list(fd.inputs)
    Y = np.zeros((len(outs), len(ins), fd.points), dtype=np.complex128)
    W = np.zeros((len(outs), len(ins), fd.points))
    for k, (o, i) in enumerate(fd.channels):
        Y[outs.index(o), ins.index(i)] = fd.response[k]
        W[outs.index(o), ins.index(i)] = w[k]
    return Y, W, outs, ins


def _pole_table(A: FloatArray) -> tuple[dict[str, Any], ...]:
    lam = np.linalg.eigvals(A)
    pairs, reals = _split_poles(np.asarray(lam, dtype=np.complex128))
    rows: list[dict[str, Any]] = []
    wn, z = natural_frequency_damping(pairs)
    for a, b, p in zip(wn, z, pairs, strict=True):
        rows.append({"omega_n_rad_s": float(a), "zeta": float(b), "real": False,
                     "re": float(p.real), "im": float(p.imag)})
    for r in reals:
        rows.append({"omega_n_rad_s": float(abs(r)), "zeta": 1.0, "real": True, "re": float(r), "im": 0.0})
    rows.sort(key=lambda d: d["omega_n_rad_s"])
    return tuple(rows)


def _light_modes_left(
    fd: FrequencyData, resid: ComplexArray, sigma: FloatArray, band: tuple[float, float]
) -> list[tuple[float, float]]:
    """Lightly damped pairs in the residual that explain much of the excess misfit.

    Vector fitting of the residual with common poles (up to two pairs); a pair is
    reported when it lies in the band with zeta below LIGHT_MODE_ZETA and the fit of the
    residual removes at least LIGHT_MODE_SHARE of the misfit beyond the noise.
    """
    s = np.asarray(1j * fd.omega_rad_s, dtype=np.complex128)
    w = 1.0 / sigma
    before = 2.0 * float(np.sum(np.abs(resid * w) ** 2))
    excess = before - 2 * resid.size
    if excess <= 0:
        return []
    for n_poles in (4, 2):
        if 2 * resid.size <= 4 * n_poles * resid.shape[0]:
            continue
        try:
            pairs, reals, _ = vector_fit_poles(s, resid, w, n_poles, iterations=8)
            rc, rr = _vf_residues(s, resid, w, pairs, reals)
        except np.linalg.LinAlgError:
            continue
        phi = _vf_basis(s, pairs, reals)
        coef = np.empty((resid.shape[0], phi.shape[1]))
        coef[:, 0 : 2 * pairs.size : 2], coef[:, 1 : 2 * pairs.size : 2] = rc.real, rc.imag
        coef[:, 2 * pairs.size :] = rr
        after = 2.0 * float(np.sum(np.abs((resid - coef @ phi.T) * w) ** 2))
        if before - after < LIGHT_MODE_SHARE * excess:
            continue
        wn, zeta = natural_frequency_damping(pairs)
        found = [(float(a), float(z)) for a, z in zip(wn, zeta, strict=True)
                 if z < LIGHT_MODE_ZETA and band[0] <= a <= band[1]]
        if found:
            return sorted(found)
    return []


#: Response magnitudes the numerics handle without over- or underflow in |G|^2 sums.
MAGNITUDE_RANGE = (1e-100, 1e100)


def check_magnitudes(fd: FrequencyData) -> None:
    """Refuse a measurement that is zero everywhere or out of floating-point comfort."""
    gmax = float(np.max(np.abs(fd.response)))
    if gmax == 0.0:
        raise InvalidParameterError(
            "the measured response is zero on every chosen channel: there is nothing to identify", field="channels"
        )
    if not MAGNITUDE_RANGE[0] <= gmax <= MAGNITUDE_RANGE[1]:
        raise InvalidParameterError(
            f"the largest measured |G| is {gmax:.3g}; rescale the data (its units) into "
            f"[{MAGNITUDE_RANGE[0]:g}, {MAGNITUDE_RANGE[1]:g}]",
            field="channels",
        )


def pick_level(sets: Sequence[FrequencyData], level: float | None) -> FrequencyData:
    """The data set of one excitation level: the only one, or the one asked for.

    Raises
    ------
    InvalidParameterError
        Several levels and none chosen, or a level the measurement does not hold
        (``field="excitation_level"``).
    """
    if not sets:
        raise InvalidParameterError("the measurement holds no data set", field="excitation_level")
    levels = [fd.excitation_level for fd in sets]
    if level is None:
        if len(sets) == 1:
            return sets[0]
        raise InvalidParameterError(
            f"the measurement holds {len(sets)} excitation levels {levels}; choose one with excitation_level",
            field="excitation_level",
        )
    for fd in sets:
        if fd.excitation_level is not None and abs(fd.excitation_level - level) <= 1e-12 * max(1.0, abs(level)):
            return fd
    raise InvalidParameterError(
        f"excitation level {level:g} is not in the measurement; it has {levels}", field="excitation_level"
    )


def _weak_modes(
    fit: _Fit, fd: FrequencyData, outs: list[str], ins: list[str], sigma: FloatArray
) -> list[tuple[float, float, float]]:
    """Modes whose whole contribution on the measured channels is below WEAK_MODE_SHARE
    of the noise energy: ``(omega_n, zeta, share)`` each (zeta 1 for a real pole).

    The modal realisation is block diagonal, so each block's response is that mode's
    contribution; removing it without refitting the others is the most it can matter.
    """
    out: list[tuple[float, float, float]] = []
    noise_energy = float(np.sum(sigma**2))
    A, B, C = fit.A, fit.B, fit.C
    n = A.shape[0]
    rows = [outs.index(o) for o, _ in fd.channels]
    cols = [ins.index(i) for _, i in fd.channels]
    k = 0
    while k < n:
        size = 2 if k + 1 < n and (A[k, k + 1] != 0.0 or A[k + 1, k] != 0.0) else 1
        sl = slice(k, k + size)
        block = StateSpace.from_arrays(A[sl, sl], B[sl], C[:, sl])
        g = model_response_on_grid(block, fd.omega_rad_s)[rows, cols]  # (K, F)
        share = float(np.sum(np.abs(g) ** 2)) / noise_energy if noise_energy > 0 else math.inf
        if share < WEAK_MODE_SHARE:
            lam = np.linalg.eigvals(A[sl, sl])
            wn = float(np.abs(lam[0]))
            zeta = float(-lam[0].real / wn) if size == 2 else 1.0
            out.append((wn, zeta, share))
        k += size
    return out


def model_response_on_grid(sys: StateSpace, omega_rad_s: FloatArray) -> ComplexArray:
    """G(j omega) of ``sys``, (p, m, F), by the engine's evaluator."""
    return evaluator(sys).at(omega_rad_s)


def _check_request(order: int, max_order: int, relative_degree: int) -> None:
    """Refuse an order the request cannot have (``field="order"``)."""
    if not isinstance(order, int) or isinstance(order, bool):
        raise InvalidParameterError(f"order must be an integer or 'auto', not {order!r}", field="order")
    if order < 1:
        raise InvalidParameterError(f"order must be at least 1, got {order}", field="order")
    if order > max_order:
        raise InvalidParameterError(
            f"order {order} is above the limit of {max_order}", field="order"
        )
    if relative_degree == 2 and order < 2:
        raise InvalidParameterError("relative degree two needs order at least 2", field="order")


def _assemble_model(
    fit: _Fit, outs: list[str], ins: list[str], units: dict[str, str], velocity_outputs: bool
) -> StateSpace:
    C = fit.C
    names = list(outs)
    if velocity_outputs:
        C = np.vstack([C, C @ fit.A])
        names += [f"d{o}" for o in outs]
    return StateSpace.from_arrays(fit.A, fit.B, C, None, ins, names, units)


def _to_measured_outputs(sys: StateSpace) -> StateSpace:
    """Eq. (5.19): x = C_id x_id, so A = C A_id C^-1, B = C B_id, C = I."""
    n, p = sys.n_states, len(sys.outputs)
    if p != n:
        raise InvalidParameterError(
            f"the measured-output form (eq. 5.19) needs as many outputs as states; the model has "
            f"{n} states and {p} outputs ({list(sys.outputs)}); set the order to {p} or add "
            "velocity outputs",
            field="state_form",
        )
    cond = float(np.linalg.cond(sys.C))
    if not np.isfinite(cond) or cond > 1e10:
        raise InvalidParameterError(
            f"the output matrix is not invertible (condition number {cond:.3g}); the measured "
            "outputs do not determine the states, so the form of eq. 5.19 does not exist",
            field="state_form",
        )
    return sys.transform(sys.C, states=list(sys.outputs))


def _verify_realisation(sys: StateSpace, ref: StateSpace, fd: FrequencyData) -> None:
    """The transformed model must have the response of the untransformed one."""
    g1 = model_response_on(sys, fd)
    g0 = model_response_on(ref, fd)
    keep = ~np.all(np.isnan(g0), axis=1)
    err = float(np.max(np.abs(g1[keep] - g0[keep])))
    scale = float(np.max(np.abs(g0[keep])))
    if not err <= 1e-6 * scale:
        raise NotConvergedError(
            f"the state transformation changed the response by {err / scale:.2e} (relative); "
            "the model is too ill-conditioned for the requested state form",
            field="state_form",
        )


def identify(
    fd: FrequencyData,
    order: int | str,
    outputs: Sequence[str] | None = None,
    inputs: Sequence[str] | None = None,
    omega_min_rad_s: float | None = None,
    omega_max_rad_s: float | None = None,
    weighting: Weighting = "auto",
    state_form: StateForm = "modal",
    velocity_outputs: bool = False,
    relative_degree: int | None = None,
    max_order: int = DEFAULT_MAX_ORDER,
    criterion: Literal["bic", "aic"] = "bic",
    n_averages: float | None = None,
) -> IdentificationResult:
    """Identify a stable continuous-time state-space model from measured FRFs.

    Parameters
    ----------
    fd
        The measurement.
    order
        Number of states, or ``"auto"`` to try orders 1..``max_order`` and keep the
        lowest information criterion (fits stop once the criterion has risen for four
        orders past a fit at the noise floor).
    outputs, inputs
        Channels to fit (all measured ones when None). The model has these inputs and
        outputs; channels not measured are not fitted.
    omega_min_rad_s, omega_max_rad_s
        Band to fit (rad/s); the whole grid when None.
    weighting
        ``"auto"`` (std, else coherence, else relative), ``"std"`` (std or coherence
        column; refused without), ``"relative"`` (1 / max(|G|, 1 % of the channel's
        peak)) or ``"none"``.
    state_form
        ``"modal"`` or ``"measured_outputs"`` (eq. 5.19: states = outputs, C = I).
    velocity_outputs
        Add outputs ``d<name> = C A x`` for every fitted output; implies
        ``relative_degree=2``.
    relative_degree
        1 (strictly proper, the default) or 2 (C B = 0).
    max_order
        Largest order accepted (and tried by ``"auto"``).
    criterion
        ``"bic"`` or ``"aic"`` for automatic order.
    n_averages
        Averages behind a coherence column (>= 1), for the noise level.

    Returns
    -------
    IdentificationResult

    Raises
    ------
    InvalidParameterError
        Order below 1 or above ``max_order``, more parameters than data values, unknown
        weighting or state form, an impossible measured-output form (``field`` names it).
    UnknownChannelError
        Outputs or inputs not in the measurement.
    NotConvergedError
        When no candidate order could be fitted at all.

    References
    ----------
    Eq. (5.16)-(5.20) of the source; Gustavsen and Semlyen (1999); Gustavsen (2006).
    """
    # The matrices here are small (thousands x tens): a multi-threaded BLAS only adds
    # contention, measured 50x slower on this shared 2-core machine under load.
    with blas_threads():
        return _identify(
            fd, order, outputs, inputs, omega_min_rad_s, omega_max_rad_s, weighting, state_form,
            velocity_outputs, relative_degree, max_order, criterion, n_averages,
        )


def _identify(
    fd: FrequencyData,
    order: int | str,
    outputs: Sequence[str] | None,
    inputs: Sequence[str] | None,
    omega_min_rad_s: float | None,
    omega_max_rad_s: float | None,
    weighting: str,
    state_form: str,
    velocity_outputs: bool,
    relative_degree: int | None,
    max_order: int,
    criterion: str,
    n_averages: float | None,
) -> IdentificationResult:
    """See :func:`identify`: check the request, fit the order(s), warn, realise the state form."""
    t0 = time.perf_counter()
    rdeg = _check_options(state_form, criterion, relative_degree, velocity_outputs, max_order,
                          omega_min_rad_s, omega_max_rad_s, n_averages)
    sel = fd.select(outputs, inputs, omega_min_rad_s, omega_max_rad_s)
    check_magnitudes(sel)
    auto = isinstance(order, str)
    if auto and order != "auto":
        raise InvalidParameterError(f"order must be an integer or 'auto', not {order!r}", field="order")
    if not auto:
        _check_request(order, max_order, rdeg)  # type: ignore[arg-type]
    outs, ins = list(sel.outputs), list(sel.inputs)
    n_data = 2 * sel.response.size

    def n_params_for(n: int) -> int:
        return _n_params(n, len(outs), len(ins), rdeg)

    if not auto and n_params_for(int(order)) >= n_data:  # type: ignore[arg-type]
        raise InvalidParameterError(
            f"order {order} needs {n_params_for(int(order))} parameters but the data has only "  # type: ignore[arg-type]
            f"{n_data} real values (none left to judge the fit); lower the order or widen the band",
            field="order",
        )
    noise = estimate_noise(sel, n_averages=n_averages)
    w, used = _weights(sel, weighting, noise)
    Y, W, outs, ins = _grid(sel, w)
    s = np.asarray(1j * sel.omega_rad_s, dtype=np.complex128)
    band = (float(sel.omega_rad_s[0]), float(sel.omega_rad_s[-1]))
    _check_state_form(state_form, order, outs, velocity_outputs)
    # noise variance in the fit's own weighted units: the information criteria then
    # judge exactly the objective each candidate minimised
    kappa2 = float(np.mean((w * noise.sigma) ** 2))

    def run(n: int) -> _Trial:
        fit = _fit_order(s, Y, W, n, rdeg)
        sys = _assemble_model(fit, outs, ins, dict(sel.units), velocity_outputs)
        metrics = fit_metrics(sel, model_response_on(sys, sel), n_params=fit.n_params, noise=noise)
        chi2_w = 2.0 * fit.cost / kappa2
        return _Trial(n, fit, sys, metrics, chi2_w + 2.0 * fit.n_params, chi2_w + fit.n_params * math.log(n_data))

    candidates: list[Candidate] = []
    if auto:
        best = _search_orders(run, n_params_for, n_data, 2 if rdeg == 2 else 1, max_order, criterion, candidates)
    else:
        best = run(int(order))  # type: ignore[arg-type]
    fit, sys, metrics = best.fit, best.sys, best.metrics
    if not sys.is_stable():  # cannot happen by construction; checked, not assumed
        raise NotConvergedError("the identified model is unstable", field="order")
    poles = _pole_table(sys.A)
    warnings = _fit_warnings(best, poles, band, sel, noise, outs, ins)
    if state_form == "measured_outputs":
        modal = sys
        sys = _to_measured_outputs(sys)
        _verify_realisation(sys, modal, sel)
        metrics = fit_metrics(sel, model_response_on(sys, sel), n_params=fit.n_params, noise=noise)
    return IdentificationResult(
        model=sys, fit=metrics, order=best.order, poles=poles, n_params=fit.n_params, aic=best.aic, bic=best.bic,
        iterations=fit.iterations, converged=fit.converged, weighting=used, noise=noise,
        warnings=tuple(warnings), state_form=state_form, relative_degree=rdeg,
        band_rad_s=band, criterion=criterion, candidates=tuple(candidates),
        elapsed_s=time.perf_counter() - t0,
    )


def _check_options(state_form: str, criterion: str, relative_degree: int | None, velocity_outputs: bool,
                   max_order: int, omega_min_rad_s: float | None, omega_max_rad_s: float | None,
                   n_averages: float | None) -> int:
    """Refuse bad options (naming the field); the relative degree to fit (1, or 2 with velocity outputs)."""
    if state_form not in ("modal", "measured_outputs"):
        raise InvalidParameterError(
            f"state_form must be modal or measured_outputs, not {state_form!r}", field="state_form"
        )
    if criterion not in ("bic", "aic"):
        raise InvalidParameterError(f"criterion must be bic or aic, not {criterion!r}", field="criterion")
    if relative_degree is None:
        relative_degree = 2 if velocity_outputs else 1
    if relative_degree not in (1, 2):
        raise InvalidParameterError("relative_degree must be 1 or 2", field="relative_degree")
    if velocity_outputs and relative_degree != 2:
        raise InvalidParameterError(
            "velocity outputs C A x need relative degree two (C B = 0)", field="relative_degree"
        )
    if not isinstance(max_order, int) or max_order < 1:
        raise InvalidParameterError("max_order must be a positive integer", field="max_order")
    for name, v in (("omega_min_rad_s", omega_min_rad_s), ("omega_max_rad_s", omega_max_rad_s)):
        if v is not None and not math.isfinite(v):
            raise InvalidParameterError(f"{name} must be finite", field=name)
    if omega_min_rad_s is not None and omega_max_rad_s is not None and omega_max_rad_s <= omega_min_rad_s:
        raise InvalidParameterError("omega_max_rad_s must be greater than omega_min_rad_s", field="omega_max_rad_s")
    if n_averages is not None and not (math.isfinite(n_averages) and n_averages >= 1):
        # a count of averaged spectra; below one (e.g. 1e-320) the noise level sqrt(1/n) overflows
        raise InvalidParameterError(f"n_averages must be a number of averages >= 1, got {n_averages:g}",
                                    field="n_averages")
    return relative_degree


def _n_params(n: int, p: int, m: int, relative_degree: int) -> int:
    """Real parameters of an order-n fit of p outputs and m inputs (poles, then the linear residues)."""
    small = min(p, m)
    n_c, n_r = n // 2, n % 2
    n_lin = 2 * n_c + n_r
    theta = 2 * n_c + n_r + (2 * n_c + n_r) * (small - 1)
    lin = max(p, m) * (n_lin - (min(small, n_lin) if relative_degree == 2 else 0))
    return theta + lin


def _check_state_form(state_form: str, order: int | str, outs: Sequence[str], velocity_outputs: bool) -> None:
    """Velocity outputs must not clash with measured ones; the measured-output form fixes the order."""
    if velocity_outputs:
        clash = [f"d{o}" for o in outs if f"d{o}" in outs]
        if clash:
            raise InvalidParameterError(
                f"the measurement already has {clash}: fit those as measured outputs instead of adding "
                "velocity outputs",
                field="velocity_outputs",
            )
    if state_form != "measured_outputs":
        return
    n_out_model = len(outs) * (2 if velocity_outputs else 1)
    if isinstance(order, str):
        raise InvalidParameterError(
            f"the measured-output form (eq. 5.19) fixes the order to the number of outputs "
            f"({n_out_model}); give that order instead of 'auto'",
            field="state_form",
        )
    if order != n_out_model:
        raise InvalidParameterError(
            f"the measured-output form (eq. 5.19) needs as many states as outputs: order {order} "
            f"but {n_out_model} outputs ({', '.join(outs)}{' and their velocities' if velocity_outputs else ''})",
            field="state_form",
        )


@dataclass(frozen=True)
class _Trial:
    """One fitted order with its metrics and information criteria."""

    order: int
    fit: _Fit
    sys: StateSpace
    metrics: FitMetrics
    aic: float
    bic: float


def _search_orders(run: Callable[[int], _Trial], n_params_for: Callable[[int], int], n_data: int, lowest: int,
                   max_order: int, criterion: str, candidates: list[Candidate]) -> _Trial:
    """Order 'auto': fit increasing orders, keep the lowest criterion, stop past the noise floor.

    Every order tried is appended to ``candidates`` (with its error when it failed).
    """
    best: tuple[float, _Trial] | None = None
    rising = 0
    for n in range(lowest, max_order + 1):
        if n_params_for(n) >= n_data:
            break
        try:
            trial = run(n)
        except (NotConvergedError, np.linalg.LinAlgError) as exc:
            candidates.append(Candidate(n, n_params_for(n), math.nan, None, None, None, False, str(exc)))
            continue
        crit = trial.bic if criterion == "bic" else trial.aic
        candidates.append(Candidate(n, trial.fit.n_params, trial.metrics.nrmse, trial.metrics.chi2_per_dof,
                                    trial.aic, trial.bic, trial.fit.converged))
        if best is None or crit < best[0]:
            best = (crit, trial)
            rising = 0
        else:
            rising += 1
        # stop once the criterion has risen for AUTO_PATIENCE orders past a fit that
        # reaches the noise floor: further orders only fit noise
        floor = best[1].metrics.chi2_per_dof
        if rising >= AUTO_PATIENCE and floor is not None and floor < AUTO_FLOOR_CHI2:
            break
    if best is None:
        raise NotConvergedError(
            "no candidate order could be fitted: " + "; ".join(c.error or "" for c in candidates),
            field="order",
        )
    return best[1]


def _fit_warnings(best: _Trial, poles: Sequence[Mapping[str, Any]], band: tuple[float, float], sel: FrequencyData,
                  noise: NoiseEstimate, outs: list[str], ins: list[str]) -> list[str]:
    """What the fit report warns about: no convergence, poles out of band, misfit, weak poles, noise."""
    fit, sys, metrics = best.fit, best.sys, best.metrics
    warnings: list[str] = []
    if not fit.converged:
        warnings.append(f"the nonlinear refinement did not converge ({fit.message}); treat the fit with care")
    for row in poles:
        if not (band[0] <= row["omega_n_rad_s"] <= band[1]):
            kind = "real pole" if row["real"] else f"pole pair (zeta {row['zeta']:.3g})"
            warnings.append(
                f"{kind} at {row['omega_n_rad_s']:.4g} rad/s lies outside the fitted band "
                f"[{band[0]:.4g}, {band[1]:.4g}] rad/s; the data cannot pin it, it only shapes "
                "the response inside the band"
            )
    if metrics.chi2_per_dof is not None and metrics.chi2_per_dof > CHI2_WARN:
        warnings.append(
            f"the misfit is {math.sqrt(metrics.chi2_per_dof):.3g} times the noise level "
            f"(chi2 per degree of freedom {metrics.chi2_per_dof:.3g}); the model does not explain "
            "all the structure in the data"
        )
        g_model = model_response_on(sys, sel)
        for wn, zeta in _light_modes_left(sel, sel.response - g_model, noise.sigma, band):
            warnings.append(
                f"a lightly damped mode near {wn:.4g} rad/s (zeta about {zeta:.2g}) is left in the "
                f"residual: the data holds more modes than order {best.order} covers"
            )
    for wn, zeta, share in _weak_modes(fit, sel, outs, ins, noise.sigma):
        kind = f"real pole at {wn:.4g} rad/s" if zeta >= 1.0 else f"pair at {wn:.4g} rad/s (zeta {zeta:.2g})"
        warnings.append(
            f"the {kind} carries {100 * share:.2g} % of the noise energy: the data hardly support it; it may "
            "be spurious (a pole fitting local structure such as an anti-resonance), try a lower order"
        )
    if noise.level > NOISE_WARN:
        warnings.append(
            f"the noise is {noise.level:.2g} of the response (relative RMS): the data hold little to identify, "
            "and the model mostly reflects the noise"
        )
    return warnings
