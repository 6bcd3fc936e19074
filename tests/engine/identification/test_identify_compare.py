"""Model-versus-data comparison (app.engine.identification.compare), the Figure 5.13 case."""

from __future__ import annotations

import numpy as np
import pytest

from app.engine.core.errors import InvalidParameterError, UnknownChannelError
from app.engine.core.frequency import frequency_response
from app.engine.core.statespace import StateSpace
from app.engine.identification.compare import compare
from app.engine.identification.identify import identify

from .test_identify import FOUR_WN, FOUR_ZETA, PHI_IN, PHI_OUT, four_mode, measure, modal_model


def test_figure_5_13_eighth_fourth_and_fe_model() -> None:
    w = np.logspace(np.log10(100.0), np.log10(3000.0), 600)
    fd, noise_nrmse = measure(four_mode(), w, 0.01, "relative", seed=21)
    m8 = identify(fd, 8).model
    m4 = identify(fd, 4).model
    # an "FE model": the right structure with frequencies 3 % off
    fe = modal_model([1.03 * x for x in FOUR_WN], FOUR_ZETA, PHI_OUT, PHI_IN, ["y_a", "y_t"], ["u", "w"])
    res = compare(fd, [m8, m4, fe], names=["id8", "id4", "fe"])
    assert res.channels == fd.channels
    meas = fd.response
    for model, fit in zip([m8, m4, fe], res.fits, strict=True):
        g = frequency_response(model, w).reshape(4, -1)  # channel order: outputs x inputs
        nrmse = np.sqrt(np.sum(np.abs(meas - g) ** 2) / np.sum(np.abs(meas) ** 2))
        assert fit.nrmse == pytest.approx(nrmse, rel=1e-9)
    assert res.best() == "id8"
    assert res.fits[0].nrmse <= 1.2 * noise_nrmse
    assert res.fits[1].nrmse > 2 * res.fits[0].nrmse  # the reduced model is visibly worse
    d = res.to_dict()
    assert [m["name"] for m in d["models"]] == ["id8", "id4", "fe"]
    ch = d["overlay"]["channels"][3]
    assert (ch["output"], ch["input"]) == ("y_t", "w")
    g_fe = frequency_response(fe, w)[1, 1]
    mag = np.array(ch["models"][2]["magnitude"])
    ph = np.radians(ch["models"][2]["phase_deg"])
    np.testing.assert_allclose(mag * np.exp(1j * ph), g_fe, rtol=1e-9)
    np.testing.assert_allclose(np.array(ch["measured"]["magnitude"]), np.abs(meas[3]), rtol=1e-12)
    assert np.max(np.abs(np.diff(ch["measured"]["phase_deg"]))) < 180.0  # unwrapped


def test_only_channels_every_model_has_are_compared() -> None:
    w = np.logspace(np.log10(100.0), np.log10(3000.0), 300)
    fd, _ = measure(four_mode(), w, 0.01, "relative", seed=22)
    full = four_mode()
    tip_only = full.select(outputs=["y_t"])
    res = compare(fd, [full, tip_only], omega_max_rad_s=1000.0)
    assert res.channels == (("y_t", "u"), ("y_t", "w"))
    assert res.omega_rad_s.max() <= 1000.0
    # both are the truth on those channels: the misfit is the noise
    assert res.fits[0].nrmse == pytest.approx(res.fits[1].nrmse, rel=1e-9)


def test_refusals() -> None:
    w = np.logspace(2, 3, 50)
    fd, _ = measure(four_mode(), w, 0.01, "relative", seed=23)
    other = StateSpace.from_arrays([[-1.0]], [[1.0]], [[1.0]], inputs=["v"], outputs=["z"])
    with pytest.raises(InvalidParameterError):
        compare(fd, [])
    with pytest.raises(UnknownChannelError):
        compare(fd, [four_mode(), other])
    with pytest.raises(InvalidParameterError):
        compare(fd, [four_mode()], names=["a", "b"])
