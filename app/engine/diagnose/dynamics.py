"""Neglected actuator and sensor dynamics and calibration errors (issue 6).

* ``input_gain`` / ``sensor_gain``: a constant real ratio on one input's column or one
  output's row (an amplifier or sensor calibration error); the least-squares gain
  has a closed form.
* ``actuator_lag`` / ``sensor_lag``: a first-order low-pass ``1 / (1 + s / omega_b)``
  on one column or row (amplifier bandwidth, eddy-current lag in a voice-coil or
  magnetic actuator, a sensor's anti-alias filter): a roll-off and a phase lag shared
  by that column or row. The seed lists "neglected dynamics of actuators and drives"
  among the suspects of Figure 5.12 (end of section 5.4).

In the augmented state space a gain is a scaling and a lag is one extra state.
"""

from __future__ import annotations

import numpy as np

from app.engine.core.statespace import FloatArray
from app.engine.diagnose.base import Components, Effect, Kind, Parts, register
from app.engine.diagnose.residual import Shared

#: Gains outside [1 / GAIN_LIMIT, GAIN_LIMIT] in magnitude are not calibration errors.
GAIN_LIMIT = 5.0


def _mask(eff: Effect, sh: Shared) -> np.ndarray:
    if "input" in eff.target:
        return sh.in_idx == sh.inputs.index(eff.target["input"])
    return sh.out_idx == sh.outputs.index(eff.target["output"])


def _side(eff: Effect) -> str:
    return "input" if "input" in eff.target else "output"


class _Gain(Kind):
    def components(self, eff: Effect, theta: FloatArray, sh: Shared) -> Components:
        f = np.where(_mask(eff, sh), theta[0], 1.0).astype(np.complex128)
        return Components(in_mult=f) if _side(eff) == "input" else Components(out_mult=f)

    def bounds(self, eff: Effect, sh: Shared) -> tuple[FloatArray, FloatArray]:
        return np.array([-10.0 * GAIN_LIMIT]), np.array([10.0 * GAIN_LIMIT])

    def parameters(self, eff: Effect, theta: FloatArray) -> dict[str, float]:
        side = _side(eff)
        return {side: eff.target[side], "gain": float(theta[0])}  # type: ignore[dict-item]

    def plausibility(self, eff: Effect, sh: Shared) -> str | None:
        g = abs(eff.theta[0])
        if g > GAIN_LIMIT or g < 1.0 / GAIN_LIMIT:
            return f"gain {eff.theta[0]:.3g} is outside [1/{GAIN_LIMIT:g}, {GAIN_LIMIT:g}]: not a calibration error"
        return None

    def evidence(self, eff: Effect, sh: Shared) -> str:
        side = _side(eff)
        where = "column" if side == "input" else "row"
        g = eff.theta[0]
        pol = "; the sign is reversed (check the polarity)" if g < 0 else ""
        return (f"{side} {eff.target[side]}'s {where} of G_meas is {g:.4g} times the model's at every "
                f"frequency: a calibration error of {100 * (g - 1):+.3g} %{pol}")


class InputGain(_Gain):
    kind = "input_gain"


class SensorGain(_Gain):
    kind = "sensor_gain"


def _lag(s: np.ndarray, wb: float) -> np.ndarray:
    return 1.0 / (1.0 + s / wb)


class _Lag(Kind):
    def components(self, eff: Effect, theta: FloatArray, sh: Shared) -> Components:
        f = np.where(_mask(eff, sh), _lag(sh.s, float(np.exp(theta[0]))), 1.0 + 0j)
        return Components(in_mult=f) if _side(eff) == "input" else Components(out_mult=f)

    def bounds(self, eff: Effect, sh: Shared) -> tuple[FloatArray, FloatArray]:
        lo, hi = float(sh.omega_rad_s.min()), float(sh.omega_rad_s.max())
        return np.array([np.log(lo / 100.0)]), np.array([np.log(hi * 1000.0)])

    def parameters(self, eff: Effect, theta: FloatArray) -> dict[str, float]:
        side = _side(eff)
        return {side: eff.target[side], "bandwidth_rad_s": float(np.exp(theta[0]))}  # type: ignore[dict-item]

    def plausibility(self, eff: Effect, sh: Shared) -> str | None:
        wb = float(np.exp(eff.theta[0]))
        lo, hi = float(sh.omega_rad_s.min()), float(sh.omega_rad_s.max())
        if wb < lo / 10.0:
            return (f"bandwidth {wb:.3g} rad/s lies a decade below the measured band ({lo:.3g} rad/s): "
                    "not a lag the data can tell from an integrator")
        if wb > 100.0 * hi:
            return (f"bandwidth {wb:.3g} rad/s lies two decades above the measured band ({hi:.3g} rad/s): "
                    "not identifiable")
        return None

    def evidence(self, eff: Effect, sh: Shared) -> str:
        side = _side(eff)
        where = "column" if side == "input" else "row"
        wb = float(np.exp(eff.theta[0]))
        what = "actuator or amplifier" if side == "input" else "sensor or filter"
        return (f"{side} {eff.target[side]}'s {where} rolls off with a shared first-order phase lag "
                f"(45 degrees at {wb:.4g} rad/s): {what} dynamics with bandwidth {wb:.4g} rad/s")


class ActuatorLag(_Lag):
    kind = "actuator_lag"


class SensorLag(_Lag):
    kind = "sensor_lag"


for _k in (InputGain(), SensorGain(), ActuatorLag(), SensorLag()):
    register(_k)


def propose_gain(sh: Shared, parts: Parts, kind: str, target: dict[str, str]) -> Effect:
    """The least-squares gain on one column or row, in closed form."""
    eff = Effect(kind, dict(target), (1.0,))
    m = _mask(eff, sh)
    G = parts.response(sh.G0)[m]
    w = 1.0 / sh.sigma[m] ** 2
    den = float(np.sum(w * np.abs(G) ** 2))
    g = float(np.sum(w * (np.conj(G) * sh.Gm[m]).real) / den) if den > 0 else 1.0
    return eff.with_theta([float(np.clip(g, -10 * GAIN_LIMIT, 10 * GAIN_LIMIT))])


def propose_lag(sh: Shared, parts: Parts, kind: str, target: dict[str, str]) -> Effect:
    """A lag's bandwidth from a scan over four decades around the measured band."""
    eff = Effect(kind, dict(target), (0.0,))
    m = _mask(eff, sh)
    G = parts.response(sh.G0)[m]
    gm, sig, s = sh.Gm[m], sh.sigma[m], sh.s[m]
    lo, hi = float(sh.omega_rad_s.min()), float(sh.omega_rad_s.max())
    best, best_chi = np.log(hi), np.inf
    for wb in np.geomspace(lo / 10.0, hi * 100.0, 61):
        r = (gm - G * _lag(s, wb)) / sig
        chi = float(np.sum(r.real**2 + r.imag**2))
        if chi < best_chi:
            best, best_chi = float(np.log(wb)), chi
    return eff.with_theta([best])
