"""Measured data for the diagnosis tests, made from known models with known effects.

The "truth" responses are computed here independently of the diagnosis code: with
python-control's state-space evaluation (not app.engine.core.frequency) and effects written
out as their transfer functions, and complex Gaussian noise of a stated standard
deviation added.
"""

from __future__ import annotations

import json
from importlib import resources

import control
import numpy as np

from app.engine.core.fdata import FrequencyData
from app.engine.core.statespace import StateSpace

OMEGA = np.geomspace(20.0, 3000.0, 600)
CHANNELS = (("y_a", "u"), ("y_a", "w"), ("y_t", "u"), ("y_t", "w"))


def eq520() -> StateSpace:
    """The identified 4-state model of eq. (5.20), C = I, inputs (u, w)."""
    # the published models as shipped with the package (a copy of shared/reference's file)
    d = json.loads(resources.files("app.data").joinpath("published_models.json").read_text())["eq_5_20_identified"]
    B = np.column_stack([d["B_u"], d["B_w"]])
    return StateSpace.from_arrays(d["A"], B, np.eye(4), inputs=["u", "w"],
                                  outputs=["y_a", "y_t", "dy_a", "dy_t"])


def response_control(sys: StateSpace, omega: np.ndarray) -> np.ndarray:
    """(p, m, F) frequency response by python-control (independent of the engine)."""
    cs = control.ss(sys.A, sys.B, sys.C, sys.D)
    resp = cs(1j * omega)  # (p, m, F)
    return np.asarray(resp, dtype=np.complex128).reshape(sys.C.shape[0], sys.B.shape[1], omega.size)


def channel_matrix(sys: StateSpace, omega: np.ndarray, channels=CHANNELS) -> np.ndarray:
    g = response_control(sys, omega)
    return np.array([g[sys.outputs.index(o), sys.inputs.index(i)] for o, i in channels])


def noisy(G: np.ndarray, rng: np.random.Generator, rel: float = 0.01, floor_rel: float = 0.002
          ) -> tuple[np.ndarray, np.ndarray]:
    """Add complex Gaussian noise: sigma = rel |G| + floor_rel * max|G| per channel."""
    sigma = rel * np.abs(G) + floor_rel * np.max(np.abs(G), axis=1, keepdims=True)
    n = sigma / np.sqrt(2.0) * (rng.standard_normal(G.shape) + 1j * rng.standard_normal(G.shape))
    return G + n, sigma


def measurement(G_true: np.ndarray, seed: int, with_std: bool = True, omega: np.ndarray = OMEGA,
                channels=CHANNELS, level: float | None = None, rel: float = 0.01) -> FrequencyData:
    rng = np.random.default_rng(seed)
    Gm, sigma = noisy(G_true, rng, rel=rel)
    return FrequencyData(omega, tuple(channels), Gm, std=sigma if with_std else None, excitation_level=level)


def add_mode(sys: StateSpace, omega_rad_s: float, zeta: float, b: np.ndarray, c: np.ndarray) -> StateSpace:
    """``sys`` plus a physical second-order mode q'' + 2 zeta w q' + w^2 q = b.u, y += c q."""
    n = sys.n_states
    A = np.zeros((n + 2, n + 2))
    A[:n, :n] = sys.A
    A[n:, n:] = [[0.0, 1.0], [-omega_rad_s**2, -2 * zeta * omega_rad_s]]
    B = np.vstack([sys.B, np.zeros((1, sys.B.shape[1])), np.atleast_2d(b)])
    C = np.hstack([sys.C, np.column_stack([c, np.zeros_like(c)])])
    return StateSpace.from_arrays(A, B, C, sys.D, sys.inputs, sys.outputs, sys.units)


def shifted_mode_response(sys: StateSpace, mode_index: int, omega_rad_s: float, zeta: float,
                          omega: np.ndarray = OMEGA, channels=CHANNELS) -> np.ndarray:
    """The response of ``sys`` with oscillatory mode ``mode_index`` (counted from the lowest
    natural frequency) moved to a new pole, its residues kept: the definition of a mode
    shift, written as the modal sum of section 5.4.1 around python-control's response."""
    lam, V = np.linalg.eig(sys.A)
    W = np.linalg.inv(V)
    upper = [k for k in np.argsort(np.abs(lam)) if lam[k].imag > 0]
    k = upper[mode_index]
    new = complex(-zeta * omega_rad_s, omega_rad_s * np.sqrt(1 - zeta**2))
    s = 1j * omega
    G = channel_matrix(sys, omega, channels)
    for row, (o, i) in enumerate(channels):
        R = (sys.C[sys.outputs.index(o)] @ V[:, k]) * (W[k] @ sys.B[:, sys.inputs.index(i)])
        G[row] += (R / (s - new) + np.conj(R) / (s - np.conj(new))
                   - R / (s - lam[k]) - np.conj(R) / (s - np.conj(lam[k])))
    return G
