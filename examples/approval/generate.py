"""Write the example approval subject: the model, a measured sweep, a controller and the baseline.

Run from the repository root: ``python examples/approval/generate.py`` (rewrites the
files next to this script; the output is deterministic).

* ``eq520.json``: the identified 4-state model of eq. (5.20) of the source (inputs
  ``u``, ``w``; outputs ``y_a``, ``y_t``, ``dy_a``, ``dy_t``; mm, N, s), the body of
  ``POST /api/v1/models``;
* ``approved.json``: the model approved last time (here the same model);
* ``sweep.csv``: what the rig measures on the four displacement channels, 120
  log-spaced points from 100 to 2000 rad/s: the model's response (python-control)
  with complex Gaussian noise of 1 % of |G| plus 0.2 % of the channel's peak, and the
  matching ``std`` column. A CSV carries no units: the policy declares mm and N;
* ``dkd10.json``: a static controller ``u = -10 dy_a`` (extra derivative feedback at
  the actuator, dK_D = 10 in the model's units), as ``GET /api/v1/controllers/{id}``
  shows one.

Nothing is fetched: the model comes from the package's copy of the published models.
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

import control
import numpy as np

HERE = Path(__file__).resolve().parent
OMEGA = np.geomspace(100.0, 2000.0, 120)
CHANNELS = (("y_a", "u"), ("y_a", "w"), ("y_t", "u"), ("y_t", "w"))
OUTPUTS, INPUTS = ["y_a", "y_t", "dy_a", "dy_t"], ["u", "w"]
UNITS = {"length": "mm", "force": "N", "time": "s"}


def model(name: str) -> dict[str, object]:
    d = json.loads(resources.files("app.data").joinpath("published_models.json").read_text())["eq_5_20_identified"]
    B = np.column_stack([d["B_u"], d["B_w"]])
    return {"name": name, "A": d["A"], "B": B.tolist(), "C": np.eye(4).tolist(), "inputs": INPUTS,
            "outputs": OUTPUTS, "units": UNITS,
            "description": "identified 4-state model of eq. (5.20), mm and N"}


def sweep(m: dict[str, object]) -> str:
    A, B = np.array(m["A"], dtype=float), np.array(m["B"], dtype=float)
    g = np.asarray(control.ss(A, B, np.eye(4), np.zeros((4, 2)))(1j * OMEGA)).reshape(4, 2, -1)
    rng = np.random.default_rng(12)
    rows = ["omega_rad_s,output,input,real,imag,std"]
    for o, i in CHANNELS:
        G = g[OUTPUTS.index(o), INPUTS.index(i)]
        sd = 0.01 * np.abs(G) + 0.002 * np.max(np.abs(G))
        G = G + sd / np.sqrt(2) * (rng.standard_normal(G.size) + 1j * rng.standard_normal(G.size))
        rows += [f"{w:.12g},{o},{i},{x.real:.12g},{x.imag:.12g},{s:.8g}" for w, x, s in zip(OMEGA, G, sd, strict=True)]
    return "\n".join(rows) + "\n"


def main(out: Path = HERE) -> None:
    m = model("eq-5.20 rig model")
    (out / "eq520.json").write_text(json.dumps(m, indent=1) + "\n")
    (out / "approved.json").write_text(json.dumps(model("eq-5.20 approved"), indent=1) + "\n")
    (out / "sweep.csv").write_text(sweep(m))
    ctrl = {"name": "dK_D 10", "kind": "static", "method": "pd",
            "controller": {"K": [[0.0, 0.0, -10.0, 0.0]], "inputs": OUTPUTS, "outputs": ["u"]},
            "result": {"verified": True}, "description": "u = -10 dy_a: extra derivative feedback at the actuator"}
    (out / "dkd10.json").write_text(json.dumps(ctrl, indent=1) + "\n")


if __name__ == "__main__":
    main()
