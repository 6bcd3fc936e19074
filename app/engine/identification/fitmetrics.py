"""How well a model's frequency response matches a measured one.

The figures an engineer reads off a model-versus-data comparison (Figure 5.13 of the
source), computed the same way for identified, reduced and FE models:

* **NRMSE** ``sqrt(sum |G_meas - G_model|^2 / sum |G_meas|^2)``, overall and per channel;
* **fit percent** as MATLAB's ``compare``/``goodnessOfFit('NRMSE')`` reports it,
  ``100 (1 - ||G_meas - G_model|| / ||G_meas - mean(G_meas)||)``;
* **RMS magnitude error** in dB, ``sqrt(mean (20 log10 |G_model| / |G_meas|)^2)``, and
  **RMS phase error** in degrees (the wrapped phase of ``G_model / G_meas``);
* with a parameter count, **AIC/BIC**, and with a noise estimate the weighted
  chi-square against it (chi2 per degree of freedom near 1 means "fitted to the noise").

Examples
--------
>>> import numpy as np
>>> from app.engine.core.fdata import FrequencyData
>>> from app.engine.identification.fitmetrics import fit_metrics
>>> fd = FrequencyData(np.array([1.0, 2.0]), (("y", "u"),), np.array([[1.0 + 0j, 1.0j]]))
>>> round(fit_metrics(fd, np.array([[1.1 + 0j, 1.0j]])).nrmse, 6)  # sqrt(0.01 / 2)
0.070711
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from app.engine.core.errors import DimensionMismatchError, NonFiniteError, UnknownChannelError
from app.engine.core.fdata import FrequencyData
from app.engine.core.frequency import evaluator
from app.engine.core.jsonable import nullable
from app.engine.core.statespace import ComplexArray, StateSpace, response_unit_factor

if TYPE_CHECKING:  # pragma: no cover - import for annotations only
    from app.engine.identification.noise import NoiseEstimate

#: The figures of a fit are nullable: a figure that is not finite (a constant channel's fit
#: percent, an unbounded chi2 per dof) is null (app.engine.core.jsonable, docs/service.md).
finite_or_none = nullable


#: Magnitudes below this fraction of a channel's largest are clipped in the dB error,
#: so an exact zero in the data (or the model) gives a large finite error, not inf.
DB_FLOOR_REL = 1e-12


@dataclass(frozen=True)
class ChannelFit:
    """Fit figures of one (output, input) channel."""

    output: str
    input: str
    nrmse: float
    fit_percent: float
    db_rms: float
    phase_rms_deg: float

    def to_dict(self) -> dict[str, Any]:
        f = finite_or_none
        return {
            "output": self.output, "input": self.input, "nrmse": f(self.nrmse),
            "fit_percent": f(self.fit_percent), "db_rms": f(self.db_rms), "phase_rms_deg": f(self.phase_rms_deg),
        }


@dataclass(frozen=True)
class FitMetrics:
    """Overall and per-channel fit of a model response to a measurement.

    Attributes
    ----------
    nrmse
        ``sqrt(sum |e|^2 / sum |G_meas|^2)`` over all channels and frequencies.
    fit_percent
        MATLAB-style fit, ``100 (1 - ||e|| / ||G_meas - mean||)`` (per-channel means).
    db_rms, phase_rms_deg
        RMS magnitude error (dB) and wrapped phase error (degrees) over all points.
    per_channel
        One :class:`ChannelFit` per channel, in the measurement's order.
    n_data
        Number of real data values (2 per complex point).
    n_params
        Number of free real model parameters, or None when not given.
    aic, bic
        Information criteria (None without ``n_params``). With a noise estimate they use
        the weighted chi-square, ``chi2 + 2 n_p`` and ``chi2 + n_p ln N``; without one
        the Gaussian unknown-variance form ``N ln(RSS / N) + 2 n_p`` (and ``n_p ln N``).
    chi2, chi2_per_dof
        Weighted residual sum ``sum |e / sigma|^2`` (None without a noise estimate) and
        that divided by ``N - n_p`` (or ``N``); about 1 when the misfit is the noise.
    noise_nrmse
        The NRMSE the noise alone would give, ``sqrt(sum sigma^2 / sum |G_meas|^2)``.
    """

    nrmse: float
    fit_percent: float
    db_rms: float
    phase_rms_deg: float
    per_channel: tuple[ChannelFit, ...]
    n_data: int
    n_params: int | None = None
    aic: float | None = None
    bic: float | None = None
    chi2: float | None = None
    chi2_per_dof: float | None = None
    noise_nrmse: float | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready figures; a figure that is not finite (a constant channel's fit
        percent, an unbounded chi2 per dof) is None."""
        f = finite_or_none
        return {
            "nrmse": f(self.nrmse), "fit_percent": f(self.fit_percent), "db_rms": f(self.db_rms),
            "phase_rms_deg": f(self.phase_rms_deg),
            "per_channel": [c.to_dict() for c in self.per_channel],
            "n_data": self.n_data, "n_params": self.n_params, "aic": f(self.aic), "bic": f(self.bic),
            "chi2": f(self.chi2), "chi2_per_dof": f(self.chi2_per_dof), "noise_nrmse": f(self.noise_nrmse),
        }


