"""CLI files in and out: ``--plot`` figures of every verb (valid file of the asked type, the expected
number of traces), ``hilstab export`` and ``hilstab controller discretize``."""

from __future__ import annotations

import io
import json
import re
from pathlib import Path

import numpy as np
import pytest
import scipy.io

from app.cli.main import main
from app.engine.core.fdata import FrequencyData
from app.engine.core.frequency import frequency_response
from app.engine.io.export import write_long_csv
from tests.helpers import small_rig_doc, two_mode_truth

MAGIC = {".svg": b"<?xml", ".png": b"\x89PNG\r\n\x1a\n", ".pdf": b"%PDF-"}
TRUTH = two_mode_truth()  # u, w -> y_a, y_t; 204 and 546 rad/s


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def traces(path: Path) -> int:
    return len(re.findall(r'id="trace-', path.read_text()))


def check_file(path: Path) -> None:
    data = path.read_bytes()
    assert data.startswith(MAGIC[path.suffix]), path
    if path.suffix == ".svg":
        assert data.rstrip().endswith(b"</svg>")
    if path.suffix == ".pdf":
        assert data.rstrip().endswith(b"%%EOF")


@pytest.fixture
def files(tmp_path: Path) -> dict[str, Path]:
    model = tmp_path / "truth.json"
    model.write_text(json.dumps({"name": "truth", **TRUTH.to_dict()}))
    other = tmp_path / "other.json"
    d = TRUTH.to_dict()
    d["A"] = (np.array(d["A"]) * 1.02).tolist()
    other.write_text(json.dumps({"name": "stiffer", **d}))
    w = np.geomspace(100.0, 1000.0, 150)
    rng = np.random.default_rng(16)
    g = frequency_response(TRUTH, w)
    g = g * (1 + 0.01 * (rng.standard_normal(g.shape) + 1j * rng.standard_normal(g.shape)))
    fd = FrequencyData(w, tuple((o, i) for o in TRUTH.outputs for i in TRUTH.inputs), g.reshape(4, -1),
                       np.abs(g.reshape(4, -1)) * 0.01)
    meas = tmp_path / "meas.csv"
    meas.write_text(write_long_csv([fd]))
    rig = tmp_path / "rig.json"
    rig.write_text(json.dumps(small_rig_doc()))
    return {"model": model, "other": other, "meas": meas, "rig": rig, "dir": tmp_path}


