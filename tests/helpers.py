"""Models for tests, built so that the answers are known independently."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from app.engine.core.statespace import StateSpace


def lightly_damped(
    n_modes: int, seed: int = 0, omega_range_rad_s: tuple[float, float] = (50.0, 5000.0),
    zeta_range: tuple[float, float] = (0.002, 0.05), n_inputs: int = 2, n_outputs: int = 2,
) -> StateSpace:
    """A well-conditioned dense model with ``n_modes`` lightly damped modes (2 n_modes states).

    Each mode is the block [[0, wn], [-wn, -2 zeta wn]] (states y and dy/dt / wn), whose
    eigenvalues -zeta wn +- j wn sqrt(1 - zeta^2) are the poles and whose eigenvectors are
    nearly orthogonal; an orthogonal similarity then fills the matrix without spoiling the
    conditioning. Returns the model and keeps the exact poles in ``states`` order-free form
    (see :func:`exact_poles`).
    """
    rng = np.random.default_rng(seed)
    wn, zeta = _modes(n_modes, seed, omega_range_rad_s, zeta_range)
    n = 2 * n_modes
    A = np.zeros((n, n))
    for k in range(n_modes):
        A[2 * k, 2 * k + 1] = wn[k]
        A[2 * k + 1, 2 * k] = -wn[k]
        A[2 * k + 1, 2 * k + 1] = -2 * zeta[k] * wn[k]
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    A = Q @ A @ Q.T
    B = Q @ rng.standard_normal((n, n_inputs))
    C = rng.standard_normal((n_outputs, n)) @ Q.T
    inputs = ["u", "w"][:n_inputs] if n_inputs <= 2 else [f"u{i + 1}" for i in range(n_inputs)]
    outputs = ["y_a", "y_t"][:n_outputs] if n_outputs <= 2 else [f"y{i + 1}" for i in range(n_outputs)]
    return StateSpace.from_arrays(A, B, C, None, inputs, outputs, {"length": "mm"})


def _modes(n_modes: int, seed: int, omega_range: tuple[float, float], zeta_range: tuple[float, float]):
    rng = np.random.default_rng(seed + 1_000_003)
    wn = np.sort(rng.uniform(*omega_range, n_modes))
    zeta = rng.uniform(*zeta_range, n_modes)
    return wn, zeta


def exact_poles(n_modes: int, seed: int = 0, omega_range_rad_s: tuple[float, float] = (50.0, 5000.0),
                zeta_range: tuple[float, float] = (0.002, 0.05)) -> np.ndarray:
    """The poles of :func:`lightly_damped` with the same arguments, from the mode parameters."""
    wn, zeta = _modes(n_modes, seed, omega_range_rad_s, zeta_range)
    wd = wn * np.sqrt(1 - zeta**2)
    return np.concatenate([-zeta * wn + 1j * wd, -zeta * wn - 1j * wd])


#: The shipped copy of ../shared/reference/published_models.json (identical; checked by
#: tests/api/test_seed.py). Use it in tests: a fresh clone elsewhere has no ../shared.
PUBLISHED_MODELS = Path(__file__).resolve().parents[1] / "app" / "data" / "published_models.json"


def published_models() -> dict[str, Any]:
    """The published 4-state models (eq. 5.14, eq. 5.20) and figures, as in the shared reference."""
    data: dict[str, Any] = json.loads(PUBLISHED_MODELS.read_text(encoding="utf-8"))
    return data


def small_rig_doc(**over: Any) -> dict[str, Any]:
    """A three-segment, 10-element rig document with a PD actuator and a cancelled one:
    small enough to check by hand and fast to build and calibrate. ``over`` replaces
    top-level keys."""
    doc: dict[str, Any] = {
        "name": "small",
        "materials": {"steel": {"E_Pa": 2.1e11, "density_kg_per_m3": 7850.0},
                      "al": {"E_Pa": 7.0e10, "density_kg_per_m3": 2700.0}},
        "segments": [
            {"part": "base", "symbol": "a", "length_m": 0.03, "elements": 3, "material": "al",
             "section": {"b_m": 0.003, "h_m": 0.03, "bending_side": "b"}},
            {"part": "body", "symbol": "b", "length_m": 0.2, "elements": 4, "material": "steel",
             "section": {"b_m": 0.04, "h_m": 0.04, "bending_side": "b"}},
            {"part": "tool", "symbol": "c", "length_m": 0.05, "elements": 3, "material": "steel",
             "section": {"area_m2": 4e-4, "I_m4": 2e-9}},
        ],
        "damping": {"type": "modal", "modes": [{"mode": 1, "zeta": 0.02}], "other_zeta": 0.01},
        "actuators": [
            {"name": "a1", "input": "u", "position": {"distance_m": 0.13}, "ks_N_per_m": 2e4,
             "controller": "pd", "kp_N_per_m": 6e4, "kd_Ns_per_m": 30.0, "tau_D_s": 2e-4},
            {"name": "a2", "input": "w", "position": {"node": 11}, "controller": "cancelled", "tau_D_s": 2e-4},
        ],
        "sensors": [
            {"output": "y_a", "position": {"distance_m": 0.13}, "quantity": "displacement"},
            {"output": "y_t", "position": {"node": 11}, "quantity": "displacement"},
            {"output": "dy_a", "position": {"distance_m": 0.13}, "quantity": "velocity"},
            {"output": "dy_t", "position": {"node": 11}, "quantity": "velocity"},
        ],
        "mode_criterion": {"base_parts": ["base"], "tool_parts": ["tool"]},
    }
    doc.update(over)
    return doc


#: The two-mode 2x2 rig-like system the identification API and CLI tests measure.
TWO_MODE_WN_RAD_S = [204.0, 546.0]
TWO_MODE_ZETA = [0.17, 0.011]


def two_mode_truth() -> StateSpace:
    """Two modes (204 and 546 rad/s) from u, w to y_a, y_t with rank-one residues."""
    phi_out = np.array([[1.0, 0.7], [0.4, -1.0]])
    phi_in = 1e4 * np.array([[1.0, 0.5], [0.3, 1.1]])
    A = np.zeros((4, 4))
    B = np.zeros((4, 2))
    C = np.zeros((2, 4))
    for k in range(2):
        A[2 * k, 2 * k + 1] = 1.0
        A[2 * k + 1, 2 * k] = -TWO_MODE_WN_RAD_S[k] ** 2
        A[2 * k + 1, 2 * k + 1] = -2 * TWO_MODE_ZETA[k] * TWO_MODE_WN_RAD_S[k]
        B[2 * k + 1] = phi_in[:, k]
        C[:, 2 * k] = phi_out[:, k]
    return StateSpace.from_arrays(A, B, C, inputs=["u", "w"], outputs=["y_a", "y_t"])
