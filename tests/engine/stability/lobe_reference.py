"""The turning stability boundary from its definition, by brute force on a dense grid: the
independent reference of the lobe-envelope tests (test_lobes_behaviours.py, the K_D sweep's
test_kdsweep_mutants.py)."""

from __future__ import annotations

import numpy as np


def brute_force_turning_boundary(omega_rad_s: np.ndarray, G: np.ndarray, speeds_rpm: np.ndarray) -> np.ndarray:
    """At each speed, the smallest -1 / (2 Re G) over the grid steps where
    (omega tau - epsilon) / 2 pi crosses an integer with Re G < 0 at both ends, tau = 60 / n and
    epsilon = (pi + 2 arg(-G)) mod 2 pi (steps across epsilon's own 2 pi wrap excluded); inf where
    no step crosses. ``omega_rad_s`` ascending and dense (0.002 rad/s near the resonances)."""
    neg = G.real < 0
    depth = np.where(neg, -1.0 / (2.0 * np.where(neg, G.real, -1.0)), np.inf)
    eps = np.mod(np.pi + 2.0 * np.angle(-G), 2 * np.pi)
    out = np.full(speeds_rpm.size, np.inf)
    for i, n in enumerate(speeds_rpm):
        h = (omega_rad_s * 60.0 / n - eps) / (2 * np.pi)
        fl = np.floor(h)
        idx = np.flatnonzero((fl[1:] != fl[:-1]) & neg[1:] & neg[:-1] & (np.abs(np.diff(h)) < 0.5))
        if idx.size:
            out[i] = np.minimum(depth[idx], depth[idx + 1]).min()
    return out
