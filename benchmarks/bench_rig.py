"""The seed rig: FE build plus eigen-analysis, modal form and reduction (issue 3).

* build: Table 5.1 preset to the 186-state closed loop (eq. 5.9) with all eigenvalues,
  eigenvectors and named modes; the reference is the eigen-analysis alone of the same
  system in the literal nodal coordinates of eq. (5.6) (``numpy.linalg.eig``), and the
  discrepancy is the largest relative difference of the first three natural frequencies:
  it shows how little the nodal form's low eigenvalues can be trusted.
* modal form: the block-diagonalising Schur method against python-control's
  ``canonical_form(sys, "modal")``; discrepancy of the four lowest |lambda|.
* reduction: 4-state modal reduction with static correction and measured-state form,
  against python-control's ``balred`` (balanced truncation to the same order, which keeps
  different modes; timing only).
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from app.engine.structure.modal import modal_form, reduce
from app.engine.structure.rig import build_rig, load_preset
from benchmarks import Case


def _lowest(lam: np.ndarray, k: int) -> np.ndarray:
    w = np.abs(lam[lam.imag > 1.0])
    return np.sort(w)[:k]


def cases() -> Iterator[Case]:
    import control

    desc = load_preset("seed-rig")
    rig = build_rig(desc)
    nodal_A = build_rig(desc, coordinates="nodal").model.A

    yield Case(
        "seed-rig build + eigen-analysis (186 states)",
        lambda: build_rig(desc).natural_frequencies_rad_s[:3],
        lambda: _lowest(np.linalg.eig(nodal_A)[0], 3), "numpy eig, nodal form (5.6)",
        lambda ours, ref: float(np.max(np.abs(np.asarray(ours) - ref) / ref)), repeat=5,
    )
    ctrl_sys = rig.model.to_control()
    yield Case(
        "modal form (186 states)",
        lambda: _lowest(np.linalg.eigvals(modal_form(rig.model).model.A), 4)[::2],
        lambda: _lowest(np.linalg.eigvals(control.canonical_form(ctrl_sys, "modal")[0].A), 4)[::2],
        "python-control " + control.__version__ + " canonical_form",
        lambda ours, ref: float(np.max(np.abs(ours - ref) / ref)), repeat=3,
    )
    yield Case(
        "reduce to 4 states, modal_dc + measured states",
        lambda: reduce(rig.model, 700.0, "modal_dc", ["y_a", "y_t", "dy_a", "dy_t"]).model,
        lambda: control.balred(ctrl_sys, 4, method="truncate"), "python-control balred (balanced)",
        None, repeat=3,
    )
