"""Discrete-time controllers for the rig's real-time computer, and the sampled loop.

A controller ``dxk/dt = Ak xk + Bk y``, ``u = Ck xk + Dk y`` (the convention of
:class:`app.engine.synthesis.verify.Controller`) runs on the target at a fixed sample
time T as

    u[k] = Cd x[k] + Dd y[k],    x[k+1] = Ad x[k] + Bd y[k].

Methods (Franklin, Powell and Workman 1998, sections 6.3 and 6.4.1):

* ``zoh``: exact for a piecewise-constant input, ``[[Ad, Bd], [0, I]] = expm([[Ak, Bk],
  [0, 0]] T)``, ``Cd = Ck``, ``Dd = Dk``;
* ``tustin``: the bilinear map s = (2/T)(z - 1)/(z + 1), with ``Q = (I - Ak T/2)^-1``:
  ``Ad = Q (I + Ak T/2)``, ``Bd = Q Bk T``, ``Cd = Ck Q``, ``Dd = Dk + Ck Q Bk T/2``;
* ``prewarp``: Tustin with s = (w0 / tan(w0 T/2))(z - 1)/(z + 1), i.e. Tustin with the
  warped sample time ``T_w = 2 tan(w0 T/2) / w0``: the discrete response equals the
  continuous one exactly at ``prewarp_rad_s`` = w0.

The *sampled loop* (:func:`sampled_loop`) closes the discrete controller around the
plant sampled with a zero-order hold (exact at the sample instants), with the control
computed from y[k] applied at the next sample instant (one sample of computation
delay), and the cutting force also held over each sample. Its b_max is Tlusty's limit
of the discrete cutting channel, ``-1 / (2 min Re G_d(e^{j omega T}))`` over
0 < omega <= pi/T: the characteristic equation of regenerative chatter sampled at T is
``1 + K b (1 - z^-N) G_d(z) = 0`` with |z^-N| = 1 on the unit circle, so the argument of
the continuous case (:mod:`app.engine.stability.bmax`) carries over. As T -> 0,
G_d(e^{j omega T}) -> G(j omega) and the sampled b_max approaches the continuous one
(the error is of order T: the hold and the delay add a phase lag of 1.5 omega T).

References
----------
Franklin, G. F., Powell, J. D. and Workman, M. L. (1998), *Digital Control of Dynamic
Systems*, 3rd ed., Addison-Wesley, ch. 6.
Astrom, K. J. and Wittenmark, B. (1997), *Computer-Controlled Systems*, 3rd ed., ch. 2
(sampling a continuous system with a zero-order hold) and ch. 8 (Tustin, prewarping).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np
import numpy.typing as npt
import scipy.linalg
import scipy.optimize

from app.engine.core.errors import (
    DimensionMismatchError,
    EngineError,
    InvalidParameterError,
    NonFiniteError,
    NotConvergedError,
    UnknownChannelError,
    UnstableModelError,
)
from app.engine.core.statespace import StateSpace
from app.engine.stability.bmax import (
    NoStabilityLimitError,
    b_max,
    force_per_length_unit,
    omega_grid,
)

FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex128]

METHODS = ("tustin", "zoh", "prewarp")
#: Relative tolerance in omega of a refined minimum of Re G_d.
OMEGA_RTOL = 1e-10
#: Largest condition number of the eigenvector matrix for the modal evaluation of G_d.
MODAL_COND_MAX = 1e8


@dataclass(frozen=True)
class DiscreteController:
    """``u[k] = C x[k] + D y[k]``, ``x[k+1] = A x[k] + B y[k]`` at ``sample_time_s``.

    Attributes
    ----------
    A, B, C, D
        (nk, nk), (nk, ny), (nu, nk), (nu, ny) float64; nk = 0 for a static gain.
    sample_time_s
        T, s.
    method
        ``tustin``, ``zoh`` or ``prewarp``.
    prewarp_rad_s
        w0 of the ``prewarp`` method, rad/s, else None.
    inputs, outputs
        Names of y (the measurements the controller reads) and u (what it commands).
    """

    A: FloatArray
    B: FloatArray
    C: FloatArray
    D: FloatArray
    sample_time_s: float
    method: str
    prewarp_rad_s: float | None
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]

    @property
    def order(self) -> int:
        return int(self.A.shape[0])

    def poles(self) -> ComplexArray:
        """Eigenvalues of Ad (z-plane), sorted by |ln z| / T."""
        if self.order == 0:
            return np.zeros(0, dtype=np.complex128)
        z = np.asarray(np.linalg.eigvals(self.A), dtype=np.complex128)
        return z[np.argsort(np.abs(np.log(np.where(z == 0, 1e-300, z))), kind="stable")]

    def simulate(self, y: npt.ArrayLike, x0: npt.ArrayLike | None = None) -> FloatArray:
        """The controller outputs u[0..N-1] for the inputs y[0..N-1] ((N, ny) array), from x0 (zero).

        The reference the generated C code is tested against.
        """
        ys = np.asarray(y, dtype=np.float64)
        if ys.ndim == 1:
            ys = ys[:, None]
        if ys.ndim != 2 or ys.shape[1] != len(self.inputs):
            raise DimensionMismatchError(f"y must be (N, {len(self.inputs)}), got {ys.shape}", field="y")
        x = np.zeros(self.order) if x0 is None else np.asarray(x0, dtype=np.float64).copy()
        u = np.empty((ys.shape[0], len(self.outputs)))
        for k in range(ys.shape[0]):
            u[k] = self.C @ x + self.D @ ys[k]
            x = self.A @ x + self.B @ ys[k]
        return u

    def frequency_response(self, omega_rad_s: npt.ArrayLike) -> ComplexArray:
        """(nu, ny, F) C (zI - A)^-1 B + D at z = exp(j omega T)."""
        w = np.atleast_1d(np.asarray(omega_rad_s, dtype=np.float64))
        out = np.empty((len(self.outputs), len(self.inputs), w.size), dtype=np.complex128)
        eye = np.eye(self.order)
        for k, om in enumerate(w):
            z = np.exp(1j * om * self.sample_time_s)
            out[:, :, k] = self.D + (self.C @ np.linalg.solve(z * eye - self.A, self.B) if self.order else 0.0)
        return out

    def to_dict(self) -> dict[str, Any]:
        return {
            "A": self.A.tolist(), "B": self.B.tolist(), "C": self.C.tolist(), "D": self.D.tolist(),
            "sample_time_s": self.sample_time_s, "method": self.method, "prewarp_rad_s": self.prewarp_rad_s,
            "inputs": list(self.inputs), "outputs": list(self.outputs),
        }

    def mat_variables(self) -> dict[str, Any]:
        """Variables of the ``.mat`` file (``ss(A, B, C, D, Ts)`` in MATLAB)."""
        def cell(names: Sequence[str]) -> np.ndarray:
            out = np.empty((len(names), 1), dtype=object)
            for k, n in enumerate(names):
                out[k, 0] = n
            return out

        return {
            "A": self.A, "B": self.B, "C": self.C, "D": self.D, "Ts": self.sample_time_s, "method": self.method,
            "prewarp_rad_s": np.nan if self.prewarp_rad_s is None else self.prewarp_rad_s,
            "inputs": cell(self.inputs), "outputs": cell(self.outputs),
        }


def _matrix(name: str, value: Any, rows: int | None, cols: int | None) -> FloatArray:
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise DimensionMismatchError(f"{name} must be a matrix of numbers", field=f"controller.{name}") from None
    if arr.size == 0:
        arr = arr.reshape(rows or 0, cols or 0)
    if arr.ndim != 2:
        raise DimensionMismatchError(f"{name} must be 2-D, got {arr.ndim}-D", field=f"controller.{name}")
    if (rows is not None and arr.shape[0] != rows) or (cols is not None and arr.shape[1] != cols):
        raise DimensionMismatchError(f"{name} is {arr.shape[0]}x{arr.shape[1]}, expected {rows}x{cols}",
                                     field=f"controller.{name}")
    if not np.all(np.isfinite(arr)):
        raise NonFiniteError(f"{name} entries must be finite", field=f"controller.{name}")
    return arr


def continuous_controller(data: dict[str, Any]) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray,
                                                          tuple[str, ...], tuple[str, ...]]:
    """(Ak, Bk, Ck, Dk, inputs, outputs) from ``{"K"}`` (static) or ``{"A", "B", "C", "D"}``, with names.

    The shape of ``GET /api/v1/controllers/{id}``'s ``controller``.
    """
    inputs = tuple(str(n) for n in data.get("inputs") or ())
    outputs = tuple(str(n) for n in data.get("outputs") or ())
    if "K" in data:
        D = _matrix("K", data["K"], len(outputs) or None, len(inputs) or None)
        nu, ny = D.shape
        A, B, C = np.zeros((0, 0)), np.zeros((0, ny)), np.zeros((nu, 0))
    else:
        for key in ("A", "B", "C", "D"):
            if key not in data:
                raise DimensionMismatchError(f"the controller needs {key} (or a static gain K)",
                                             field=f"controller.{key}")
        A = _matrix("A", data["A"], None, None)
        if A.shape[0] != A.shape[1]:
            raise DimensionMismatchError("A must be square", field="controller.A")
        n = A.shape[0]
        B = _matrix("B", data["B"], n, None)
        C = _matrix("C", data["C"], None, n)
        D = _matrix("D", data["D"], C.shape[0], B.shape[1])
        nu, ny = D.shape
    inputs = inputs or tuple(f"y{k + 1}" for k in range(ny))
    outputs = outputs or tuple(f"u{k + 1}" for k in range(nu))
    if len(inputs) != ny or len(outputs) != nu:
        raise DimensionMismatchError(f"the controller has {ny} inputs and {nu} outputs but {len(inputs)} and "
                                     f"{len(outputs)} names", field="controller.inputs")
    return A, B, C, D, inputs, outputs


def _check_sample(sample_time_s: float, method: str, prewarp_rad_s: float | None) -> None:
    if not isinstance(sample_time_s, (int, float)) or not math.isfinite(sample_time_s):
        raise NonFiniteError("sample_time_s must be a finite number of seconds", field="sample_time_s")
    if not sample_time_s > 0:
        raise InvalidParameterError(f"sample_time_s must be > 0, got {sample_time_s:g}", field="sample_time_s")
    if method not in METHODS:
        raise InvalidParameterError(f"method must be one of {list(METHODS)}, not {method!r}", field="method")
    if method == "prewarp":
        if prewarp_rad_s is None:
            raise InvalidParameterError("the prewarp method needs prewarp_rad_s", field="prewarp_rad_s")
        if not math.isfinite(prewarp_rad_s) or not 0 < prewarp_rad_s < math.pi / sample_time_s:
            raise InvalidParameterError(
                f"prewarp_rad_s must lie in (0, pi / sample_time_s) = (0, {math.pi / sample_time_s:.6g}) rad/s, "
                f"below the Nyquist frequency; got {prewarp_rad_s:g}", field="prewarp_rad_s")
    elif prewarp_rad_s is not None:
        raise InvalidParameterError(f"prewarp_rad_s applies to the prewarp method only, not {method}",
                                    field="prewarp_rad_s")


def discretize(
    A: npt.ArrayLike, B: npt.ArrayLike, C: npt.ArrayLike, D: npt.ArrayLike, sample_time_s: float,
    method: str = "tustin", prewarp_rad_s: float | None = None,
    inputs: Sequence[str] | None = None, outputs: Sequence[str] | None = None,
) -> DiscreteController:
    """The discrete-time equivalent of a continuous controller (module docstring for the formulas).

    Parameters
    ----------
    A, B, C, D
        The continuous controller, (nk, nk), (nk, ny), (nu, nk), (nu, ny); nk may be 0.
    sample_time_s
        T, s (> 0).
    method
        ``tustin`` (default), ``zoh`` or ``prewarp``.
    prewarp_rad_s
        w0 for ``prewarp``, in (0, pi/T).
    inputs, outputs
        Names of y and u.

    Raises
    ------
    InvalidParameterError
        T <= 0, an unknown method, a prewarp frequency missing, at or above Nyquist, or
        given to another method; Tustin at a T where I - A T/2 is singular (a
        controller pole at 2/T).
    """
    _check_sample(sample_time_s, method, prewarp_rad_s)
    Ak, Bk, Ck, Dk = (np.asarray(M, dtype=np.float64) for M in (A, B, C, D))
    n = Ak.shape[0]
    nu, ny = Dk.shape
    T = float(sample_time_s)
    if n == 0:
        Ad, Bd, Cd, Dd = np.zeros((0, 0)), np.zeros((0, ny)), np.zeros((nu, 0)), Dk.copy()
    elif method == "zoh":
        M = np.zeros((n + ny, n + ny))
        M[:n, :n], M[:n, n:] = Ak * T, Bk * T
        E = scipy.linalg.expm(M)
        Ad, Bd, Cd, Dd = E[:n, :n], E[:n, n:], Ck.copy(), Dk.copy()
    else:
        w0 = float(prewarp_rad_s) if prewarp_rad_s is not None else 0.0
        Tw = T if method == "tustin" else 2.0 * math.tan(w0 * T / 2.0) / w0
        M = np.eye(n) - Ak * (Tw / 2.0)
        if np.linalg.cond(M) > 1e12:
            raise InvalidParameterError(
                f"Tustin is singular at this sample time: the controller has a pole at 2/T = {2 / Tw:.6g} rad/s",
                field="sample_time_s")
        Q = np.linalg.inv(M)
        Ad = Q @ (np.eye(n) + Ak * (Tw / 2.0))
        Bd = Q @ Bk * Tw
        Cd = Ck @ Q
        Dd = Dk + Ck @ Q @ Bk * (Tw / 2.0)
    for name, arr in (("A", Ad), ("B", Bd), ("C", Cd), ("D", Dd)):
        if not np.all(np.isfinite(arr)):
            raise NonFiniteError(f"the discrete {name} overflows at sample_time_s = {T:g}", field="sample_time_s")
    ins = tuple(inputs) if inputs is not None else tuple(f"y{k + 1}" for k in range(ny))
    outs = tuple(outputs) if outputs is not None else tuple(f"u{k + 1}" for k in range(nu))
    return DiscreteController(Ad, Bd, Cd, Dd, T, method, prewarp_rad_s, ins, outs)


def zoh_plant(A: FloatArray, B: FloatArray, T: float) -> tuple[FloatArray, FloatArray]:
    """(Phi, Gamma) = (e^{A T}, int_0^T e^{A s} ds B): the plant sampled with a zero-order hold."""
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A * T, B * T
    E = scipy.linalg.expm(M)
    return E[:n, :n], E[:n, n:]


@dataclass(frozen=True)
class SampledLoop:
    """The discrete controller closed around the zero-order-hold sampled plant.

    Attributes
    ----------
    A, B, C, D
        The discrete closed loop from the cutting force w[k] to the tool output y_t[k];
        state ``[x; xk; u_held]`` (plant, controller, the control held over the sample).
    poles
        Eigenvalues of A (z-plane).
    spectral_radius
        max |z|; stable when < 1.
    delay_samples
        Samples between reading y[k] and applying the u computed from it (1: the
        computation delay of a real-time target; 0: instantaneous).
    """

    A: FloatArray
    B: FloatArray
    C: FloatArray
    D: FloatArray
    sample_time_s: float
    poles: ComplexArray
    spectral_radius: float
    delay_samples: int
    units: dict[str, str]
    output: str
    input: str

    @property
    def stable(self) -> bool:
        return bool(self.spectral_radius < 1.0)

    def response(self, omega_rad_s: npt.ArrayLike) -> ComplexArray:
        """G_d(e^{j omega T}) of the cutting channel by direct solves, (F,) complex."""
        w = np.atleast_1d(np.asarray(omega_rad_s, dtype=np.float64))
        n = self.A.shape[0]
        out = np.empty(w.size, dtype=np.complex128)
        for k, om in enumerate(w):
            z = np.exp(1j * om * self.sample_time_s)
            out[k] = (self.C @ np.linalg.solve(z * np.eye(n) - self.A, self.B))[0, 0] + self.D[0, 0]
        return out

    @cached_property
    def _modal(self) -> tuple[ComplexArray, ComplexArray] | None:
        """(eigenvalues, residues) of the cutting channel when the eigenvectors are well conditioned."""
        lam, V = np.linalg.eig(self.A)
        if not np.all(np.isfinite(V)) or np.linalg.cond(V) > MODAL_COND_MAX:
            return None
        res = (self.C @ V)[0] * np.linalg.solve(V, self.B.astype(np.complex128))[:, 0]
        return np.asarray(lam, dtype=np.complex128), np.asarray(res, dtype=np.complex128)

    def fast_response(self, omega_rad_s: npt.ArrayLike) -> ComplexArray:
        """G_d(e^{j omega T}) by the modal sum (direct solves when the eigenvectors are ill-conditioned)."""
        modal = self._modal
        if modal is None:
            return self.response(omega_rad_s)
        lam, res = modal
        w = np.atleast_1d(np.asarray(omega_rad_s, dtype=np.float64))
        z = np.exp(1j * w * self.sample_time_s)
        return np.asarray((res[None, :] / (z[:, None] - lam[None, :])).sum(axis=1) + self.D[0, 0],
                          dtype=np.complex128)


def sampled_loop(
    sys: StateSpace, ctrl: DiscreteController, cutting_output: str = "y_t", cutting_input: str = "w",
    delay_samples: int = 1,
) -> SampledLoop:
    """Close ``ctrl`` around ``sys`` sampled with a zero-order hold at ``ctrl.sample_time_s``.

    ``sys`` has the controller's outputs among its inputs (the control u) and its
    inputs among its outputs (the measurements y), and the cutting channel
    ``cutting_input`` -> ``cutting_output``.

    Raises
    ------
    UnknownChannelError
        A controller channel or the cutting channel the model does not have
        (``field="model"`` / ``"cutting_output"`` / ``"cutting_input"``).
    InvalidParameterError
        ``delay_samples`` not 0 or 1; an ill-posed loop without delay.
    """
    if delay_samples not in (0, 1):
        raise InvalidParameterError("delay_samples must be 0 or 1", field="delay_samples")
    for n in ctrl.outputs:
        if n not in sys.inputs:
            raise UnknownChannelError(f"the controller commands {n!r}, which is not an input of the model "
                                      f"{list(sys.inputs)}", field="model")
    for n in ctrl.inputs:
        if n not in sys.outputs:
            raise UnknownChannelError(f"the controller reads {n!r}, which is not an output of the model "
                                      f"{list(sys.outputs)}", field="model")
    if cutting_output not in sys.outputs:
        raise UnknownChannelError(f"cutting_output {cutting_output!r} is not an output of the model "
                                  f"{list(sys.outputs)}", field="cutting_output")
    if cutting_input not in sys.inputs:
        raise UnknownChannelError(f"cutting_input {cutting_input!r} is not an input of the model "
                                  f"{list(sys.inputs)}", field="cutting_input")
    if cutting_input in ctrl.outputs:
        raise InvalidParameterError("the cutting input cannot also be the control", field="cutting_input")
    iu = [sys.inputs.index(n) for n in ctrl.outputs]
    iw = sys.inputs.index(cutting_input)
    iy = [sys.outputs.index(n) for n in ctrl.inputs]
    ic = sys.outputs.index(cutting_output)
    T = ctrl.sample_time_s
    A = np.asarray(sys.A)
    Phi, Gam = zoh_plant(A, np.asarray(sys.B)[:, iu + [iw]], T)
    Gu, Gw = Gam[:, : len(iu)], Gam[:, len(iu):]
    Cy, Dyu, Dyw = sys.C[iy], sys.D[np.ix_(iy, iu)], sys.D[iy][:, [iw]]
    Cc, Dcu, Dcw = sys.C[[ic]], sys.D[[ic]][:, iu], sys.D[[ic]][:, [iw]]
    n, nk, nu = A.shape[0], ctrl.order, len(iu)
    Ad, Bd, Cd, Dd = ctrl.A, ctrl.B, ctrl.C, ctrl.D
    if delay_samples == 1:
        Acl = np.block([
            [Phi, np.zeros((n, nk)), Gu],
            [Bd @ Cy, Ad, Bd @ Dyu],
            [Dd @ Cy, Cd, Dd @ Dyu],
        ])
        Bcl = np.vstack([Gw, Bd @ Dyw, Dd @ Dyw])
        Ccl = np.hstack([Cc, np.zeros((1, nk)), Dcu])
        Dcl = Dcw.copy()
    else:
        M = np.eye(nu) - Dd @ Dyu
        if np.linalg.cond(M) > 1e12:
            raise InvalidParameterError("the loop without delay is ill-posed (I - Dd Dyu singular)",
                                        field="delay_samples")
        Mi = np.linalg.inv(M)
        Ux, Uk, Uw = Mi @ Dd @ Cy, Mi @ Cd, Mi @ Dd @ Dyw   # u = Ux x + Uk xk + Uw w
        Acl = np.block([[Phi + Gu @ Ux, Gu @ Uk], [Bd @ (Cy + Dyu @ Ux), Ad + Bd @ Dyu @ Uk]])
        Bcl = np.vstack([Gw + Gu @ Uw, Bd @ (Dyw + Dyu @ Uw)])
        Ccl = np.hstack([Cc + Dcu @ Ux, Dcu @ Uk])
        Dcl = Dcw + Dcu @ Uw
    if not all(np.all(np.isfinite(M_)) for M_ in (Acl, Bcl, Ccl, Dcl)):
        raise NonFiniteError("the sampled loop overflows", field="sample_time_s")
    poles = np.asarray(np.linalg.eigvals(Acl), dtype=np.complex128)
    return SampledLoop(Acl, Bcl, Ccl, Dcl, T, poles, float(np.max(np.abs(poles))), delay_samples,
                       dict(sys.units), cutting_output, cutting_input)


@dataclass(frozen=True)
class SampledBMax:
    """b_max of the sampled loop's cutting channel (``-1 / (2 min Re G_d)``)."""

    b_max: float
    b_max_unit: str
    chatter_frequency_rad_s: float
    min_real_part: float
    nyquist_rad_s: float

    def to_dict(self) -> dict[str, Any]:
        return {"b_max": self.b_max, "b_max_unit": self.b_max_unit,
                "chatter_frequency_rad_s": self.chatter_frequency_rad_s, "min_real_part": self.min_real_part,
                "nyquist_rad_s": self.nyquist_rad_s}


