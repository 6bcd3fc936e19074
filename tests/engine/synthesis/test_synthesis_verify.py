"""The independent checks: H-infinity by Hamiltonian bisection, H2 by Lyapunov, closed loop."""

from __future__ import annotations

import control
import numpy as np
import pytest

from app.engine.synthesis.verify import (
    Controller,
    LoopChannel,
    closed_loop,
    h2_norm,
    hinf_norm,
    sigma_max,
)
from tests.engine.synthesis.synthesis_cases import random_plant


def _random_stable(rng: np.random.Generator, n: int, m: int, p: int, damping: float) -> LoopChannel:
    # lightly damped modes at spread frequencies, then a random similarity
    blocks = []
    for _ in range(n // 2):
        w = 10.0 ** rng.uniform(0, 3)
        s = damping * w
        blocks.append(np.array([[-s, w], [-w, -s]]))
    A = np.zeros((n, n))
    for k, b in enumerate(blocks):
        A[2 * k:2 * k + 2, 2 * k:2 * k + 2] = b
    T = rng.normal(size=(n, n))
    A = T @ A @ np.linalg.inv(T)
    return LoopChannel(A, rng.normal(size=(n, m)), rng.normal(size=(p, n)), 0.1 * rng.normal(size=(p, m)))


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("damping", [0.3, 0.01])
def test_hinf_norm_matches_slycot_ab13dd(seed: int, damping: float) -> None:
    rng = np.random.default_rng(seed)
    L = _random_stable(rng, 6, 2, 2, damping)
    mine, w_pk = hinf_norm(L)
    ref = control.norm(control.ss(L.A, L.B, L.C, L.D), p="inf")
    np.testing.assert_allclose(mine, ref, rtol=1e-6)
    # attained at the frequency reported
    np.testing.assert_allclose(sigma_max(L, [w_pk])[0], mine, rtol=1e-7)


@pytest.mark.parametrize("seed", range(5))
def test_h2_norm_matches_frequency_integral(seed: int) -> None:
    rng = np.random.default_rng(seed)
    L = _random_stable(rng, 4, 1, 1, 0.2)
    L = LoopChannel(L.A, L.B, L.C, np.zeros((1, 1)))
    # ||G||_2^2 = (1/pi) int_0^inf |G(jw)|^2 dw, by quadrature on a fine grid
    w = np.concatenate([[0.0], np.logspace(-3, 5, 400_001)])
    g2 = sigma_max(L, w) ** 2
    ref = np.sqrt(np.trapezoid(g2, w) / np.pi)
    np.testing.assert_allclose(h2_norm(L), ref, rtol=1e-4)
    assert h2_norm(LoopChannel(L.A, L.B, L.C, np.ones((1, 1)))) == np.inf


def test_closed_loop_matches_python_control_feedback() -> None:
    rng = np.random.default_rng(3)
    p = random_plant(rng, 4, 1, 1, 1, ny=2)
    K = Controller(-np.eye(3), rng.normal(size=(3, 2)), rng.normal(size=(1, 3)), rng.normal(size=(1, 2)))
    p = type(p)(**{**p.__dict__, "D22": 0.3 * rng.normal(size=p.D22.shape)})
    L = closed_loop(p, K)

    # frequency-domain lower LFT T = P11 + P12 K (I - P22 K)^-1 P21 with u = K y
    def blocks(s: complex) -> tuple[np.ndarray, ...]:
        R = np.linalg.inv(s * np.eye(p.n) - p.A)
        return (p.C1 @ R @ p.B1 + p.D11, p.C1 @ R @ p.B2 + p.D12,
                p.C2 @ R @ p.B1 + p.D21, p.C2 @ R @ p.B2 + p.D22)

    for w in (0.1, 1.0, 7.0):
        s = 1j * w
        P11, P12, P21, P22 = blocks(s)
        Kf = K.Ck @ np.linalg.solve(s * np.eye(3) - K.Ak, K.Bk) + K.Dk
        T = P11 + P12 @ Kf @ np.linalg.solve(np.eye(p.ny) - P22 @ Kf, P21)
        np.testing.assert_allclose(sigma_max(L, [w])[0], np.linalg.norm(T, 2), rtol=1e-9)
