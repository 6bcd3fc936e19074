"""The augmented model: the accepted effects as dynamics (issue 6, step 6).

``augmented = Out o (Plant + Modes) o In``, series connections of

* **In**: per model input, ``gain * 1 / (1 + s / omega_b) * Pade(tau)`` (input gain,
  actuator lag as one extra state, the delay as a Pade approximant of stated order);
* **Plant**: the model (a rebuilt rig for ``parameter_error``) with every
  ``mode_shift`` applied as ``A' = A + 2 Re(delta v w^T)`` (eigenvalue moved by delta,
  eigenvectors and residues kept; modal form of section 5.4.1, eq. 5.11) and every
  ``unmodeled_mode`` added in parallel as a two-state real block with rank-one
  residue ``c b^T``;
* **Out**: per model output, ``gain * 1 / (1 + s / omega_b)`` (sensor gain and lag).

The plant's states come first so that state names of a measured-output model
(eq. 5.13/5.19, C = I) keep their positions. The exact delays are kept beside the
state space for frequency-domain use (:meth:`AugmentedModel.frequency_response`),
and the realisation is checked against the fitted response before it is returned.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from app.engine.core.errors import InvalidParameterError, NotConvergedError
from app.engine.core.frequency import evaluator
from app.engine.core.statespace import ComplexArray, FloatArray, StateSpace
from app.engine.diagnose.base import Effect, response_of
from app.engine.diagnose.modes import pole
from app.engine.diagnose.residual import Shared

DEFAULT_PADE_ORDER = 4
#: Effects that have a linear state-space realisation.
REALISABLE = {"time_delay", "actuator_lag", "sensor_lag", "input_gain", "sensor_gain",
              "unmodeled_mode", "mode_shift", "parameter_error", "mode_participation"}

Mats = tuple[FloatArray, FloatArray, FloatArray, FloatArray]


@dataclass(frozen=True)
class AugmentedModel:
    """The model with the diagnosed effects.

    Attributes
    ----------
    model
        State space with every effect as dynamics (delays as Pade approximants): for
        b_max, root loci and synthesis unchanged.
    delay_free
        The same without the delays' Pade states.
    input_delays_s
        Exact delay of each model input, s (the frequency-domain truth).
    pade_order
        Order of each Pade approximant.
    pade_max_phase_error_deg
        Largest phase error of the Pade approximants over the measured band.
    left_out
        Labels of effects with no linear realisation (a level-dependent mode).
    """

    model: StateSpace
    delay_free: StateSpace
    input_delays_s: dict[str, float]
    pade_order: int
    pade_max_phase_error_deg: float
    left_out: tuple[str, ...] = field(default_factory=tuple)

    def frequency_response(self, omega_rad_s: npt.ArrayLike) -> ComplexArray:
        """Exact G(j omega), shape (p, m, F): the delay-free model times the exact delays."""
        w = np.atleast_1d(np.asarray(omega_rad_s, dtype=np.float64))
        g = evaluator(self.delay_free).at(w)
        for i, name in enumerate(self.delay_free.inputs):
            tau = self.input_delays_s.get(name, 0.0)
            if tau:
                g[:, i, :] *= np.exp(-1j * w * tau)[None, :]
        return g

    def to_dict(self) -> dict[str, Any]:
        return {
            "model": self.model.to_dict(), "input_delays_s": dict(self.input_delays_s),
            "pade_order": self.pade_order, "pade_max_phase_error_deg": self.pade_max_phase_error_deg,
            "n_states": self.model.n_states, "left_out": list(self.left_out),
        }


def _series(first: Mats, second: Mats, second_states_first: bool) -> Mats:
    """``second o first`` (first acts on the input), states ordered as asked."""
    A1, B1, C1, D1 = first
    A2, B2, C2, D2 = second
    n1, n2 = A1.shape[0], A2.shape[0]
    if second_states_first:
        A = np.block([[A2, B2 @ C1], [np.zeros((n1, n2)), A1]])
        B = np.vstack([B2 @ D1, B1])
        C = np.hstack([C2, D2 @ C1])
    else:
        A = np.block([[A1, np.zeros((n1, n2))], [B2 @ C1, A2]])
        B = np.vstack([B1, B2 @ D1])
        C = np.hstack([D2 @ C1, C2])
    return A, B, C, D2 @ D1


def _siso_chain(gain: float, wb: float | None, tau: float, order: int) -> Mats:
    """``gain / (1 + s / wb) * Pade_order(tau)`` as a SISO state space (no states if trivial)."""
    A = np.zeros((0, 0))
    B = np.zeros((0, 1))
    C = np.zeros((1, 0))
    D = np.array([[gain]])
    sys: Mats = (A, B, C, D)
    if wb is not None:
        sys = _series(sys, (np.array([[-wb]]), np.array([[wb]]), np.array([[1.0]]), np.array([[0.0]])), False)
    if tau > 0:
        sys = _series(sys, _pade_ss(tau, order), False)
    return sys


def _pade_ss(tau: float, order: int) -> Mats:
    """Controllable-canonical realisation of the [order/order] Pade approximant of exp(-s tau)."""
    import control

    num, den = control.pade(tau, order)
    num = np.asarray(num, dtype=np.float64) / den[0]
    den = np.asarray(den, dtype=np.float64) / den[0]
    n = den.size - 1
    A = np.zeros((n, n))
    A[0, :] = -den[1:]
    A[1:, :-1] = np.eye(n - 1)
    B = np.zeros((n, 1))
    B[0, 0] = 1.0
    d = num[0]
    C = (num[1:] - d * den[1:]).reshape(1, n)
    return A, B, C, np.array([[d]])


def _bank(chains: Sequence[Mats]) -> Mats:
    """Block-diagonal MIMO from SISO chains."""
    ns = [c[0].shape[0] for c in chains]
    n = sum(ns)
    k = len(chains)
    A = np.zeros((n, n))
    B = np.zeros((n, k))
    C = np.zeros((k, n))
    D = np.zeros((k, k))
    o = 0
    for j, (a, b, c, d) in enumerate(chains):
        m = a.shape[0]
        A[o : o + m, o : o + m] = a
        B[o : o + m, j : j + 1] = b
        C[j : j + 1, o : o + m] = c
        D[j, j] = d[0, 0]
        o += m
    return A, B, C, D


def pade_phase_error_deg(tau: float, order: int, omega: FloatArray) -> float:
    """Largest phase error (degrees) of the Pade approximant of exp(-s tau) on ``omega``
    (its magnitude is exactly one: numerator and denominator mirror each other)."""
    import control

    num, den = control.pade(tau, order)
    s = 1j * np.asarray(omega, dtype=np.float64)
    g = np.polyval(num, s) / np.polyval(den, s)
    err = np.angle(g * np.exp(s * tau))
    return float(np.degrees(np.max(np.abs(err)))) if s.size else 0.0


def augment(
    model: StateSpace,
    effects: Sequence[Effect],
    sh: Shared,
    pade_order: int = DEFAULT_PADE_ORDER,
) -> AugmentedModel:
    """Build and verify the augmented model of ``model`` with ``effects`` (fitted on ``sh``).

    Raises
    ------
    InvalidParameterError
        For a Pade order outside 1..10 (``field="pade_order"``).
    NotConvergedError
        When the realisation does not reproduce the fitted response (never expected).
    """
    if not 1 <= int(pade_order) <= 10:
        raise InvalidParameterError("pade_order must lie in 1..10", field="pade_order")
    left_out = tuple(e.label for e in effects if e.kind not in REALISABLE)
    real = [e for e in effects if e.kind in REALISABLE]
    from app.engine.diagnose.physical import rebuilt_model

    # every parameter error at once: the rig rebuilt with all of them (their changes do not add)
    base = rebuilt_model(real) or model
    (A, B, C, D), states = _with_modes(base, real, sh)
    # input and output chains
    in_gain = {i: 1.0 for i in base.inputs}
    in_wb: dict[str, float | None] = {i: None for i in base.inputs}
    tau: dict[str, float] = {i: 0.0 for i in base.inputs}
    out_gain = {o: 1.0 for o in base.outputs}
    out_wb: dict[str, float | None] = {o: None for o in base.outputs}
    for e in real:
        th = e.theta
        if e.kind == "input_gain":
            in_gain[e.target["input"]] *= th[0]
        elif e.kind == "sensor_gain":
            out_gain[e.target["output"]] *= th[0]
        elif e.kind == "actuator_lag":
            in_wb[e.target["input"]] = float(np.exp(th[0]))
        elif e.kind == "sensor_lag":
            out_wb[e.target["output"]] = float(np.exp(th[0]))
        elif e.kind == "time_delay":
            targets = [e.target["input"]] if "input" in e.target else list(sh.inputs)
            for i in targets:
                tau[i] += th[0]
    if sum(1 for e in real if e.kind == "actuator_lag") > len({e.target.get("input") for e in real if e.kind == "actuator_lag"}):
        raise InvalidParameterError("two lags on one input cannot be realised as one", field="effects")

    def build(with_delay: bool) -> StateSpace:
        ins = _bank([_siso_chain(in_gain[i], in_wb[i], tau[i] if with_delay else 0.0, pade_order) for i in base.inputs])
        outs = _bank([_siso_chain(out_gain[o], out_wb[o], 0.0, pade_order) for o in base.outputs])
        plant: Mats = (A, B, C, D)
        pi = _series(ins, plant, second_states_first=True)
        full = _series(pi, outs, second_states_first=False)
        names = list(states)
        for i in base.inputs:
            n_lag = 1 if in_wb[i] is not None else 0
            n_pade = pade_order if (with_delay and tau[i] > 0) else 0
            names += [f"lag_{i}"] * n_lag + [f"pade_{i}_{k + 1}" for k in range(n_pade)]
        for o in base.outputs:
            if out_wb[o] is not None:
                names.append(f"lag_{o}")
        names = _unique(names)
        return StateSpace.from_arrays(full[0], full[1], full[2], full[3], base.inputs, base.outputs, base.units, names)

    delay_free = build(False)
    with_delay = build(True) if any(v > 0 for v in tau.values()) else delay_free
    negative = [i for i, v in tau.items() if v < 0]
    if negative:
        raise InvalidParameterError(f"a negative delay on {negative} cannot be realised", field="effects")
    omega_band = np.unique(sh.omega_rad_s)
    perr = max((pade_phase_error_deg(v, pade_order, omega_band) for v in tau.values() if v > 0), default=0.0)
    aug = AugmentedModel(with_delay, delay_free, {i: float(v) for i, v in tau.items() if v > 0},
                         int(pade_order), perr, left_out)
    _verify(aug, real, sh)
    return aug


def _with_modes(base: StateSpace, real: Sequence[Effect], sh: Shared) -> tuple[Mats, list[str]]:
    """The model's matrices with the shifted modes moved (a rank-two change of A per pair) and each
    unmodelled mode appended as a real 2-state block; the state names."""
    A = np.array(base.A, dtype=np.float64)
    B = np.array(base.B, dtype=np.float64)
    C = np.array(base.C, dtype=np.float64)
    D = np.array(base.D, dtype=np.float64)
    shifts = [e for e in real if e.kind == "mode_shift"]
    if shifts:
        lam, V = np.linalg.eig(A)
        W = np.linalg.inv(V)
        dA = np.zeros_like(A, dtype=np.complex128)
        for e in shifts:
            k = int(np.argmin(np.abs(lam - e.data["lam"])))
            delta = pole(float(e.theta[0]), float(e.theta[1])) - lam[k]
            dA += delta * np.outer(V[:, k], W[k, :])
        A = A + 2.0 * dA.real
    states = list(base.states) if base.states is not None else [f"x{k + 1}" for k in range(base.n_states)]
    p, m = C.shape[0], B.shape[1]
    n_modes = 0
    for e in real:
        if e.kind != "mode_participation":
            continue
        from app.engine.diagnose.participation import realise

        C, Am, Bm, Cm = realise(A, B, C, base.outputs, base.inputs, e)
        A, B, C = _append_block(A, B, C, Am, Bm, Cm)
        n_modes += 1
        states += [f"mode{n_modes}_re", f"mode{n_modes}_im"]
    for e in real:
        if e.kind != "unmodeled_mode":
            continue
        from app.engine.diagnose.modes import _unpack  # the mode's own parametrisation

        w, z, c, b = _unpack(e, np.asarray(e.theta, dtype=np.float64))
        lam_m = pole(w, z)
        cm = np.zeros(p, dtype=np.complex128)
        bm = np.zeros(m, dtype=np.complex128)
        for oi, o in enumerate(e.data["outputs"]):
            cm[base.output_index(o)] = c[oi] / sh.factor
        for ii, i in enumerate(e.data["inputs"]):
            bm[base.input_index(i)] = b[ii]
        Am = np.array([[lam_m.real, -lam_m.imag], [lam_m.imag, lam_m.real]])
        Bm = np.vstack([bm.real, bm.imag])
        Cm = np.column_stack([2.0 * cm.real, -2.0 * cm.imag])
        A, B, C = _append_block(A, B, C, Am, Bm, Cm)
        n_modes += 1
        states += [f"mode{n_modes}_re", f"mode{n_modes}_im"]
    return (A, B, C, D), states


def _append_block(A: FloatArray, B: FloatArray, C: FloatArray, Am: FloatArray, Bm: FloatArray,
                  Cm: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """A with the block Am on its diagonal, B with Bm's rows below, C with Cm's columns right."""
    n, k = A.shape[0], Am.shape[0]
    return (np.block([[A, np.zeros((n, k))], [np.zeros((k, n)), Am]]), np.vstack([B, Bm]), np.hstack([C, Cm]))


def _unique(names: list[str]) -> list[str]:
    seen: dict[str, int] = {}
    out = []
    for n in names:
        if n in seen:
            seen[n] += 1
            out.append(f"{n}_{seen[n]}")
        else:
            seen[n] = 0
            out.append(n)
    return out


def _verify(aug: AugmentedModel, effects: Sequence[Effect], sh: Shared) -> None:
    """The exact-delay realisation must reproduce the fitted correction of the response."""
    fitted = response_of(effects, sh) / sh.factor
    got = np.empty(sh.n, dtype=np.complex128)
    for lev in range(len(sh.levels)):
        m = sh.level_idx == lev
        w = np.unique(sh.omega_rad_s[m])
        g = aug.frequency_response(w)
        pos = np.searchsorted(w, sh.omega_rad_s[m])
        o = [aug.delay_free.output_index(x) for x in sh.outputs]
        i = [aug.delay_free.input_index(x) for x in sh.inputs]
        got[m] = g[np.array(o)[sh.out_idx[m]], np.array(i)[sh.in_idx[m]], pos]
    scale = float(np.max(np.abs(fitted)))
    err = float(np.max(np.abs(got - fitted)))
    if not np.isfinite(err) or err > 1e-6 * scale:
        raise NotConvergedError(
            f"the augmented state space departs from the fitted response by {err / scale:.3g} (relative); "
            "it is not returned", field="effects",
        )