def sampled_b_max(loop: SampledLoop) -> SampledBMax:
    """Tlusty's limit of the sampled cutting channel over 0 < omega <= pi/T.

    The grid is placed by the loop's poles mapped to the s-plane (s = ln z / T) with
    :func:`app.engine.stability.bmax.omega_grid`, cut at Nyquist and filled uniformly;
    every local minimum of Re G_d on it is refined by a bounded scalar search to
    ``OMEGA_RTOL`` on the modal sum (direct solves when the eigenvectors are
    ill-conditioned), and the minimum is re-evaluated by a direct solve, which must agree
    to 1e-8 of max |G_d|.

    Raises
    ------
    UnstableModelError
        The sampled loop is unstable (``field="sample_time_s"``): b_max needs a stable loop.
    NoStabilityLimitError
        Re G_d is never negative.
    NotConvergedError
        The modal and the direct evaluation disagree at the minimum.
    """
    if not loop.stable:
        raise UnstableModelError(
            f"the sampled loop is unstable (largest |z| = {loop.spectral_radius:.6g} >= 1) at sample_time_s = "
            f"{loop.sample_time_s:g}; b_max needs a stable loop", field="sample_time_s")
    T = loop.sample_time_s
    nyq = math.pi / T
    z = loop.poles[np.abs(loop.poles) > 1e-300]
    s = np.log(z) / T
    grid = omega_grid(s[np.isfinite(s)]) if s.size else np.zeros(0)
    grid = np.concatenate([grid[(grid > 0) & (grid < nyq)], np.linspace(nyq / 2000.0, nyq, 2000)])
    grid = np.unique(grid)
    re = loop.fast_response(grid).real
    cand = [k for k in range(grid.size)
            if (k == 0 or re[k] <= re[k - 1]) and (k == grid.size - 1 or re[k] <= re[k + 1])]
    best_w, best_v = float(grid[int(np.argmin(re))]), float(np.min(re))
    for k in cand:
        lo, hi = float(grid[max(k - 1, 0)]), float(grid[min(k + 1, grid.size - 1)])
        if hi <= lo:
            continue
        r = scipy.optimize.minimize_scalar(
            lambda om: float(loop.fast_response([om]).real[0]), bounds=(lo, hi), method="bounded",
            options={"xatol": OMEGA_RTOL * hi})
        if r.fun < best_v:
            best_w, best_v = float(r.x), float(r.fun)
    scale = float(np.max(np.abs(loop.fast_response(grid))))
    # the minimum by a direct solve: the modal sum must agree with it
    direct = float(loop.response([best_w]).real[0])
    if abs(direct - best_v) > 1e-8 * max(scale, 1e-300):
        raise NotConvergedError(
            f"the modal and the direct evaluation of Re G_d disagree at {best_w:.6g} rad/s ({best_v:.6g} vs "
            f"{direct:.6g}); the sampled loop is too ill-conditioned", field="sample_time_s")
    best_v = direct
    if not best_v < -1e-14 * max(scale, 1e-300):
        raise NoStabilityLimitError(
            f"Re G_d of the sampled loop is never negative (minimum {best_v:.6g}); no chatter limit", field="output")
    if not math.isfinite(best_v):
        raise NotConvergedError("the sampled loop's response is not finite", field="sample_time_s")
    return SampledBMax(-1.0 / (2.0 * best_v), force_per_length_unit(loop.units), best_w, best_v, nyq)


