"""Discrete-time controllers: the formulas against scipy/python-control, the generated C against
the Python simulation (compiled with the system compiler), and the sampled loop's b_max."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import control
import numpy as np
import pytest
import scipy.signal

from app.engine.core.errors import EngineError
from app.engine.core.statespace import StateSpace
from app.engine.synthesis.ccode import c_code
from app.engine.synthesis.discrete import (
    continuous_b_max,
    discretize,
    sampled_b_max,
    sampled_loop,
)
from tests.helpers import published_models

RNG = np.random.default_rng(16)
AK = np.array([[-300.0, 120.0, 0.0], [-120.0, -300.0, 40.0], [0.0, 10.0, -900.0]])
BK = RNG.standard_normal((3, 2))
CK = RNG.standard_normal((1, 3))
DK = RNG.standard_normal((1, 2))


@pytest.mark.parametrize(("method", "scipy_method"), [("zoh", "zoh"), ("tustin", "bilinear")])
def test_discretisation_matches_scipy(method: str, scipy_method: str) -> None:
    T = 2e-4
    dc = discretize(AK, BK, CK, DK, T, method)
    Ad, Bd, Cd, Dd, _ = scipy.signal.cont2discrete((AK, BK, CK, DK), T, method=scipy_method)
    # realisations may differ for tustin; the transfer function may not
    w = np.geomspace(1.0, 0.9 * np.pi / T, 50)
    z = np.exp(1j * w * T)
    theirs = np.array([Cd @ np.linalg.solve(zk * np.eye(3) - Ad, Bd) + Dd for zk in z]).transpose(1, 2, 0)
    np.testing.assert_allclose(dc.frequency_response(w), theirs, rtol=1e-11)


def test_prewarp_is_exact_at_its_frequency() -> None:
    T, w0 = 1e-3, 900.0
    dc = discretize(AK, BK, CK, DK, T, "prewarp", prewarp_rad_s=w0)
    cont = CK @ np.linalg.solve(1j * w0 * np.eye(3) - AK, BK) + DK
    np.testing.assert_allclose(dc.frequency_response([w0])[:, :, 0], cont, rtol=1e-12)
    # plain Tustin is not (frequency warping), python-control's prewarped c2d agrees with ours
    plain = discretize(AK, BK, CK, DK, T, "tustin").frequency_response([w0])[:, :, 0]
    assert np.max(np.abs(plain - cont)) > 1e-4 * np.max(np.abs(cont))
    pc = control.sample_system(control.ss(AK, BK, CK, DK), T, method="bilinear", prewarp_frequency=w0)
    np.testing.assert_allclose(pc(np.exp(1j * w0 * T)), cont, rtol=1e-10)


def test_refusals_name_the_field() -> None:
    for kwargs, field in [
        ({"sample_time_s": 0.0}, "sample_time_s"),
        ({"sample_time_s": float("nan")}, "sample_time_s"),
        ({"sample_time_s": 1e-3, "method": "euler"}, "method"),
        ({"sample_time_s": 1e-3, "method": "prewarp"}, "prewarp_rad_s"),
        ({"sample_time_s": 1e-3, "method": "prewarp", "prewarp_rad_s": 4000.0}, "prewarp_rad_s"),  # > pi/T
        ({"sample_time_s": 1e-3, "method": "zoh", "prewarp_rad_s": 100.0}, "prewarp_rad_s"),
    ]:
        with pytest.raises(EngineError) as exc:
            discretize(AK, BK, CK, DK, **kwargs)
        assert exc.value.field == field


@pytest.mark.skipif(shutil.which("gcc") is None and shutil.which("cc") is None, reason="no C compiler")
@pytest.mark.parametrize("order", [3, 0])
def test_generated_c_matches_the_python_simulation(tmp_path: Path, order: int) -> None:
    A, B, C = (AK, BK, CK) if order else (np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((1, 0)))
    dc = discretize(A, B, C, DK, 1e-4, "zoh", inputs=["y_a", "y_t"], outputs=["u"])
    code = c_code(dc, "rig_ctrl")
    (tmp_path / code.header_name).write_text(code.header)
    (tmp_path / code.source_name).write_text(code.source)
    (tmp_path / "main.c").write_text(
        '#include <stdio.h>\n#include "rig_ctrl.h"\n'
        "int main(void) {\n  rig_ctrl_state s; double y[RIG_CTRL_NY], u[RIG_CTRL_NU]; int n, k, j;\n"
        "  rig_ctrl_init(&s);\n  if (scanf(\"%d\", &n) != 1) return 1;\n"
        "  for (k = 0; k < n; ++k) {\n    for (j = 0; j < RIG_CTRL_NY; ++j) if (scanf(\"%lf\", &y[j]) != 1) return 1;\n"
        "    rig_ctrl_step(&s, y, u);\n    for (j = 0; j < RIG_CTRL_NU; ++j) printf(\"%.17g\\n\", u[j]);\n  }\n"
        "  return 0;\n}\n")
    cc = shutil.which("gcc") or shutil.which("cc")
    exe = tmp_path / "ctrl"
    build = subprocess.run([cc, "-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror", "-O2", "-o", str(exe),
                            str(tmp_path / "main.c"), str(tmp_path / code.source_name)],
                           capture_output=True, text=True, timeout=60)
    assert build.returncode == 0, build.stderr
    # a recorded input: a chirp-like measured signal with noise, 2000 samples
    t = np.arange(2000) * 1e-4
    y = np.column_stack([np.sin(2 * np.pi * (20 + 400 * t) * t), 0.3 * np.cos(900 * t)]) + \
        1e-3 * RNG.standard_normal((t.size, 2))
    text = f"{t.size}\n" + "\n".join(f"{float(a)!r} {float(b)!r}" for a, b in y) + "\n"
    run = subprocess.run([str(exe)], input=text, capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    u_c = np.array([float(v) for v in run.stdout.split()]).reshape(-1, 1)
    u_py = dc.simulate(y)
    np.testing.assert_allclose(u_c, u_py, rtol=0, atol=1e-12 * float(np.max(np.abs(u_py))))


def _eq520() -> StateSpace:
    e = published_models()["eq_5_20_identified"]
    return StateSpace.from_arrays(e["A"], np.column_stack([e["B_u"], e["B_w"]]), np.eye(4), None, ["u", "w"],
                                  ["y_a", "y_t", "dy_a", "dy_t"], {"length": "mm"})


#: A stabilising state-feedback gain on eq. 5.20 (the LQ design of the synthesis engine, rounded).
K_LQ = np.array([[-4.44392667e03, 2.20620171e03, -1.88371813e01, -1.69400144e-01]])
Y = ["y_a", "y_t", "dy_a", "dy_t"]


def test_sampled_b_max_approaches_the_continuous_one() -> None:
    sys_ = _eq520()
    empty = (np.zeros((0, 0)), np.zeros((0, 4)), np.zeros((1, 0)))
    b_cont = continuous_b_max(sys_, *empty, K_LQ, Y, ["u"])
    assert b_cont is not None
    errors = []
    for T in (1e-4, 1e-5, 1e-6):
        dc = discretize(*empty, K_LQ, T, "tustin", inputs=Y, outputs=["u"])
        loop = sampled_loop(sys_, dc)
        assert loop.stable and loop.delay_samples == 1
        errors.append(abs(sampled_b_max(loop).b_max / b_cont - 1.0))
    # first order in T: each decade shrinks the error about tenfold
    assert errors[0] > errors[1] > errors[2]
    assert errors[1] < 0.2 * errors[0] and errors[2] < 0.2 * errors[1] and errors[2] < 1e-4


def test_sampled_open_loop_is_the_zoh_plant() -> None:
    """With K = 0 the loop is the plant sampled with a hold: compare with python-control's c2d."""
    sys_ = _eq520()
    T = 2e-4
    dc = discretize(np.zeros((0, 0)), np.zeros((0, 4)), np.zeros((1, 0)), np.zeros((1, 4)), T, "zoh",
                    inputs=Y, outputs=["u"])
    loop = sampled_loop(sys_, dc)
    sub = sys_.select(["y_t"], ["w"])
    pc = control.sample_system(control.ss(sub.A, sub.B, sub.C, sub.D), T, method="zoh")
    w = np.geomspace(10.0, np.pi / T, 80)
    theirs = pc(np.exp(1j * w * T))
    np.testing.assert_allclose(loop.response(w), theirs, rtol=1e-9, atol=1e-9 * float(np.max(np.abs(theirs))))
    # and its b_max at this T is Tlusty's limit of that discrete response: an independent dense search
    bm = sampled_b_max(loop)
    coarse = np.linspace(1.0, np.pi / T, 20001)
    re = pc(np.exp(1j * coarse * T)).real
    k = int(np.argmin(re))
    fine = np.linspace(coarse[max(k - 1, 0)], coarse[min(k + 1, coarse.size - 1)], 20001)
    b_dense = -1.0 / (2.0 * np.min(pc(np.exp(1j * fine * T)).real))
    assert bm.b_max <= b_dense * (1 + 1e-12)
    np.testing.assert_allclose(bm.b_max, b_dense, rtol=1e-8)
    np.testing.assert_allclose(bm.chatter_frequency_rad_s, fine[np.argmin(pc(np.exp(1j * fine * T)).real)], rtol=1e-5)