def _db_phase_errors(meas: ComplexArray, model: ComplexArray) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Pointwise dB and wrapped-phase (degrees) errors of ``model`` against ``meas``."""
    floor = DB_FLOOR_REL * max(float(np.max(np.abs(meas))), float(np.max(np.abs(model))), 1e-300)
    mag_m = np.maximum(np.abs(meas), floor)
    mag_g = np.maximum(np.abs(model), floor)
    db = 20.0 * np.log10(mag_g / mag_m)
    ph = np.degrees(np.angle(model * np.conj(meas)))
    return db, ph


def fit_metrics(
    fd: FrequencyData,
    model_response: npt.ArrayLike,
    n_params: int | None = None,
    noise: NoiseEstimate | None = None,
) -> FitMetrics:
    """Fit figures of a model response against the measurement ``fd``.

    Parameters
    ----------
    fd
        The measurement, K channels on F frequencies.
    model_response
        (K, F) complex model response on ``fd``'s channels and grid (for example from
        :func:`model_response_on`). Rows that are entirely NaN (channels the model does
        not have) are left out of every figure.
    n_params
        Free real parameters of the model, for AIC and BIC.
    noise
        A :class:`app.engine.identification.noise.NoiseEstimate` of ``fd``, for the weighted chi-square
        and the noise-floor NRMSE.

    Returns
    -------
    FitMetrics

    Raises
    ------
    DimensionMismatchError
        When ``model_response`` is not (K, F).
    UnknownChannelError
        When every row is NaN (no channel shared).
    NonFiniteError
        When a shared row holds NaN or inf values.
    """
    g = np.asarray(model_response, dtype=np.complex128)
    k_ch, f_pts = fd.response.shape
    if g.shape != (k_ch, f_pts):
        raise DimensionMismatchError(
            f"model response is {g.shape}, the measurement is {(k_ch, f_pts)}", field="model_response"
        )
    nan_rows = np.all(np.isnan(g), axis=1)
    keep = np.flatnonzero(~nan_rows)
    if keep.size == 0:
        raise UnknownChannelError("the model shares no channel with the measurement", field="channels")
    if not np.all(np.isfinite(g[keep])):
        raise NonFiniteError("the model response has non-finite values", field="model_response")
    meas = fd.response[keep]
    model = g[keep]
    err = meas - model
    per: list[ChannelFit] = []
    for row, k in enumerate(keep):
        o, i = fd.channels[k]
        y, e = meas[row], err[row]
        ny = float(np.sum(np.abs(y) ** 2))
        nyc = float(np.sum(np.abs(y - np.mean(y)) ** 2))
        ne = float(np.sum(np.abs(e) ** 2))
        db, ph = _db_phase_errors(y, model[row])
        per.append(ChannelFit(
            o, i,
            nrmse=math.sqrt(ne / ny) if ny > 0 else math.inf,
            fit_percent=100.0 * (1.0 - math.sqrt(ne / nyc)) if nyc > 0 else -math.inf,
            db_rms=float(np.sqrt(np.mean(db**2))),
            phase_rms_deg=float(np.sqrt(np.mean(ph**2))),
        ))
    total_y = float(np.sum(np.abs(meas) ** 2))
    total_yc = float(np.sum(np.abs(meas - np.mean(meas, axis=1, keepdims=True)) ** 2))
    rss = float(np.sum(np.abs(err) ** 2))
    db_all, ph_all = _db_phase_errors(meas, model)
    n_data = 2 * int(meas.size)
    chi2 = chi2_dof = noise_nrmse = None
    if noise is not None:
        sig = np.asarray(noise.sigma, dtype=np.float64)[keep]
        # E|e|^2 = sigma^2 for complex noise, sigma^2 / 2 in each real part: -2 ln L is
        # 2 sum |e / sigma|^2, whose expectation is the number of real values n_data
        chi2 = 2.0 * float(np.sum(np.abs(err / sig) ** 2))
        dof = n_data - (n_params or 0)
        chi2_dof = chi2 / dof if dof > 0 else math.inf
        noise_nrmse = math.sqrt(float(np.sum(sig**2)) / total_y) if total_y > 0 else math.inf
    aic = bic = None
    if n_params is not None:
        if chi2 is not None:
            base = chi2
        else:
            base = n_data * math.log(max(rss, 1e-300) / n_data)
        aic = base + 2.0 * n_params
        bic = base + n_params * math.log(n_data)
    return FitMetrics(
        nrmse=math.sqrt(rss / total_y) if total_y > 0 else math.inf,
        fit_percent=100.0 * (1.0 - math.sqrt(rss / total_yc)) if total_yc > 0 else -math.inf,
        db_rms=float(np.sqrt(np.mean(db_all**2))),
        phase_rms_deg=float(np.sqrt(np.mean(ph_all**2))),
        per_channel=tuple(per), n_data=n_data, n_params=n_params, aic=aic, bic=bic,
        chi2=chi2, chi2_per_dof=chi2_dof, noise_nrmse=noise_nrmse,
    )


def shared_channels(sys: StateSpace, fd: FrequencyData) -> list[int]:
    """Indices of ``fd``'s channels whose output and input the model also has."""
    return [k for k, (o, i) in enumerate(fd.channels) if o in sys.outputs and i in sys.inputs]


