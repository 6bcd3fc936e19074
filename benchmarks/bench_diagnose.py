"""Diagnosis (issue 6): a 4-state model vs a 2 x 2, 600-point measurement (target < 5 s)
and the 186-state seed-rig FE model (target < 30 s).

The measured data are made here from the models with known effects and 1 % noise;
there is no reference library for this, so the rows have no reference column.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from importlib import resources

import numpy as np

from app.engine.core.fdata import FrequencyData
from app.engine.core.frequency import frequency_response
from app.engine.core.statespace import StateSpace
from app.engine.diagnose import diagnose
from benchmarks import Case

OMEGA = np.geomspace(20.0, 3000.0, 600)
CHANNELS = (("y_a", "u"), ("y_a", "w"), ("y_t", "u"), ("y_t", "w"))


def eq520() -> StateSpace:
    d = json.loads(resources.files("app.data").joinpath("published_models.json").read_text())["eq_5_20_identified"]
    return StateSpace.from_arrays(d["A"], np.column_stack([d["B_u"], d["B_w"]]), np.eye(4), inputs=["u", "w"],
                                  outputs=["y_a", "y_t", "dy_a", "dy_t"])


def with_mode(sys: StateSpace, w: float, z: float) -> StateSpace:
    n = sys.n_states
    A = np.zeros((n + 2, n + 2))
    A[:n, :n] = sys.A
    A[n:, n:] = [[0.0, 1.0], [-w * w, -2 * z * w]]
    B = np.vstack([sys.B, np.zeros((1, 2)), [[0.0, 0.05 * w * w]]])
    C = np.hstack([sys.C, np.zeros((sys.C.shape[0], 2))])
    C[sys.outputs.index("y_t"), n] = 1.0
    return StateSpace.from_arrays(A, B, C, None, sys.inputs, sys.outputs)


def measured(truth: StateSpace, tau_s: float, seed: int = 0) -> list[FrequencyData]:
    g = frequency_response(truth, OMEGA)
    G = np.array([g[truth.outputs.index(o), truth.inputs.index(i)] for o, i in CHANNELS])
    G = G * np.exp(-1j * OMEGA * tau_s)
    sigma = 0.01 * np.abs(G) + 0.002 * np.max(np.abs(G), axis=1, keepdims=True)
    rng = np.random.default_rng(seed)
    G = G + sigma / np.sqrt(2) * (rng.standard_normal(G.shape) + 1j * rng.standard_normal(G.shape))
    return [FrequencyData(OMEGA, CHANNELS, G, std=sigma)]


def cases() -> Iterator[Case]:
    m4 = eq520()
    two = measured(with_mode(m4, 1500.0, 0.02), 0.5e-3)
    yield Case("diagnose 4 states vs 2x2 x 600 pts: mode + delay (target < 5 s)",
               lambda: diagnose(m4, two), repeat=2)
    quiet = measured(m4, 0.0, seed=1)
    quiet_est = [FrequencyData(fd.omega_rad_s, fd.channels, fd.response) for fd in quiet]
    yield Case("diagnose 4 states vs 2x2 x 600 pts: noise only, sigma estimated", lambda: diagnose(m4, quiet_est),
               repeat=3)
    from app.engine.structure.rig import build_rig, load_preset, with_parameters

    desc = load_preset("seed-rig")
    rig = build_rig(desc).model
    data = measured(with_mode(rig, 2500.0, 0.02), 0.4e-3)
    yield Case("diagnose 186-state seed rig vs 2x2 x 600 pts: mode + delay (target < 30 s)",
               lambda: diagnose(rig, data), repeat=1)
    e_al = desc.to_dict()["materials"]["aluminium"]["E_Pa"]
    stiffer = measured(build_rig(with_parameters(desc, {"materials.aluminium.E_Pa": 1.06 * e_al})).model, 0.0)
    yield Case("diagnose 186-state seed rig with its rig: parameter_error over 5 parameters",
               lambda: diagnose(rig, stiffer, rig=desc), repeat=1)
