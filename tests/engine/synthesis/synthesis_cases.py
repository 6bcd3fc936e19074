"""Plants shared by the synthesis tests: the published rig models and textbook problems."""

from __future__ import annotations

import json
from importlib import resources

import numpy as np

from app.engine.core.statespace import StateSpace
from app.engine.synthesis import GeneralizedPlant, plant_from_arrays

PUBLISHED = ("eq_5_14_fe_reduced", "eq_5_20_identified")


def published_model(key: str) -> StateSpace:
    """A published 4-state model with inputs [u, w] and the measured states as outputs.

    Eq. (5.14) is used with B_u and B_w swapped (w, the cutting force, acting mostly at
    the tool tip, as in eq. 5.20; see ../shared/reference/README.md).
    """
    data = json.loads(resources.files("app.data").joinpath("published_models.json").read_text())
    m = data[key]
    if key == "eq_5_14_fe_reduced":
        bu, bw = m["B_w_as_printed"], m["B_u_as_printed"]
    else:
        bu, bw = m["B_u"], m["B_w"]
    return StateSpace.from_arrays(
        m["A"], np.column_stack([bu, bw]), np.eye(4), inputs=["u", "w"],
        outputs=["y_a", "y_t", "dy_a", "dy_t"], states=["y_a", "y_t", "dy_a", "dy_t"],
    )


def sgc_example7(kind: str) -> GeneralizedPlant:
    """Scherer, Gahinet and Chilali (1997), Example 7, as python-control's examples pose it.

    ``kind`` "hinf": z = [x1, u]; "h2": z = [x2, x3, u]. One measurement y = x2 + 2 w.
    """
    A = np.array([[0.0, 10.0, 2.0], [-1.0, 1.0, 0.0], [0.0, 2.0, -5.0]])
    B1 = np.array([[1.0], [0.0], [1.0]])
    B2 = np.array([[0.0], [1.0], [0.0]])
    C2 = np.array([[0.0, 1.0, 0.0]])
    D21 = np.array([[2.0]])
    if kind == "hinf":
        C1 = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
        D12 = np.array([[0.0], [1.0]])
    else:
        C1 = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
        D12 = np.array([[0.0], [0.0], [1.0]])
    return plant_from_arrays(A, B1, B2, C1, C2, None, D12, D21)


def random_plant(rng: np.random.Generator, n: int, nw: int, nu: int, nz: int, ny: int | None) -> GeneralizedPlant:
    """A random plant, stabilisable (and detectable); ``ny=None`` gives state feedback (C2 = I).

    Some open-loop poles are unstable; D12 = [0; I] (a control weight) and, for output
    feedback, D21 = [0, I] (measurement noise) keep the problem regular.
    """
    while True:
        # mildly unstable: eigenvalues about within |lambda| <~ 1.3, shifted left by 0.3
        A = rng.normal(size=(n, n)) / np.sqrt(n) - 0.3 * np.eye(n)
        B1 = rng.normal(size=(n, nw))
        B2 = rng.normal(size=(n, nu))
        C1 = np.vstack([rng.normal(size=(nz, n)), np.zeros((nu, n))])
        D12 = np.vstack([np.zeros((nz, nu)), np.eye(nu)])
        if ny is None:
            C2, D21, B1x = np.eye(n), np.zeros((n, nw)), B1
        else:
            C2 = rng.normal(size=(ny, n))
            B1x = np.hstack([B1, np.zeros((n, ny))])
            D21 = np.hstack([np.zeros((ny, nw)), np.eye(ny)])
        ctrb = np.hstack([np.linalg.matrix_power(A, k) @ B2 for k in range(n)])
        obsv = np.vstack([C2 @ np.linalg.matrix_power(A, k) for k in range(n)])
        if np.linalg.matrix_rank(ctrb) == n and np.linalg.matrix_rank(obsv) == n:
            D11 = np.zeros((C1.shape[0], B1x.shape[1]))
            return plant_from_arrays(A, B1x, B2, C1, C2, D11, D12, D21)


def to_control(p: GeneralizedPlant):  # type: ignore[no-untyped-def]
    """The plant as one python-control StateSpace [w, u] -> [z, y] for hinfsyn/h2syn."""
    import control

    B = np.hstack([p.B1, p.B2])
    C = np.vstack([p.C1, p.C2])
    D = np.block([[p.D11, p.D12], [p.D21, p.D22]])
    return control.ss(p.A, B, C, D)