def continuous_b_max(
    sys: StateSpace, A: FloatArray, B: FloatArray, C: FloatArray, D: FloatArray,
    inputs: Sequence[str], outputs: Sequence[str], cutting_output: str = "y_t", cutting_input: str = "w",
) -> float | None:
    """b_max of the continuous loop (the reference the sampled one approaches); None without a limit."""
    iu = [sys.inputs.index(n) for n in outputs]
    iy = [sys.outputs.index(n) for n in inputs]
    iw, ic = sys.inputs.index(cutting_input), sys.outputs.index(cutting_output)
    Bu, Bw = sys.B[:, iu], sys.B[:, [iw]]
    Cy, Dyu, Dyw = sys.C[iy], sys.D[np.ix_(iy, iu)], sys.D[iy][:, [iw]]
    Cc, Dcu, Dcw = sys.C[[ic]], sys.D[[ic]][:, iu], sys.D[[ic]][:, [iw]]
    Mi = np.linalg.inv(np.eye(len(iu)) - D @ Dyu)
    Ux, Uk, Uw = Mi @ D @ Cy, Mi @ C, Mi @ D @ Dyw
    Acl = np.block([[sys.A + Bu @ Ux, Bu @ Uk], [B @ (Cy + Dyu @ Ux), A + B @ Dyu @ Uk]])
    Bcl = np.vstack([Bw + Bu @ Uw, B @ (Dyw + Dyu @ Uw)])
    Ccl = np.hstack([Cc + Dcu @ Ux, Dcu @ Uk])
    Dcl = Dcw + Dcu @ Uw
    cl = StateSpace.from_arrays(Acl, Bcl, Ccl, Dcl, inputs=["w"], outputs=["y_t"], units=sys.units)
    try:
        return float(b_max(cl, "y_t", "w").b_max)
    except NoStabilityLimitError:
        return None