def model_response_on(sys: StateSpace, fd: FrequencyData) -> ComplexArray:
    """Evaluate ``sys`` on the measurement's channels (matched by name) and grid.

    Parameters
    ----------
    sys
        The model; its inputs and outputs are matched to ``fd.channels`` by name.
    fd
        The measurement.

    Returns
    -------
    ndarray of complex, shape (K, F)
        Row k is the model's ``G_{o_k, i_k}(j omega)``; rows for channels the model does
        not have are NaN (``fit_metrics`` leaves them out).

    Raises
    ------
    UnknownChannelError
        When the model has none of the measurement's channels.
    """
    keep = shared_channels(sys, fd)
    if not keep:
        raise UnknownChannelError(
            f"the model (outputs {list(sys.outputs)}, inputs {list(sys.inputs)}) shares no channel "
            f"with the measurement ({[f'{o}/{i}' for o, i in fd.channels]})",
            field="channels",
        )
    outs = list(dict.fromkeys(fd.channels[k][0] for k in keep))
    ins = list(dict.fromkeys(fd.channels[k][1] for k in keep))
    sub = sys.select(outs, ins)
    # in the measurement's units (a model in mm/N against data in m/N differs by 1e3)
    g = evaluator(sub).at(fd.omega_rad_s) * response_unit_factor(sys.units, fd.units)  # (p, m, F)
    out = np.full(fd.response.shape, np.nan + 1j * np.nan, dtype=np.complex128)
    for k in keep:
        o, i = fd.channels[k]
        out[k] = g[outs.index(o), ins.index(i)]
    return out
