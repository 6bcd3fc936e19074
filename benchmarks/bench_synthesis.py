"""Synthesis: a verified hilstab LMI design vs python-control's ``hinfsyn`` (SLICOT SB10AD).

Rows (times include hilstab's independent verification: closed-loop poles, H-infinity
by Hamiltonian bisection confirmed on a 4000-point grid, H2 by Lyapunov and, for the rig
model, b_max):

* eq. (5.20), 4 states, state feedback, hinf: z = [y_t; rho u] from w (the cutting force).
  hinfsyn cannot take a state-feedback plant (it needs D21 of full row rank), so it is
  given the same plant with the states measured through a small noise channel
  (y = x + 1e-3 n, n a second disturbance) and returns a 4th-order output-feedback
  controller;
* a 4-mode structure (204, 546, 1503, 2400 rad/s, zeta 1-3 %), 8 states, output
  feedback from the two displacements (with 1e-3 measurement noise), hinf.

"max rel diff": (hilstab's achieved gamma - the closed-loop gamma of hinfsyn's
controller) / the latter, both computed by the same independent norm routine; negative
means hilstab's controller is better.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from importlib import resources
from typing import Any

import numpy as np

from app.engine.core.statespace import StateSpace
from app.engine.synthesis import GeneralizedPlant, from_model, plant_from_arrays, synthesize
from app.engine.synthesis.verify import Controller, closed_loop, hinf_norm
from benchmarks import Case


def rig_model() -> StateSpace:
    data = json.loads(resources.files("app.data").joinpath("published_models.json").read_text())
    m = data["eq_5_20_identified"]
    return StateSpace.from_arrays(m["A"], np.column_stack([m["B_u"], m["B_w"]]), np.eye(4), None, ["u", "w"],
                                  ["y_a", "y_t", "dy_a", "dy_t"], {"length": "mm", "force": "N"})


def noisy_measurement(p: GeneralizedPlant, eps: float) -> GeneralizedPlant:
    """The same plant with y = C2 x + eps n (a new disturbance n per measurement)."""
    ny = p.ny
    return plant_from_arrays(
        p.A, np.hstack([p.B1, np.zeros((p.n, ny))]), p.B2, p.C1, p.C2,
        np.hstack([p.D11, np.zeros((p.nz, ny))]), p.D12, np.hstack([p.D21, eps * np.eye(ny)]), p.D22,
    )


def eight_state_plant(physical: bool = False, noise: float = 1e-2) -> GeneralizedPlant:
    """Four modes, u at the actuator and w at the tool tip, both displacements measured.

    ``physical=False`` (the benchmark): each mode in the frequency-normalised states
    (q omega_n, dq/dt), a well-scaled realisation; 1 % measurement noise relative to the
    lowest mode's static displacement (``noise``). ``physical=True``: displacement/velocity
    states (entries up to omega_n^2 = 5.8e6). With ``physical=True, noise=1e-3``
    python-control's hinfsyn did not return within 300 s (docs/synthesis.md); hilstab
    needs about 1 s.
    """
    wn = np.array([204.0, 546.0, 1503.0, 2400.0])
    zeta = np.array([0.03, 0.012, 0.02, 0.015])
    phi = np.array([[1.0, 0.6, -0.8, 0.4], [0.5, -1.0, 0.7, 0.9]])  # [actuator; tool tip] mode shapes
    n = 8
    A = np.zeros((n, n))
    B = np.zeros((n, 2))
    C = np.zeros((2, n))
    for k in range(4):
        if physical:
            A[2 * k, 2 * k + 1] = 1.0
            A[2 * k + 1, 2 * k] = -wn[k] ** 2
            B[2 * k + 1, :] = phi[:, k]
            C[:, 2 * k] = phi[:, k]
        else:
            A[2 * k, 2 * k + 1] = wn[k]
            A[2 * k + 1, 2 * k] = -wn[k]
            B[2 * k + 1, :] = phi[:, k] / wn[k]
            C[:, 2 * k] = phi[:, k] / wn[k]
        A[2 * k + 1, 2 * k + 1] = -2 * zeta[k] * wn[k]
    sys = StateSpace.from_arrays(A, B, C, None, ["u", "w"], ["y_a", "y_t"])
    static = float(np.max(np.abs(phi))) / wn[0] ** 2
    return noisy_measurement(from_model(sys, {"measured": ["y_a", "y_t"]}), noise * static)


def _theirs(p: GeneralizedPlant) -> Any:
    import control

    P = control.ss(p.A, np.hstack([p.B1, p.B2]), np.vstack([p.C1, p.C2]), np.block([[p.D11, p.D12], [p.D21, p.D22]]))
    K, _, gam, _ = control.hinfsyn(P, p.ny, p.nu)
    return K


def _compare(p_ref: GeneralizedPlant) -> Any:
    def cmp(ours: Any, K: Any) -> float:
        L = closed_loop(p_ref, Controller(K.A, K.B, K.C, K.D))
        if np.any(np.linalg.eigvals(L.A).real >= 0):
            return float("nan")  # hinfsyn's loop is unstable
        theirs = hinf_norm(L)[0]
        return float((ours.achieved - theirs) / theirs)
    return cmp


def cases() -> Iterator[Case]:
    p4 = from_model(rig_model())
    p4n = noisy_measurement(p4, 1e-3)
    yield Case(
        name="hinf state feedback, eq. 5.20 (4 states), incl. verification",
        ours=lambda: synthesize(p4, "hinf"),
        reference=lambda: _theirs(p4n),
        reference_name="python-control hinfsyn (noisy-measurement plant)",
        compare=lambda ours, K: _sf_vs_of(p4, p4n, ours, K),
        repeat=3,
    )
    p8 = eight_state_plant()
    yield Case(
        name="hinf output feedback, 8 states (4 modes, 2 displacements), incl. verification",
        ours=lambda: synthesize(p8, "hinf"),
        reference=lambda: _theirs(p8),
        reference_name="python-control hinfsyn",
        compare=_compare(p8),
        repeat=2,
    )
    yield Case(
        name="bmax state feedback, eq. 5.20 (4 states), effort <= 1, incl. refinement and verification",
        ours=lambda: synthesize(p4, "bmax"),
        repeat=1,
    )


def _sf_vs_of(p4: GeneralizedPlant, p4n: GeneralizedPlant, ours: Any, K: Any) -> float:
    """Our state feedback's gamma on the noise-free plant vs hinfsyn's controller on the noisy one."""
    L = closed_loop(p4n, Controller(K.A, K.B, K.C, K.D))
    if np.any(np.linalg.eigvals(L.A).real >= 0):
        return float("nan")
    theirs = hinf_norm(L)[0]
    return float((ours.achieved - theirs) / theirs)
