"""Write the files of the README's diagnosis tour: a model and a "measurement" of a rig it misses.

Run: ``python docs/scripts/diagnosis_tour.py DIR`` with the checkout's ``.venv`` python (the
README tour runs it from its temporary folder as
``python "$HILSTAB_CHECKOUT/docs/scripts/diagnosis_tour.py" tour``); DIR is made if missing.

* ``DIR/model.json``: the identified 4-state model of eq. (5.20) (inputs u, w; outputs
  y_a, y_t, dy_a, dy_t), as the body of ``POST /api/v1/models``;
* ``DIR/measured.csv``: what a rig differing from it in two ways would measure on the
  2 x 2 displacement channels, 600 log-spaced points from 20 to 3000 rad/s, with a std
  column: its tool bending mode sits at 528 rad/s with zeta 0.014 (the model: 542 rad/s,
  0.0106) and the data acquisition adds a 0.3 ms delay on every channel; complex
  Gaussian noise of 1 % of |G| plus 0.2 % of the channel's peak.

Nothing is fetched: the "truth" is the model with its tool mode moved in the modal sum
(eq. 5.11: residues kept) and the delay multiplied in, evaluated by python-control.
"""

from __future__ import annotations

import json
import sys
from importlib import resources
from pathlib import Path

import control
import numpy as np

OMEGA = np.geomspace(20.0, 3000.0, 600)
CHANNELS = (("y_a", "u"), ("y_a", "w"), ("y_t", "u"), ("y_t", "w"))
TOOL_MODE = (528.0, 0.014)
DELAY_S = 0.3e-3


def main(out_dir: str) -> None:
    d = json.loads(resources.files("app.data").joinpath("published_models.json").read_text())["eq_5_20_identified"]
    A = np.array(d["A"], dtype=float)
    B = np.column_stack([d["B_u"], d["B_w"]])
    C = np.eye(4)
    outputs, inputs = ["y_a", "y_t", "dy_a", "dy_t"], ["u", "w"]
    model = {"name": "eq-5.20 (tour)", "A": A.tolist(), "B": B.tolist(), "C": C.tolist(),
             "inputs": inputs, "outputs": outputs, "units": {"length": "m", "force": "N", "time": "s"}}
    g = np.asarray(control.ss(A, B, C, np.zeros((4, 2)))(1j * OMEGA)).reshape(4, 2, -1)
    lam, V = np.linalg.eig(A)
    W = np.linalg.inv(V)
    k = max((i for i in range(4) if lam[i].imag > 0), key=lambda i: abs(lam[i]))  # the tool mode
    wn, z = TOOL_MODE
    new = complex(-z * wn, wn * np.sqrt(1 - z * z))
    s = 1j * OMEGA
    rng = np.random.default_rng(2026)
    rows = ["omega_rad_s,output,input,real,imag,std"]
    for o, i in CHANNELS:
        oi, ii = outputs.index(o), inputs.index(i)
        R = (C[oi] @ V[:, k]) * (W[k] @ B[:, ii])
        G = g[oi, ii] + R / (s - new) + np.conj(R) / (s - np.conj(new)) - R / (s - lam[k]) - np.conj(R) / (s - np.conj(lam[k]))
        G = G * np.exp(-s * DELAY_S)
        sigma = 0.01 * np.abs(G) + 0.002 * np.max(np.abs(G))
        G = G + sigma / np.sqrt(2) * (rng.standard_normal(G.size) + 1j * rng.standard_normal(G.size))
        rows += [f"{w:.10g},{o},{i},{x.real:.10g},{x.imag:.10g},{sd:.6g}" for w, x, sd in zip(OMEGA, G, sigma, strict=True)]
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "model.json").write_text(json.dumps(model))
    (out / "measured.csv").write_text("\n".join(rows) + "\n")
    print(f"wrote {out / 'model.json'} and {out / 'measured.csv'}")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "tour")
