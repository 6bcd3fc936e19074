"""Write the README's "Files in and out" tour input: a UFF 58 file as modal-test software writes it.

Run: ``python docs/scripts/files_tour.py FILE`` with the checkout's ``.venv`` python (the README
tour runs ``python "$HILSTAB_CHECKOUT/docs/scripts/files_tour.py" modal-test.uff``).

The "rig" is the identified model of eq. (5.20) (``app/data/published_models.json``, mm and
N). An impact test at node 12, direction +1 (the cutting-force point, the model's input w)
with accelerometers at node 1 (+1, the actuator side, y_a) and node 2 (+1, the tool tip,
y_t) gives two FRF records (function type 4) of *accelerance* in m/s^2 per N on 400 lines
from 4 to 240 Hz, each followed by its coherence (function type 6), in binary ``58b``
records; no entity names are set, so the channels are named ``NODE:DIR``. The
accelerance is the model's receptance times (j omega)^2, converted from mm to m, with 0.5 %
complex Gaussian noise (seed 16). Nothing is fetched.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
from importlib import resources

import numpy as np
import pyuff

F_HZ = np.linspace(4.0, 240.0, 400)


def main(path: str) -> None:
    d = json.loads(resources.files("app.data").joinpath("published_models.json").read_text())["eq_5_20_identified"]
    A = np.array(d["A"], dtype=float)
    b_w = np.array(d["B_w"], dtype=float)
    w = 2 * np.pi * F_HZ
    rng = np.random.default_rng(16)
    sets = []
    for node, row in ((1, 0), (2, 1)):  # y_a, y_t: C = I picks state 0 and 1
        g_mm = np.array([np.linalg.solve(1j * wk * np.eye(4) - A, b_w)[row] for wk in w])
        acc = g_mm * (1j * w) ** 2 * 1e-3  # m/s^2 per N
        acc = acc * (1 + 0.005 * (rng.standard_normal(w.size) + 1j * rng.standard_normal(w.size)) / np.sqrt(2))
        common = dict(binary=1, rsp_node=node, rsp_dir=1, ref_node=12, ref_dir=1, x=F_HZ,
                      abscissa_spec_data_type=18, abscissa_axis_units_lab="Hz", id1="impact test, tour")
        sets.append(pyuff.prepare_58(func_type=4, data=acc, ordinate_spec_data_type=12,
                                     ordinate_axis_units_lab="m/s^2", orddenom_spec_data_type=13,
                                     orddenom_axis_units_lab="N", **common))
        sets.append(pyuff.prepare_58(func_type=6, data=np.clip(0.999 - 0.02 * rng.random(w.size), 0, 1),
                                     ordinate_spec_data_type=0, orddenom_spec_data_type=0, **common))
    if os.path.exists(path):
        os.unlink(path)  # pyuff appends
    with tempfile.TemporaryDirectory() as tmp:
        tmp_path = os.path.join(tmp, "out.uff")
        pyuff.UFF(tmp_path).write_sets(sets, "add", force_double=True)
        with open(tmp_path, "rb") as src, open(path, "wb") as dst:
            dst.write(src.read())
    print(f"wrote {path}: {len(sets)} dataset 58 records (2 accelerance FRFs in m/s^2/N, 2 coherences), "
          f"{F_HZ.size} lines {F_HZ[0]:g}-{F_HZ[-1]:g} Hz")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "modal-test.uff")
