"""Mutation-driven tests of app.engine.synthesis.ccode (docs/testing.md).

The generated C is compiled with the system compiler (strict C99, warnings as errors) and
run against a direct simulation of the difference equations written here; the numbers in
the source are parsed back and compared bit for bit with the controller's matrices.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from app.engine.core.errors import InvalidParameterError
from app.engine.synthesis.ccode import _num, c_code
from app.engine.synthesis.discrete import DiscreteController, discretize

CC = shutil.which("gcc") or shutil.which("cc")
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler")

RNG = np.random.default_rng(1818)


def _controller(nx: int, ny: int, nu: int, names: bool = True) -> DiscreteController:
    """A discrete controller of the given sizes with distinct, non-round entries (stable A)."""
    A = 0.5 * np.eye(nx) + 0.1 * RNG.standard_normal((nx, nx)) if nx else np.zeros((0, 0))
    B = RNG.standard_normal((nx, ny))
    C = RNG.standard_normal((nu, nx))
    D = RNG.standard_normal((nu, ny))
    ins = tuple(f"y{k}*/ end" for k in range(ny)) if names else tuple(f"y{k}" for k in range(ny))
    outs = tuple(f"u{k}" for k in range(nu))
    return DiscreteController(A, B, C, D, 1e-4, "prewarp", 300.0, ins, outs)


def _direct(ctrl: DiscreteController, y: np.ndarray) -> np.ndarray:
    """u[k] = C x[k] + D y[k], x[k+1] = A x[k] + B y[k] from x = 0, entry by entry."""
    nx = ctrl.A.shape[0]
    x = [0.0] * nx
    out = []
    for yk in y:
        u = [sum(ctrl.C[i, j] * x[j] for j in range(nx)) + sum(ctrl.D[i, j] * yk[j] for j in range(len(yk)))
             for i in range(ctrl.D.shape[0])]
        x = [sum(ctrl.A[i, j] * x[j] for j in range(nx)) + sum(ctrl.B[i, j] * yk[j] for j in range(len(yk)))
             for i in range(nx)]
        out.append(u)
    return np.array(out)


def _compile_and_run(tmp_path: Path, ctrl: DiscreteController, prefix: str, y: np.ndarray) -> np.ndarray:
    code = c_code(ctrl, prefix)
    assert (code.header_name, code.source_name) == (f"{prefix}.h", f"{prefix}.c")
    (tmp_path / code.header_name).write_text(code.header)
    (tmp_path / code.source_name).write_text(code.source)
    P = prefix.upper()
    (tmp_path / "main.c").write_text(
        f'#include <stdio.h>\n#include "{prefix}.h"\n'
        f"int main(void) {{\n  {prefix}_state s; double y[{P}_NY], u[{P}_NU]; int n, k, j;\n"
        f"  for (j = 0; j < {max(ctrl.order, 1)}; ++j) s.x[j] = 12345.0;\n"   # init must clear it
        f"  {prefix}_init(&s);\n  if (scanf(\"%d\", &n) != 1) return 1;\n"
        f"  for (k = 0; k < n; ++k) {{\n    for (j = 0; j < {P}_NY; ++j) if (scanf(\"%lf\", &y[j]) != 1) return 1;\n"
        f"    {prefix}_step(&s, y, u);\n    for (j = 0; j < {P}_NU; ++j) printf(\"%.17g\\n\", u[j]);\n  }}\n"
        f"  printf(\"%d %d %d %.17g\\n\", {P}_NX, {P}_NY, {P}_NU, {P}_SAMPLE_TIME_S);\n"
        "  return 0;\n}\n")
    exe = tmp_path / "ctrl"
    build = subprocess.run([CC, "-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror", "-O0", "-o", str(exe),
                            str(tmp_path / "main.c"), str(tmp_path / code.source_name)],
                           capture_output=True, text=True, timeout=60)
    assert build.returncode == 0, build.stderr
    text = f"{len(y)}\n" + "\n".join(" ".join(repr(float(v)) for v in row) for row in y) + "\n"
    run = subprocess.run([str(exe)], input=text, capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    lines = run.stdout.split("\n")
    nx, ny, nu, T = lines[-2].split()
    assert (int(nx), int(ny), int(nu)) == (ctrl.order, len(ctrl.inputs), len(ctrl.outputs))
    assert float(T) == ctrl.sample_time_s
    return np.array([float(v) for v in lines[:-2]]).reshape(len(y), len(ctrl.outputs))


@needs_cc
@pytest.mark.parametrize("nx,ny,nu", [(2, 3, 1), (3, 1, 2), (0, 2, 3)])
def test_compiled_code_computes_the_difference_equations(tmp_path: Path, nx: int, ny: int, nu: int) -> None:
    # rectangular sizes: a loop over the wrong dimension reads past an array or skips entries
    ctrl = _controller(nx, ny, nu)
    y = RNG.standard_normal((40, ny))
    u_c = _compile_and_run(tmp_path, ctrl, "ctl_x", y)
    u_ref = _direct(ctrl, y)
    np.testing.assert_allclose(u_c, u_ref, rtol=0, atol=1e-13 * float(np.max(np.abs(u_ref))))


def _arrays(source: str, prefix: str) -> dict[str, np.ndarray]:
    out = {}
    for name in "ABCD":
        m = re.search(rf"static const double {prefix}_{name}\[(\d+)\]\[(\d+)\] = \{{\n(.*?)\n\}};", source, re.S)
        assert m is not None, name
        r, c = int(m.group(1)), int(m.group(2))
        rows = re.findall(r"\{([^{}]*)\}", m.group(3))
        vals = np.array([[float(v) for v in row.split(",")] for row in rows])
        assert vals.shape == (r, c)
        out[name] = vals
    return out


@pytest.mark.parametrize("nx,ny,nu", [(2, 3, 1), (0, 1, 2)])
def test_source_arrays_are_the_matrices_to_the_last_bit(nx: int, ny: int, nu: int) -> None:
    ctrl = _controller(nx, ny, nu)
    src = c_code(ctrl, "k").source
    arr = _arrays(src, "k")
    for name, M in zip("ABCD", (ctrl.A, ctrl.B, ctrl.C, ctrl.D), strict=True):
        r, c = M.shape
        want = np.zeros((max(r, 1), max(c, 1)))   # a zero-size dimension is padded to 1 with zeros
        want[:r, :c] = M
        assert arr[name].shape == want.shape
        assert np.array_equal(arr[name], want), name   # 17 digits: the IEEE round trip


@pytest.mark.parametrize("v", [0.0, -0.0, 1.0, -3.0, 2.0 ** 53, 1e300, -2.5e-310, 5e-324, 0.1, 1.0 / 3.0,
                               123456789.0, 1e16, 1e17, 1e22, -1e-20, float(np.pi)])
def test_numbers_are_c_double_constants_that_round_trip(v: float) -> None:
    text = _num(v)
    assert float(text) == v and str(float(text)) == str(v)   # the same double (and sign of zero)
    # a C floating constant (a decimal point or an exponent), not an int literal
    assert re.fullmatch(r"-?(\d+\.\d*|\d*\.\d+|\d+)([eE][-+]?\d+)?", text)
    assert re.search(r"[.eE]", text)


def test_header_documents_the_controller() -> None:
    ctrl = _controller(2, 3, 1)
    h = c_code(ctrl, "rig_c").header
    assert "#ifndef RIG_C_H\n#define RIG_C_H" in h and h.rstrip().endswith("#endif /* RIG_C_H */")
    assert "#define RIG_C_NX 2\n#define RIG_C_NY 3\n#define RIG_C_NU 1\n" in h
    assert "#define RIG_C_SAMPLE_TIME_S 0.0001\n" in h
    assert "Sample time 0.0001 s, discretised by prewarp (prewarp at 300.0 rad/s)." in h
    # the channel names in the comment, with a "*/" defused so that the comment goes on
    assert "Inputs:  y[0] = y0* / end, y[1] = y1* / end, y[2] = y2* / end\n" in h
    assert "Outputs: u[0] = u0\n" in h
    assert h.count("*/") == h.count("/*")
    assert "double x[2]; /* controller state (2 used) */" in h
    assert "} rig_c_state;" in h
    assert "void rig_c_init(rig_c_state *state);" in h
    assert "void rig_c_step(rig_c_state *state, const double y[RIG_C_NY], double u[RIG_C_NU]);" in h
    static = DiscreteController(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.ones((1, 1)),
                                0.5, "tustin", None, ("y",), ("u",))
    hs = c_code(static, "s").header
    assert "discretised by tustin.\n" in hs and "prewarp at" not in hs
    assert "double x[1]; /* controller state (0 used) */" in hs and "#define S_NX 0\n" in hs


@pytest.mark.parametrize("nx", [0, 1, 3])
def test_state_storage_is_the_header_size(nx: int) -> None:
    # the struct holds max(nx, 1) doubles; init and the step's buffer use exactly that many
    ctrl = _controller(nx, 1, 1, names=False)
    code = c_code(ctrl, "q")
    size = max(nx, 1)
    assert f"double x[{size}]; /* controller state ({nx} used) */" in code.header
    assert f"for (i = 0; i < {size}; ++i) {{\n        state->x[i] = 0.0;" in code.source
    assert f"double next[{size}];" in code.source


def test_several_outputs_in_header() -> None:
    h = c_code(_controller(1, 1, 3, names=False), "m").header
    assert "Outputs: u[0] = u0, u[1] = u1, u[2] = u2\n" in h


def test_zoh_method_in_header() -> None:
    dc = discretize([[-1.0]], [[1.0]], [[1.0]], [[0.0]], 0.01, "zoh")
    assert "discretised by zoh.\n" in c_code(dc).header


def test_default_prefix_and_to_dict() -> None:
    ctrl = _controller(1, 1, 1, names=False)
    code = c_code(ctrl)
    assert (code.prefix, code.header_name, code.source_name) == ("hilstab_ctrl", "hilstab_ctrl.h", "hilstab_ctrl.c")
    assert "void hilstab_ctrl_step(hilstab_ctrl_state *state" in code.source
    assert code.to_dict() == {"prefix": "hilstab_ctrl", "header_name": "hilstab_ctrl.h", "header": code.header,
                              "source_name": "hilstab_ctrl.c", "source": code.source}
    assert code.source.startswith('/* hilstab_ctrl.c: generated by hilstab; see hilstab_ctrl.h. */\n'
                                  '#include "hilstab_ctrl.h"\n')


@pytest.mark.parametrize("prefix", ["a", "_", "A_b9", "x" * 31])
def test_c_identifiers_are_accepted(prefix: str) -> None:
    assert c_code(_controller(1, 1, 1, names=False), prefix).prefix == prefix


@pytest.mark.parametrize("prefix", ["", "9a", "a-b", "a b", "x" * 32, "ab\n", "é"])
def test_other_prefixes_are_refused(prefix: str) -> None:
    with pytest.raises(InvalidParameterError) as exc:
        c_code(_controller(1, 1, 1, names=False), prefix)
    assert exc.value.field == "prefix"
    assert "C identifier" in exc.value.detail and repr(prefix) in exc.value.detail
