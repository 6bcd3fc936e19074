"""b_max, root loci and lobe diagrams (issue 4).

* b_max of the 4-state identified model (eq. 5.20) and of the 186-state seed rig: the
  exact minimum of Re G; the reference is python-control's ``frequency_response`` on a
  dense grid (20,000 log-spaced points over the modes) and its smallest real part; the
  discrepancy is the relative difference of the two b_max (the grid can only overestimate).
* root locus over 1000 K_D values of the seed rig (186 states): secular-equation
  continuation of the rank-one update; the reference is python-control's
  ``root_locus_map`` of the loop transfer function c^T (sI - A0)^-1 b (the same closed
  loop A0 + K b c^T), which works from the numerator and denominator polynomials; the
  discrepancy is the worst relative distance of its poles from a direct ``eig`` of A(K)
  at 5 of the gains (ours is checked the same way, see docs/stability.md). At 186 states
  python-control's polynomials overflow and it raises; the discrepancy is then ours.
* the same on the 4-state model (u -> dy_a), where both work; the discrepancy is the
  worse of the two against eig.
* a 500-speed turning lobe diagram of eq. 5.20 (no reference library computes lobes).
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np

from app.engine.core.statespace import StateSpace
from app.engine.stability.bmax import b_max
from app.engine.stability.lobes import turning_lobes
from app.engine.stability.rootlocus import affine_root_locus, rank_one_factor
from app.engine.structure.rig import build_rig, load_preset
from benchmarks import Case


def _eq_5_20() -> StateSpace:
    import json
    from pathlib import Path

    e = json.loads((Path(__file__).resolve().parents[1] / "app" / "data" / "published_models.json")
                   .read_text())["eq_5_20_identified"]
    return StateSpace.from_arrays(e["A"], np.c_[e["B_u"], e["B_w"]], np.eye(4), inputs=["u", "w"],
                                  outputs=["y_a", "y_t", "dy_a", "dy_t"], units={"length": "mm", "force": "N"})


def _grid_b_max(sys: StateSpace) -> float:
    import control

    sub = sys.select(["y_t"], ["w"])
    poles = np.abs(np.linalg.eigvals(sub.A))
    poles = poles[poles > 0]
    w = np.logspace(np.log10(poles.min() / 10), np.log10(min(10 * poles.max(), 1e5)), 20_000)
    resp = control.frequency_response(sub.to_control(), w)
    g = np.asarray(resp.complex).reshape(-1)
    return float(-1.0 / (2.0 * g.real.min()))


def _worst_vs_eig(A0: np.ndarray, A1: np.ndarray, gains: np.ndarray, poles: np.ndarray, picks: int = 5) -> float:
    worst = 0.0
    for i in np.linspace(0, gains.size - 1, picks).round().astype(int):
        ref = np.linalg.eigvals(A0 + gains[i] * A1)
        got = poles[i]
        d = np.abs(got[:, None] - ref[None, :]).min(axis=1) / np.maximum(np.abs(got), 1.0)
        worst = max(worst, float(d.max()))
    return worst


def cases() -> Iterator[Case]:
    import control

    small = _eq_5_20()
    yield Case("b_max, 4-state model (eq. 5.20)", lambda: b_max(small).b_max, lambda: _grid_b_max(small),
               f"python-control {control.__version__} FRF, 20,000-point grid",
               lambda ours, ref: float(abs(ref - ours) / ours), repeat=5)
    rig = build_rig(load_preset("seed-rig"))
    yield Case("b_max, 186-state seed rig", lambda: b_max(rig.model).b_max, lambda: _grid_b_max(rig.model),
               f"python-control {control.__version__} FRF, 20,000-point grid",
               lambda ours, ref: float(abs(ref - ours) / ours), repeat=3)

    A0, A1 = rig.kd_affine()
    kd = float(rig.kd_base_Ns_per_m or 1.0)
    gains = np.linspace(0.0, 5.0 * kd, 1000)
    fac = rank_one_factor(A1)
    assert fac is not None
    b, c = fac

    def ours() -> Any:
        locus = affine_root_locus(A0, A1, gains, radius_rad_s=5000.0, check_gains=0, refine=False)
        return locus.gains, locus.poles

    def reference() -> Any:
        # u = -K y on (A0, -b, c): the closed loop A0 + K b c^T
        neg = control.ss(A0, -b.reshape(-1, 1), c.reshape(1, -1), 0.0)
        try:
            rl = control.root_locus_map(neg, gains)
        except Exception as exc:  # at 186 states its polynomials overflow
            return exc
        return gains, np.asarray(rl.loci)

    def compare(o: Any, r: Any) -> float:
        ours_err = _worst_vs_eig(A0, A1, o[0], o[1])
        if isinstance(r, Exception):
            print(f"    root locus: hilstab worst rel. error vs eig {ours_err:.1e}; python-control failed: "
                  f"{type(r).__name__}: {r}")
            return float(ours_err)
        ref_err = _worst_vs_eig(A0, A1, r[0], r[1])
        print(f"    root locus: hilstab worst rel. error vs eig {ours_err:.1e}; python-control {ref_err:.1e}")
        return ref_err

    yield Case("root locus, 1000 K_D values, 186 states", ours, reference,
               f"python-control {control.__version__} root_locus_map", compare, repeat=1)

    bu, cv = small.B[:, 0], small.C[2, :]
    small_gains = np.linspace(0.0, 200.0, 1000)

    def ours_small() -> Any:
        from app.engine.stability.rootlocus import model_root_locus

        loc = model_root_locus(small, "u", "dy_a", 0.0, 200.0, 1000, check_gains=0)
        return loc.gains, loc.poles

    def ref_small() -> Any:
        rl = control.root_locus_map(control.ss(small.A, bu.reshape(-1, 1), cv.reshape(1, -1), 0.0), small_gains)
        return small_gains, np.asarray(rl.loci)

    def cmp_small(o: Any, r: Any) -> float:
        A1s = -np.outer(bu, cv)
        return max(_worst_vs_eig(small.A, A1s, o[0], o[1]), _worst_vs_eig(small.A, A1s, r[0], r[1]))

    yield Case("root locus, 1000 gains, 4 states (eq. 5.20, u -> dy_a)", ours_small, ref_small,
               f"python-control {control.__version__} root_locus_map", cmp_small, repeat=3)

    yield Case("turning lobes, 500 speeds (eq. 5.20)",
               lambda: turning_lobes(small, spindle_speed_rpm=(500.0, 20000.0), envelope_points=500).asymptote,
               None, "", None, repeat=5)