def pole_list(z: ComplexArray, T: float) -> list[dict[str, float | None]]:
    """z-plane poles with |z| and the s-plane equivalent ln(z)/T (omega_n, zeta)."""
    out = []
    order = np.argsort([abs(np.log(p)) if p != 0 else math.inf for p in z], kind="stable")
    for p in np.asarray(z)[order]:
        s = complex(np.log(p)) / T if p != 0 else complex(-math.inf, 0.0)
        wn = abs(s) if math.isfinite(s.real) else math.inf
        out.append({"real": float(p.real), "imag": float(p.imag), "abs": float(abs(p)),
                    "omega_n_rad_s": float(wn) if math.isfinite(wn) else None,
                    "zeta": float(-s.real / wn) if math.isfinite(wn) and wn > 0 else None})
    return out


def discretization_report(
    controller: dict[str, Any], sample_time_s: float, method: str = "tustin", prewarp_rad_s: float | None = None,
    model: StateSpace | None = None, cutting_output: str = "y_t", cutting_input: str = "w",
    delay_samples: int = 1, prefix: str = "hilstab_ctrl",
) -> tuple[dict[str, Any], DiscreteController]:
    """Discretise a controller and report what the real-time target needs (the API's and the CLI's answer).

    Parameters
    ----------
    controller
        ``{"K"}`` or ``{"A", "B", "C", "D"}`` with ``inputs`` (y) and ``outputs`` (u), the
        ``controller`` of ``GET /api/v1/controllers/{id}``.
    sample_time_s, method, prewarp_rad_s
        See :func:`discretize`.
    model
        The continuous plant for the sampled loop (None: no closed-loop figures).
    cutting_output, cutting_input, delay_samples
        See :func:`sampled_loop`.
    prefix
        C identifier prefix of the generated code.

    Returns
    -------
    (dict, DiscreteController)
        ``{"sample_time_s", "method", "prewarp_rad_s", "controller" (the discrete matrices),
        "poles", "controller_stable", "closed_loop" (or None), "code"}`` and the controller.
    """
    from app.engine.synthesis.ccode import c_code

    A, B, C, D, ins, outs = continuous_controller(controller)
    dc = discretize(A, B, C, D, sample_time_s, method, prewarp_rad_s, ins, outs)
    poles = dc.poles()
    closed: dict[str, Any] | None = None
    if model is not None:
        loop = sampled_loop(model, dc, cutting_output, cutting_input, delay_samples)
        closed = {
            "delay_samples": loop.delay_samples, "stable": loop.stable, "spectral_radius": loop.spectral_radius,
            "poles": pole_list(loop.poles, loop.sample_time_s), "output": cutting_output, "input": cutting_input,
            "b_max": None, "b_max_unit": force_per_length_unit(dict(model.units)), "chatter_frequency_rad_s": None,
            "nyquist_rad_s": math.pi / loop.sample_time_s, "b_max_continuous": None, "b_max_relative_change": None,
            "note": None,
        }
        if loop.stable:
            try:
                sb = sampled_b_max(loop)
                closed.update(b_max=sb.b_max, chatter_frequency_rad_s=sb.chatter_frequency_rad_s)
            except NoStabilityLimitError:
                closed["note"] = "Re G_d is never negative: no chatter limit at this sample time"
        else:
            closed["note"] = (f"the sampled loop is unstable (largest |z| = {loop.spectral_radius:.6g}); "
                              "shorten the sample time")
        try:
            closed["b_max_continuous"] = continuous_b_max(model, A, B, C, D, ins, outs, cutting_output, cutting_input)
        except EngineError as exc:  # an unstable continuous loop has no b_max either; say so
            closed["note"] = ((closed["note"] + "; ") if closed["note"] else "") + f"continuous loop: {exc.detail}"
        if closed["b_max"] is not None and closed["b_max_continuous"]:
            closed["b_max_relative_change"] = closed["b_max"] / closed["b_max_continuous"] - 1.0
    report = {
        "sample_time_s": dc.sample_time_s, "method": dc.method, "prewarp_rad_s": dc.prewarp_rad_s,
        "controller": dc.to_dict(), "poles": pole_list(poles, dc.sample_time_s),
        "controller_stable": bool(poles.size == 0 or np.max(np.abs(poles)) < 1.0),
        "closed_loop": closed, "code": c_code(dc, prefix).to_dict(),
    }
    return report, dc
