"""A small hand-built comparison (``Shared``) for the effect-model tests: two outputs, two inputs.

The model's response is a hand-written two-state resonance per channel, ``k / (s^2 + 2 zeta wn s +
wn^2)``, on a logarithmic grid; the measurement is whatever the test makes of it.
"""

from __future__ import annotations

import numpy as np

from app.engine.diagnose.residual import NoiseLevel, Shared

OUTPUTS = ("y1", "y2")
INPUTS = ("u1", "u2")
CHANNELS = (("y1", "u1"), ("y1", "u2"), ("y2", "u1"), ("y2", "u2"))
GAINS = {("y1", "u1"): 2.0e4, ("y1", "u2"): -7.0e3, ("y2", "u1"): 5.0e3, ("y2", "u2"): 1.2e4}


def resonance(omega: np.ndarray, k: float, wn: float = 300.0, zeta: float = 0.05) -> np.ndarray:
    s = 1j * omega
    return k / (s**2 + 2 * zeta * wn * s + wn**2)


def flat(omega: np.ndarray, Gm=None, sigma=None) -> Shared:
    """The comparison on ``omega`` per channel; ``Gm`` defaults to the model, ``sigma`` to 1e-3 |G0|."""
    n = omega.size
    G0 = np.concatenate([resonance(omega, GAINS[c]) for c in CHANNELS])
    out_idx = np.repeat([OUTPUTS.index(o) for o, _ in CHANNELS], n)
    in_idx = np.repeat([INPUTS.index(i) for _, i in CHANNELS], n)
    chan_idx = np.repeat(np.arange(len(CHANNELS)), n)
    w = np.tile(omega, len(CHANNELS))
    segments = tuple((k * n, (k + 1) * n) for k in range(len(CHANNELS)))
    sig = 1e-3 * np.abs(G0) if sigma is None else np.asarray(sigma, dtype=float)
    return Shared(1j * w, w, G0.copy() if Gm is None else np.asarray(Gm), G0, out_idx, in_idx, chan_idx,
                  np.zeros(w.size, dtype=int), CHANNELS, (None,), OUTPUTS, INPUTS, segments, 1.0,
                  NoiseLevel(sig, "std", float("inf")))
