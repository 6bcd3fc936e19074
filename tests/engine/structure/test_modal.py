"""Modal form, reduction by radius and the measured-state form (eqs. 5.11-5.14)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.engine.core.errors import InvalidParameterError, UnknownChannelError
from app.engine.core.frequency import direct_response
from app.engine.core.statespace import StateSpace
from app.engine.structure.modal import modal_form, reduce
from app.engine.structure.rig import RigModel, build_rig, load_preset, with_parameters

MEASURED = ["y_a", "y_t", "dy_a", "dy_t"]


@pytest.fixture(scope="module")
def seed() -> RigModel:
    return build_rig(load_preset("seed-rig"))


def _block_diagonal(A: np.ndarray, blocks: tuple[tuple[int, int], ...]) -> bool:
    mask = np.zeros(A.shape, dtype=bool)
    for s, k in blocks:
        mask[s:s + k, s:s + k] = True
    return bool(np.all(A[~mask] == 0.0))


def test_reduced_seed_model_keeps_the_two_lowest_modes_exactly(seed: RigModel) -> None:
    res = reduce(seed.model, radius_rad_s=700.0, method="modal")
    assert res.model.n_states == 4
    full = np.linalg.eigvals(seed.model.A)  # LAPACK geev on the 186-state A, independent of modal_form
    full = full[np.argsort(np.abs(full))][:4]
    got = np.linalg.eigvals(res.model.A)
    np.testing.assert_allclose(np.sort_complex(got), np.sort_complex(full), rtol=1e-8)


def test_measured_state_form_has_identity_output_and_zero_one_top_rows(seed: RigModel) -> None:
    res = reduce(seed.model, 700.0, "modal", states_as_outputs=MEASURED)
    A = res.model.A
    np.testing.assert_allclose(A[:2], [[0, 0, 1, 0], [0, 0, 0, 1]], atol=1e-9 * np.max(np.abs(A)))
    np.testing.assert_array_equal(res.model.C, np.eye(4))
    assert res.model.states == tuple(MEASURED)
    # B's displacement rows are C_y B of the kept modes only: zero in the full model (forces act on
    # accelerations), small but not zero after truncation (eq. 5.14 prints them as 0)
    assert np.max(np.abs(res.model.B[:2])) < 1e-3 * np.max(np.abs(res.model.B[2:]))
    # still the same 4-state system: eigenvalues unchanged by the similarity transform
    plain = reduce(seed.model, 700.0, "modal")
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(A)),
                               np.sort_complex(np.linalg.eigvals(plain.model.A)), rtol=1e-10)


def test_better_modal_method_within_5_percent_of_g_yt_w_below_700(seed: RigModel) -> None:
    w = np.geomspace(1.0, 700.0, 120)
    full = seed.model.select(["y_t"], ["w"])
    ref = np.array([direct_response(full, 1j * x)[0, 0] for x in w])
    errors = {}
    for method in ("modal", "modal_dc"):
        red = reduce(seed.model, 700.0, method).model.select(["y_t"], ["w"])
        got = np.array([direct_response(red, 1j * x)[0, 0] for x in w])
        errors[method] = float(np.max(np.abs(got - ref) / np.abs(ref)))
    assert min(errors.values()) < 0.05
    assert errors["modal_dc"] <= errors["modal"]  # the static correction helps below the band


def test_modal_dc_matches_the_static_gain(seed: RigModel) -> None:
    red = reduce(seed.model, 700.0, "modal_dc", states_as_outputs=MEASURED).model
    np.testing.assert_allclose(direct_response(red, 0.0).real, direct_response(seed.model, 0.0).real,
                               rtol=1e-7, atol=1e-12)


def test_error_report_agrees_with_direct_solves(seed: RigModel) -> None:
    res = reduce(seed.model, 700.0, "modal_dc")
    rep = res.error_report.channel("y_t", "w")
    assert res.error_report.band_rad_s == 700.0
    # the report's maximum is at least the error at any grid point we check ourselves
    red = res.model.select(["y_t"], ["w"])
    full = seed.model.select(["y_t"], ["w"])
    for x in [7.0, 204.0, 546.0, 690.0]:
        g, gr = direct_response(full, 1j * x)[0, 0], direct_response(red, 1j * x)[0, 0]
        assert abs(gr - g) / abs(g) <= rep.max_relative * (1 + 1e-6) + 1e-12
    assert rep.rms_relative <= rep.max_relative
    assert {(c.output, c.input) for c in res.error_report.channels} == {(o, i) for o in MEASURED for i in "uw"}


def _g_yt_w_error(full: StateSpace, red: StateSpace, w: np.ndarray) -> float:
    f, r = full.select(["y_t"], ["w"]), red.select(["y_t"], ["w"])
    return float(max(abs(direct_response(r, 1j * x)[0, 0] / direct_response(f, 1j * x)[0, 0] - 1) for x in w))


def test_balanced_truncation_as_comparison(seed: RigModel) -> None:
    w = np.geomspace(1.0, 700.0, 60)
    res = reduce(seed.model, 700.0, "balanced", states_as_outputs=MEASURED)
    assert res.model.n_states == 4 and res.modal_condition_number is None
    # with y_t at actuator 2 (node 42) balanced truncation keeps the two lowest modes too
    np.testing.assert_allclose(np.sort(np.abs(np.linalg.eigvals(res.model.A))), [203.89, 203.89, 546.38, 546.38],
                               rtol=1e-3)
    assert _g_yt_w_error(seed.model, res.model, w) < 0.05
    assert np.isfinite(res.error_report.channel("y_t", "w").max_relative)


def test_balanced_truncation_can_keep_the_wrong_modes(seed: RigModel) -> None:
    # measured at the free end of the tool instead, the lightly damped 9 krad/s tool-tip mode has
    # a larger Hankel singular value than the well-damped pitching mode: at order 4 balanced
    # truncation keeps it and loses the band; the modal reduction does not (docs/rig.md)
    tip = {"node": 47}
    desc = with_parameters(seed.description, {"actuators[1].position": tip, "sensors[1].position": tip,
                                              "sensors[3].position": tip})
    full = build_rig(desc).model
    w = np.geomspace(1.0, 700.0, 60)
    bal = reduce(full, 700.0, "balanced").model
    assert np.max(np.abs(np.linalg.eigvals(bal.A))) > 700.0
    assert _g_yt_w_error(full, reduce(full, 700.0, "modal_dc").model, w) < 0.1 * _g_yt_w_error(full, bal, w)


def test_modal_form_of_the_seed_rig(seed: RigModel) -> None:
    mf = modal_form(seed.model)
    assert _block_diagonal(mf.model.A, mf.blocks)
    assert max(k for _, k in mf.blocks) == 2
    assert np.isfinite(mf.condition_number) and mf.condition_number_balanced < 1e6
    # 2x2 blocks in the [[sigma, omega], [-omega, sigma]] form of eq. (5.11)
    s, k = mf.blocks[0]
    blk = mf.model.A[s:s + 2, s:s + 2]
    assert blk[0, 0] == pytest.approx(blk[1, 1], rel=1e-12) and blk[0, 1] == pytest.approx(-blk[1, 0], rel=1e-12)
    assert blk[0, 1] > 0
    for x in [50.0, 546.0, 3000.0]:
        np.testing.assert_allclose(direct_response(mf.model, 1j * x), direct_response(seed.model, 1j * x),
                                   rtol=1e-7, atol=1e-12 * np.max(np.abs(direct_response(seed.model, 1j * x))))


def test_repeated_eigenvalues_give_no_nan() -> None:
    # two identical, uncoupled oscillators: a repeated, non-defective pair
    osc = np.array([[0.0, 1.0], [-400.0, -2.0]])
    A = np.zeros((5, 5))
    A[:2, :2] = osc
    A[2:4, 2:4] = osc
    A[4, 4] = -50.0
    A[0, 4] = 3.0
    sys = StateSpace.from_arrays(A, np.ones((5, 1)), np.arange(1.0, 6.0)[None, :])
    mf = modal_form(sys)
    assert np.all(np.isfinite(mf.T)) and np.isfinite(mf.condition_number)
    assert _block_diagonal(mf.model.A, mf.blocks)
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(mf.model.A)),
                               np.sort_complex(np.linalg.eigvals(A)), rtol=1e-9)
    for x in [1.0, 20.0, 100.0]:
        np.testing.assert_allclose(direct_response(mf.model, 1j * x), direct_response(sys, 1j * x), rtol=1e-9)


def test_defective_eigenvalue_is_kept_as_a_cluster() -> None:
    # a Jordan block (defective double pole at -3) beside a distinct pole
    A = np.array([[-3.0, 1.0, 0.0], [0.0, -3.0, 2.0], [0.0, 0.0, -40.0]])
    sys = StateSpace.from_arrays(A, [[1.0], [1.0], [1.0]], [[1.0, 2.0, 3.0]])
    mf = modal_form(sys)
    assert np.all(np.isfinite(mf.model.A)) and np.isfinite(mf.condition_number)
    assert sorted(k for _, k in mf.blocks) == [1, 2]  # the Jordan pair is not split
    for x in [0.5, 3.0, 30.0]:
        np.testing.assert_allclose(direct_response(mf.model, 1j * x), direct_response(sys, 1j * x), rtol=1e-9)


@settings(max_examples=30, deadline=None)
@given(seed_=st.integers(0, 10_000), n=st.integers(2, 12))
def test_modal_form_preserves_the_transfer_function(seed_: int, n: int) -> None:
    rng = np.random.default_rng(seed_)
    A = rng.normal(size=(n, n)) * rng.choice([1.0, 10.0, 100.0], size=(n, 1))
    sys = StateSpace.from_arrays(A, rng.normal(size=(n, 2)), rng.normal(size=(3, n)))
    mf = modal_form(sys)
    assert _block_diagonal(mf.model.A, mf.blocks)
    lam = np.linalg.eigvals(A)
    s = 1j * (np.max(np.abs(lam)) + 1.0) * 0.37 + 0.1
    ref = direct_response(sys, s)
    np.testing.assert_allclose(direct_response(mf.model, s), ref, rtol=1e-6, atol=1e-9 * np.max(np.abs(ref)))


def test_bad_reduction_requests_are_refused(seed: RigModel) -> None:
    for kwargs, field in [
        ({"radius_rad_s": 0.0}, "radius_rad_s"),
        ({"radius_rad_s": 50.0}, "radius_rad_s"),  # nothing inside
        ({"method": "svd"}, "method"),
        ({"states_as_outputs": ["y_a", "y_t"]}, "states_as_outputs"),
        ({"states_as_outputs": ["y_a", "y_a", "dy_a", "dy_t"]}, "states_as_outputs"),
    ]:
        with pytest.raises(InvalidParameterError) as err:
            reduce(seed.model, **kwargs)  # type: ignore[arg-type]
        assert err.value.field == field
    with pytest.raises(UnknownChannelError) as err2:
        reduce(seed.model, states_as_outputs=["y_a", "y_t", "dy_a", "z"])
    assert err2.value.field == "states_as_outputs"


def test_error_report_stays_finite_for_a_channel_with_zeros() -> None:
    # y2 does not see the input at all: relative errors must stay finite (JSON-storable)
    A = np.diag([-1.0, -2000.0])
    sys = StateSpace.from_arrays(A, [[1.0], [1.0]], [[1.0, 1.0], [0.0, 0.0]])
    res = reduce(sys, radius_rad_s=10.0, method="modal")
    for ch in res.error_report.channels:
        assert np.isfinite(ch.max_relative) and np.isfinite(ch.rms_relative)
    with pytest.raises(InvalidParameterError) as err:
        reduce(sys, radius_rad_s=10.0, band_rad_s=-3.0)
    assert err.value.field == "band_rad_s"
