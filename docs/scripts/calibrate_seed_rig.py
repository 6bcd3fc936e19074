"""Re-run the calibration that pinned the seed-rig preset, from Table 5.1's printed values.

Run: ``PYTHONPATH=. .venv/bin/python docs/scripts/calibrate_seed_rig.py``

Starts from the shipped preset with the printed 2.5 mm flexure webs and round starting
values of K_P and K_D, fits K_P, the two web thicknesses and K_D to the published
frequencies 204 / 546 / 1503 rad/s and the pitching damping 0.2128 of eq. (5.14), and
compares the result with the committed preset (docs/rig.md, "How the preset was pinned").
"""

from __future__ import annotations

import sys

import numpy as np

from app.engine.structure.calibrate import calibrate
from app.engine.structure.rig import build_rig, get_parameter, load_preset, with_parameters

PATHS = ["actuators[0].kp_N_per_m", "segments[1].section.b_m", "segments[9].section.b_m", "actuators[0].kd_Ns_per_m"]


def main() -> int:
    preset = load_preset("seed-rig")
    start = with_parameters(preset, {"segments[1].section.b_m": 2.5e-3, "segments[9].section.b_m": 2.5e-3,
                                     "actuators[0].kp_N_per_m": 1.8e5, "actuators[0].kd_Ns_per_m": 100.0})
    print("start:", [round(m.omega_n_rad_s, 1) for m in build_rig(start).modes[:3]])
    res = calibrate(
        start, {"natural_frequencies_rad_s": [204.0, 546.0, 1503.0], "damping_ratios": [0.2128]},
        [{"path": PATHS[0], "lower": 1.2e5, "upper": 3e5}, {"path": PATHS[1], "lower": 2.3e-3, "upper": 2.9e-3},
         {"path": PATHS[2], "lower": 2.3e-3, "upper": 3.0e-3}, {"path": PATHS[3], "lower": 20.0, "upper": 500.0}])
    print(res.message, f"({res.n_evaluations} evaluations)")
    ok = True
    for p in res.parameters:
        committed = float(get_parameter(preset, p.path))
        close = bool(np.isclose(p.value, committed, rtol=1e-3))
        ok &= close
        print(f"{p.path:28s} fitted {p.value:.6g}  preset {committed:.6g}  {'ok' if close else 'DIFFERS'}")
    for r in res.residuals:
        print(f"{r.target.label():28s} target {r.target.value:.6g}  model {r.model_value:.6g}  rel {r.relative:.1e}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