def test_frf_plot_with_overlay(files: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    for ext in (".svg", ".png", ".pdf"):
        out = files["dir"] / f"frf{ext}"
        code, _, err = run(capsys, "frf", str(files["model"]), "--omega-min", "100", "--omega-max", "1000",
                           "--points", "50", "--outputs", "y_t", "--overlay", str(files["meas"]), "--plot", str(out))
        assert code == 0, err
        check_file(out)
    # y_t/u and y_t/w, model and measured, magnitude and phase
    assert traces(files["dir"] / "frf.svg") == 2 * 2 * 2
    code, _, err = run(capsys, "frf", str(files["model"]), "--omega", "100", "--plot", str(files["dir"] / "f.jpg"))
    assert code == 2 and ".svg, .png, .pdf" in err


def test_root_locus_and_lobes_plots(files: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    out = files["dir"] / "rl.svg"
    code, text, err = run(capsys, "root-locus", str(files["model"]), "--input", "u", "--output", "y_a",
                          "--gain-max", "100", "--points", "40", "--json", "--plot", str(out))
    assert code == 0, err
    r = json.loads(text)
    check_file(out)
    assert traces(out) == len(r["branches"]) + 1 + (1 if r["zeros"] else 0)
    out = files["dir"] / "lobes.pdf"
    code, text, err = run(capsys, "lobes", str(files["model"]), "--json", "--plot", str(out))
    assert code == 0, err
    check_file(out)
    svg = files["dir"] / "lobes.svg"
    code, text, err = run(capsys, "lobes", str(files["model"]), "--json", "--plot", str(svg))
    r = json.loads(text)
    assert traces(svg) == len(r["lobes"]) + 2  # lobes, envelope, asymptote
    mill = files["dir"] / "milling.svg"
    code, text, err = run(capsys, "lobes", str(files["model"]), "--milling-teeth", "2", "--kt", "600", "--json",
                          "--plot", str(mill))
    assert code == 0, err
    r = json.loads(text)
    assert traces(mill) == len(r["lobes"]) + 2 + len(r["milling"]["lobes"]) + 2


def test_rig_root_locus_plot(files: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    out = files["dir"] / "rig.svg"
    code, text, err = run(capsys, "rig", "root-locus", str(files["rig"]), "--points", "30", "--json",
                          "--plot", str(out))
    assert code == 0, err
    r = json.loads(text)
    check_file(out)
    assert traces(out) == len(r["branches"]) + (1 if r["open_loop_poles"] else 0) + (1 if r["zeros"] else 0)
    assert any(b["label"] for b in r["branches"]) and "tool" in out.read_text()


def test_identify_compare_and_diagnose_plots(files: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    out = files["dir"] / "id.svg"
    code, _, err = run(capsys, "identify", str(files["meas"]), "--order", "4", "--plot", str(out))
    assert code == 0, err
    check_file(out)
    assert traces(out) == 4 * 3  # per channel: data, model, residual
    out = files["dir"] / "cmp.png"
    code, _, err = run(capsys, "compare", str(files["meas"]), str(files["model"]), str(files["other"]),
                       "--plot", str(out))
    assert code == 0, err
    check_file(out)
    svg = files["dir"] / "cmp.svg"
    run(capsys, "compare", str(files["meas"]), str(files["model"]), str(files["other"]), "--plot", str(svg))
    assert traces(svg) == 4 * (1 + 2 * 2)  # per channel: data, two models, two residuals
    out = files["dir"] / "diag.svg"
    code, text, err = run(capsys, "diagnose", str(files["other"]), str(files["meas"]), "--json", "--plot", str(out))
    assert code == 0, err
    r = json.loads(text)
    check_file(out)
    assert traces(out) == 4 * (2 if r["augmented_model"] else 1)


def test_export_and_convert(files: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    d = files["dir"]
    code, _, err = run(capsys, "export", str(files["model"]), "--format", "mat", "-o", str(d / "m.mat"))
    assert code == 0, err
    m = scipy.io.loadmat(d / "m.mat")
    np.testing.assert_array_equal(m["B"], TRUTH.B)
    # a measurement through UFF 58 and back to CSV keeps every number
    code, _, err = run(capsys, "export", str(files["meas"]), "--format", "uff58", "-o", str(d / "m.uff"))
    assert code == 0, err
    code, _, err = run(capsys, "export", str(d / "m.uff"), "--format", "csv", "-o", str(d / "back.csv"))
    assert code == 0, err
    a, b = (np.loadtxt(io.StringIO(p.read_text()), delimiter=",", skiprows=1, usecols=(0, 3, 4))
            for p in (files["meas"], d / "back.csv"))
    np.testing.assert_allclose(b, a, rtol=1e-15)
    code, _, err = run(capsys, "export", str(d / "m.uff"), "--format", "csv", "--channel-map", '{"nope": "x"}')
    assert code == 2 and "channel_map" in err


def test_controller_discretize_writes_compilable_files(files: dict[str, Path],
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    d = files["dir"]
    ctrl = d / "ctrl.json"
    ctrl.write_text(json.dumps({"controller": {"K": [[0.0, 0.0]], "inputs": ["y_a", "y_t"], "outputs": ["u"]}}))
    code, text, err = run(capsys, "controller", "discretize", str(ctrl), "--sample-time", "1e-5", "--model",
                          str(files["model"]), "--out-dir", str(d / "code"), "--prefix", "rig", "--json")
    assert code == 0, err
    r = json.loads(text)
    assert r["closed_loop"]["stable"] and r["closed_loop"]["b_max"] > 0
    assert sorted(p.name for p in (d / "code").iterdir()) == ["rig.c", "rig.h", "rig.json", "rig.mat"]
    assert json.loads((d / "code" / "rig.json").read_text())["sample_time_s"] == 1e-5
    code, _, err = run(capsys, "controller", "discretize", str(ctrl), "--sample-time", "-1")
    assert code == 2 and "sample_time_s" in err


def test_robust_bmax_histogram(files: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    out = files["dir"] / "robust.svg"
    code, text, err = run(capsys, "robust-bmax", str(files["rig"]), "--param", "materials.al.E_Pa=normal(7e10,2e9)",
                          "--samples", "16", "--json", "--plot", str(out))
    assert code == 0, err
    r = json.loads(text)
    check_file(out)
    # the histogram, the nominal b_max and the P5, P50, P95 lines
    assert traces(out) == 2 + len({"5", "50", "95"} & set(r["b_max"]["percentiles"]))
    assert sum(r["histogram"]["counts"]) == 16


def test_json_measurement_takes_the_reading_options(files: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    from app.engine.core.fdata import parse_frf_csv

    (fd,) = parse_frf_csv(files["meas"].read_text())
    meas = files["dir"] / "meas.json"
    meas.write_text(json.dumps(fd.to_dict()))
    code, out, err = run(capsys, "export", str(meas), "--format", "csv", "--channel-map", '{"y_t": "tip"}')
    assert code == 0, err
    assert ",tip,w," in out and ",y_t," not in out
