"""Print the seed-rig reduced model beside the published eq. (5.14) (docs/rig.md).

Run: ``PYTHONPATH=. .venv/bin/python docs/scripts/rig_vs_eq514.py``
"""

from __future__ import annotations

import json
from importlib import resources

import numpy as np

from app.engine.core.frequency import direct_response, frequency_response
from app.engine.core.statespace import StateSpace, natural_frequency_damping
from app.engine.structure.modal import reduce
from app.engine.structure.rig import build_rig, load_preset

MEASURED = ["y_a", "y_t", "dy_a", "dy_t"]


def main() -> None:
    pub = json.loads(resources.files("app.data").joinpath("published_models.json").read_text())
    ref = pub["eq_5_14_fe_reduced"]
    A_p = np.array(ref["A"], dtype=float)
    Bw_p, Bu_p = np.array(ref["B_w_as_printed"]), np.array(ref["B_u_as_printed"])
    rig = build_rig(load_preset("seed-rig"))
    for method in ("modal", "modal_dc"):
        red = reduce(rig.model, 700.0, method, MEASURED)
        m = red.model
        np.set_printoptions(precision=5, suppress=False, linewidth=140)
        print(f"--- {method}")
        print("A =\n", m.A)
        print("B_u =", m.B[:, 0], " B_w =", m.B[:, 1])
        print("D =\n", m.D)
        print("report y_t/w", red.error_report.channel("y_t", "w"))
    m = reduce(rig.model, 700.0, "modal", MEASURED).model
    lam, lam_p = np.sort_complex(np.linalg.eigvals(m.A)), np.sort_complex(np.linalg.eigvals(A_p))
    print("eig ours", lam, natural_frequency_damping(lam))
    print("eig pub ", lam_p, natural_frequency_damping(lam_p))
    print("A ratio ours/pub rows 3-4:\n", m.A[2:] / A_p[2:])
    # g_yt,w: ours (m/N), published with both labellings (units as printed)
    pub_sw = StateSpace.from_arrays(A_p, np.column_stack([Bw_p, Bu_p]), np.eye(4), None, ["u", "w"], MEASURED)
    pub_pr = StateSpace.from_arrays(A_p, np.column_stack([Bu_p, Bw_p]), np.eye(4), None, ["u", "w"], MEASURED)
    full = rig.model
    print("omega | full |g| | reduced |g| | pub swapped |g| | pub printed |g| | phases")
    for w in [1.0, 100.0, 204.0, 400.0, 546.0, 700.0, 1000.0]:
        s = 1j * w
        gf = direct_response(full, s)[1, 1]
        gr = direct_response(m, s)[1, 1]
        gs = direct_response(pub_sw, s)[1, 1]
        gp = direct_response(pub_pr, s)[1, 1]
        print(f"{w:7.1f} {abs(gf):.4e} {abs(gr):.4e} {abs(gs):.4e} {abs(gp):.4e}  "
              f"{np.degrees(np.angle(gf)):7.1f} {np.degrees(np.angle(gr)):7.1f} {np.degrees(np.angle(gs)):7.1f} "
              f"{np.degrees(np.angle(gp)):7.1f}")
    g0 = [float(abs(direct_response(x, 0.0)[1, 1])) for x in (full, m, pub_sw, pub_pr)]
    print("static |g_yt,w(0)| (full, reduced, pub swapped, pub printed):", " ".join(f"{g:.4e}" for g in g0),
          f"ratio pub_swapped/ours {g0[2] / g0[1]:.4g}")
    for nm, x in (("ours reduced", m), ("pub swapped", pub_sw), ("pub printed", pub_pr)):
        w = np.linspace(1, 2000, 200001)
        g = frequency_response(x.select(["y_t"], ["w"]), w)[0, 0]
        print(nm, "min Re g_yt,w", g.real.min(), "at", w[np.argmin(g.real)], " -1/(2 min Re) =", -1 / (2 * g.real.min()))


if __name__ == "__main__":
    main()
