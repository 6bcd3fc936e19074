"""Several models against one measurement, on the same channels and band (Figure 5.13).

The source compares its 8th-order identified model, the 4th-order one and the FE model
with the measured frequency responses (Figure 5.13, section 5.5). Here every model is
judged by the same figures (:func:`app.engine.identification.fitmetrics.fit_metrics`) on exactly the
channels all models and the measurement share, inside one band, and the Bode overlay
data (magnitude and unwrapped phase of the measurement and of every model) comes with
it, so the comparison is one call.

Examples
--------
>>> import numpy as np
>>> from app.engine.identification.compare import compare
>>> from app.engine.core.fdata import FrequencyData
>>> from app.engine.core.statespace import StateSpace
>>> w = np.array([1.0, 2.0, 3.0])
>>> true = StateSpace.from_arrays([[-1.0]], [[1.0]], [[1.0]], inputs=["u"], outputs=["y"])
>>> fd = FrequencyData(w, (("y", "u"),), (1.0 / (1j * w + 1.0))[None, :])
>>> res = compare(fd, [true], names=["exact"])
>>> res.fits[0].nrmse < 1e-12
True
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.engine.core.errors import InvalidParameterError, UnknownChannelError
from app.engine.core.fdata import FrequencyData
from app.engine.core.statespace import ComplexArray, StateSpace
from app.engine.identification.fitmetrics import (
    FitMetrics,
    finite_or_none,
    fit_metrics,
    model_response_on,
    shared_channels,
)
from app.engine.identification.identify import check_magnitudes
from app.engine.identification.noise import NoiseEstimate, estimate_noise
from app.engine.identification.units_check import UnitsCheck, units_check


@dataclass(frozen=True)
class ComparisonResult:
    """Fit figures of each model and the Bode overlay data.

    Attributes
    ----------
    names
        One label per model, in the order given.
    channels
        The (output, input) channels compared: those the measurement and every model share.
    omega_rad_s
        The frequencies compared (inside the band).
    fits
        :class:`FitMetrics` per model.
    measured, responses
        (K, F) measured response and, per model, its (K, F) response on the same grid.
    noise
        Noise estimate of the compared data (None when the band is too short for one).
    """

    names: tuple[str, ...]
    channels: tuple[tuple[str, str], ...]
    omega_rad_s: np.ndarray
    fits: tuple[FitMetrics, ...]
    measured: ComplexArray
    responses: tuple[ComplexArray, ...]
    noise: NoiseEstimate | None
    n_params: tuple[int | None, ...]
    #: The units check of each model against the measurement (issue 13), empty when not made.
    units_checks: tuple[UnitsCheck, ...] = ()

    def best(self) -> str:
        """Name of the model with the lowest overall NRMSE."""
        k = int(np.argmin([f.nrmse for f in self.fits]))
        return self.names[k]

    def to_dict(self) -> dict[str, Any]:
        def bode(g: ComplexArray) -> dict[str, Any]:
            return {
                "magnitude": np.abs(g).tolist(),
                "magnitude_db": (20.0 * np.log10(np.maximum(np.abs(g), 1e-300))).tolist(),
                "phase_deg": np.degrees(np.unwrap(np.angle(g))).tolist(),
            }

        overlay = []
        for k, (o, i) in enumerate(self.channels):
            overlay.append({
                "output": o, "input": i, "measured": bode(self.measured[k]),
                "models": [{"name": n, **bode(r[k])} for n, r in zip(self.names, self.responses, strict=True)],
            })
        checks = [u.to_dict() for u in self.units_checks]
        bad = [c for c in checks if not c["consistent"]]
        out = {
            "channels": [{"output": o, "input": i} for o, i in self.channels],
            "band_rad_s": [float(self.omega_rad_s[0]), float(self.omega_rad_s[-1])],
            "noise_level": None if self.noise is None else finite_or_none(self.noise.level),
            "best": self.best(),
            "models": [
                {"name": n, "n_params": p, **f.to_dict(), **({"units_check": checks[k]} if checks else {})}
                for k, (n, p, f) in enumerate(zip(self.names, self.n_params, self.fits, strict=True))
            ],
            "overlay": {"omega_rad_s": self.omega_rad_s.tolist(), "channels": overlay},
        }
        if checks:
            # the first model whose units disagree with the measurement's, else the first model's check
            out["units_check"] = bad[0] if bad else checks[0]
        return out


def compare(
    fd: FrequencyData,
    models: Sequence[StateSpace],
    names: Sequence[str] | None = None,
    outputs: Sequence[str] | None = None,
    inputs: Sequence[str] | None = None,
    omega_min_rad_s: float | None = None,
    omega_max_rad_s: float | None = None,
    n_params: Sequence[int | None] | None = None,
) -> ComparisonResult:
    """Judge several models against one measurement on shared channels and one band.

    Parameters
    ----------
    fd
        The measurement.
    models
        The models (FE, reduced, identified of any order), matched to the measurement's
        channels by input and output names.
    names
        A label per model (``"model 1"``... when None).
    outputs, inputs, omega_min_rad_s, omega_max_rad_s
        Restrict the channels and the band, as :meth:`FrequencyData.select`.
    n_params
        Parameter counts per model for AIC/BIC (None entries where unknown).

    Returns
    -------
    ComparisonResult

    Raises
    ------
    InvalidParameterError
        No models, or names / n_params of the wrong length.
    UnknownChannelError
        A model that shares no channel with the measurement, or no channel shared by all.
    """
    if not models:
        raise InvalidParameterError("give at least one model to compare", field="model_ids")
    labels = tuple(names) if names is not None else tuple(f"model {k + 1}" for k in range(len(models)))
    if len(labels) != len(models):
        raise InvalidParameterError(f"{len(labels)} names for {len(models)} models", field="names")
    counts = tuple(n_params) if n_params is not None else tuple(None for _ in models)
    if len(counts) != len(models):
        raise InvalidParameterError(f"{len(counts)} parameter counts for {len(models)} models", field="n_params")
    sel = fd.select(outputs, inputs, omega_min_rad_s, omega_max_rad_s)
    check_magnitudes(sel)
    keep = set(range(len(sel.channels)))
    for k, sys in enumerate(models):
        mine = set(shared_channels(sys, sel))
        if not mine:
            raise UnknownChannelError(
                f"{labels[k]} (outputs {list(sys.outputs)}, inputs {list(sys.inputs)}) shares no "
                f"channel with the measurement ({[f'{o}/{i}' for o, i in sel.channels]})",
                field="model_ids",
            )
        keep &= mine
    if not keep:
        raise UnknownChannelError("no measured channel is shared by all the models", field="model_ids")
    idx = sorted(keep)
    sub = FrequencyData(
        sel.omega_rad_s, tuple(sel.channels[k] for k in idx), sel.response[idx],
        None if sel.std is None else sel.std[idx], None if sel.coherence is None else sel.coherence[idx],
        sel.excitation_level, dict(sel.units),
    )
    try:
        noise: NoiseEstimate | None = estimate_noise(sub)
    except InvalidParameterError:
        noise = None  # too few points to judge the noise: the fit figures still stand
    responses = []
    fits = []
    for sys, count in zip(models, counts, strict=True):
        g = model_response_on(sys, sub)
        responses.append(g)
        fits.append(fit_metrics(sub, g, n_params=count, noise=noise))
    for f, label in zip(fits, labels, strict=True):
        if not math.isfinite(f.nrmse):
            raise InvalidParameterError(f"the measurement is zero on the compared channels ({label})", field="channels")
    checks = tuple(units_check(sys, sub) for sys in models)
    return ComparisonResult(
        labels, sub.channels, sub.omega_rad_s, tuple(fits), sub.response, tuple(responses), noise, counts, checks
    )
