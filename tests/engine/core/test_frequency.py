"""Fast frequency responses against the analytic formula and a direct dense solve per frequency."""

from __future__ import annotations

import numpy as np
import pytest

from app.engine.core import frequency
from app.engine.core.errors import InvalidParameterError, NonFiniteError, UnknownChannelError
from app.engine.core.statespace import StateSpace
from tests.helpers import lightly_damped


def direct(sys: StateSpace, omega: np.ndarray) -> np.ndarray:
    """One dense complex solve per frequency: slow and simple, the reference."""
    n = sys.n_states
    out = np.empty((len(sys.outputs), len(sys.inputs), omega.size), dtype=complex)
    for k, w in enumerate(omega):
        out[:, :, k] = sys.C @ np.linalg.solve(1j * w * np.eye(n) - sys.A, sys.B) + sys.D
    return out


def max_rel_err(got: np.ndarray, ref: np.ndarray) -> float:
    """Largest error relative to each entry's magnitude."""
    return float(np.max(np.abs(got - ref) / np.abs(ref)))


def test_oscillator_matches_the_analytic_response() -> None:
    wn, zeta = 204.0, 0.05
    sys = StateSpace.from_arrays([[0.0, 1.0], [-wn**2, -2 * zeta * wn]], [[0.0], [1.0]], [[1.0, 0.0]])
    w = np.array([1.0, 100.0, wn, 300.0, 5000.0])
    ref = 1.0 / (wn**2 - w**2 + 2j * zeta * wn * w)
    for method in ("auto", "modal", "schur"):
        g = frequency.frequency_response(sys, w, method=method)
        assert g.shape == (1, 1, 5)
        np.testing.assert_allclose(g[0, 0], ref, rtol=1e-10)


@pytest.mark.parametrize("n_modes,seed", [(2, 0), (10, 1), (50, 2), (100, 3)])
def test_fast_paths_agree_with_direct_solves(n_modes: int, seed: int) -> None:
    sys = lightly_damped(n_modes, seed)
    w = np.concatenate([np.logspace(1, 4, 60), [0.0]])
    ref = direct(sys, w)
    for method in ("auto", "modal", "schur"):
        g = frequency.frequency_response(sys, w, method=method)
        assert max_rel_err(g, ref) < 1e-9, method


def test_200_states_at_10000_frequencies_is_accurate() -> None:
    sys = lightly_damped(100, seed=4)
    w = np.logspace(1, 4, 10_000)
    ev = frequency.evaluator(sys)
    assert ev.method == "modal"
    g = ev.at(w)
    idx = np.linspace(0, w.size - 1, 40).astype(int)
    assert max_rel_err(g[:, :, idx], direct(sys, w[idx])) < 1e-9
    # including right at the lightest-damped resonance
    lam = np.linalg.eigvals(sys.A)
    w_res = np.abs(lam[np.argmin(-lam.real / np.abs(lam))].imag)
    assert max_rel_err(ev.at([w_res]), direct(sys, np.array([w_res]))) < 1e-9


def test_defective_matrix_falls_back_to_schur() -> None:
    """A Jordan block has no eigenvector basis: the modal path must not be used."""
    A = np.array([[-1.0, 1.0, 0.0], [0.0, -1.0, 1.0], [0.0, 0.0, -1.0]])
    sys = StateSpace.from_arrays(A, [[0.0], [0.0], [1.0]], [[1.0, 0.0, 0.0]])
    ev = frequency.evaluator(sys)
    assert ev.method == "schur"
    w = np.array([0.0, 0.5, 1.0, 10.0])
    # analytic: G(s) = 1 / (s + 1)^3
    np.testing.assert_allclose(ev.at(w)[0, 0], 1.0 / (1j * w + 1.0) ** 3, rtol=1e-12)


def test_channel_selection_and_response_object() -> None:
    sys = lightly_damped(3)
    res = frequency.response(sys, [10.0, 20.0], outputs=["y_t"], inputs=["w"])
    assert res.outputs == ("y_t",) and res.inputs == ("w",) and res.method in ("modal", "schur")
    full = frequency.frequency_response(sys, [10.0, 20.0])
    np.testing.assert_allclose(res.response[0, 0], full[1, 1], rtol=1e-14)
    d = res.to_dict()
    ch = d["channels"][0]
    np.testing.assert_allclose(np.array(ch["real"]) + 1j * np.array(ch["imag"]), full[1, 1], rtol=1e-14)
    np.testing.assert_allclose(ch["magnitude"], np.abs(full[1, 1]), rtol=1e-14)
    with pytest.raises(UnknownChannelError):
        frequency.response(sys, [1.0], outputs=["nope"])


@pytest.mark.parametrize("omega,error", [([1.0, -1.0], InvalidParameterError), ([np.nan], NonFiniteError),
                                         ([np.inf], NonFiniteError), ([], InvalidParameterError)])
def test_bad_frequencies_are_refused(omega, error) -> None:
    sys = lightly_damped(1)
    with pytest.raises(error) as exc:
        frequency.response(sys, omega)
    assert exc.value.field == "omega_rad_s"


def test_frequency_grid() -> None:
    grid = frequency.frequency_grid(1.0, 1000.0, 4)
    np.testing.assert_allclose(grid, [1.0, 10.0, 100.0, 1000.0], rtol=1e-14)
    assert grid[0] == 1.0 and grid[-1] == 1000.0
    assert frequency.frequency_grid(3.3, 700.7, 17)[-1] == 700.7
    np.testing.assert_allclose(frequency.frequency_grid(0.0, 3.0, 4, "linear"), [0.0, 1.0, 2.0, 3.0])
    assert frequency.frequency_grid(5.0, 5.0, 1).tolist() == [5.0]
    for args, field in [((0.0, 1.0, 3), "omega_min"), ((2.0, 1.0, 3), "omega_max"), ((1.0, 2.0, 0), "points"),
                        ((float("nan"), 1.0, 3), "omega_min"), ((1.0, 1.0, 3), "omega_max")]:
        with pytest.raises((InvalidParameterError, NonFiniteError)) as exc:
            frequency.frequency_grid(*args)
        assert exc.value.field == field
    with pytest.raises(InvalidParameterError) as exc:
        frequency.frequency_grid(1.0, 2.0, 3, "cubic")  # type: ignore[arg-type]
    assert exc.value.field == "spacing"


def test_agrees_with_python_control() -> None:
    """A second, independent implementation (python-control with slycot)."""
    import control

    sys = lightly_damped(20, seed=9)
    w = np.logspace(1, 4, 200)
    ref = np.asarray(control.frequency_response(sys.to_control(), w).complex).reshape(2, 2, -1)
    assert max_rel_err(frequency.frequency_response(sys, w), ref) < 1e-9


def test_a_pole_on_the_axis_is_refused_not_returned_as_inf() -> None:
    integrator = StateSpace.from_arrays([[0.0]], [[1.0]], [[1.0]])
    with pytest.raises(InvalidParameterError) as exc:
        frequency.response(integrator, [0.0, 1.0])
    assert exc.value.field == "omega_rad_s" and "omega = 0" in exc.value.detail
    with pytest.raises(InvalidParameterError):
        frequency.response(integrator, [1e-320])  # 1 / 1e-320 overflows
    np.testing.assert_allclose(frequency.response(integrator, [2.0]).response[0, 0], [1 / 2j], rtol=1e-15)
