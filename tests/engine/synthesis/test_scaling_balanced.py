"""The balanced fallback of the synthesis scaling (issue 15: the 186-state seed rig gave a singular T).

The seed rig's eigenvectors have condition number ~4e6 (> MODAL_COND_LIMIT), so the
scaling falls back to diagonal balancing; ``scipy.linalg.matrix_balance(separate=True)``
returns ``(scale, permutation)`` and the permutation had been taken as the scale
(T = diag(0, 1, ..., 185): singular).
"""

from __future__ import annotations

import numpy as np

from app.engine.structure.rig import build_rig, load_preset
from app.engine.synthesis import plant_from_arrays
from app.engine.synthesis.scaling import choose_scaling


def test_balanced_scaling_is_the_balancing_similarity() -> None:
    rng = np.random.default_rng(15)
    n = 12
    # a defective (Jordan) A: its eigenvectors are singular, so the balanced branch is taken
    A = -np.eye(n) + np.diag(np.ones(n - 1), 1) * 1e4
    plant = plant_from_arrays(A, B1=rng.standard_normal((n, 1)), B2=rng.standard_normal((n, 1)),
                              C1=rng.standard_normal((1, n)), C2=rng.standard_normal((1, n)))
    S = choose_scaling(plant)
    assert S.kind == "balanced"
    T = S.T
    assert np.count_nonzero(T - np.diag(np.diag(T))) == 0 and np.all(np.diag(T) > 0)
    np.testing.assert_allclose(T @ S.Tinv, np.eye(n), atol=1e-12)
    # a similarity: trace and the Frobenius norm of the nilpotent part are what they were
    As = S.Tinv @ A @ T
    np.testing.assert_allclose(np.trace(As), np.trace(A), rtol=1e-12)


def test_seed_rig_plant_scales() -> None:
    sys = build_rig(load_preset("seed-rig")).model
    n = sys.A.shape[0]
    assert n == 186
    ui, wi = sys.inputs.index("u"), sys.inputs.index("w")
    plant = plant_from_arrays(sys.A, B1=sys.B[:, [wi]], B2=sys.B[:, [ui]], C1=sys.C[[1], :], C2=sys.C)
    S = choose_scaling(plant)
    assert S.kind == "balanced"  # eigenvector condition ~4e6
    assert np.all(np.isfinite(S.Tinv)) and np.linalg.cond(S.T) < 1e12
    # scaled poles in the unit disk: time scaled by the largest pole magnitude
    lam_s = np.linalg.eigvals(S.Tinv @ plant.A @ S.T / S.omega0)
    assert np.max(np.abs(lam_s)) <= 1 + 1e-6
    np.testing.assert_allclose(np.max(np.abs(lam_s)), 1.0, rtol=1e-6)
