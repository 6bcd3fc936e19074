"""The noise level of a measured frequency response.

An identified model is fitted "to the noise floor" only if that floor is known. Three
sources, in order of preference:

* ``"std"``: the measurement's own standard deviation of each complex estimate;
* ``"coherence"``: the H1 estimate's random error from the ordinary coherence
  gamma^2 and the number of averages n_d: the normalised random error of |H| (and the
  phase error in radians) is ``sqrt(1 - gamma^2) / (|gamma| sqrt(2 n_d))`` (Bendat and
  Piersol, *Random Data*, chapter 9), so the complex error variance is
  ``|H|^2 (1 - gamma^2) / (gamma^2 n_d)``. Without n_d, the coherence gives the shape
  and the data's roughness (below) the scale, which amounts to estimating n_d;
* ``"estimated"``: from the data's roughness alone. On every window of d + 2
  consecutive frequencies a smooth response is locally a polynomial of degree d, so
  the unit vector ``a`` orthogonal to the window's polynomials (the last left singular
  vector of its Vandermonde matrix) annihilates the response and leaves
  ``a^T e``, whose variance is exactly sigma^2 for white noise because ``|a| = 1``
  (difference-based variance estimation; Gasser, Sroka and Jennen-Steinmetz 1986, Hall,
  Kay and Titterington 1990, generalised here to an uneven grid). Resonances too sharp
  for the grid leak signal into a few windows, so the level is a median: for complex
  Gaussian noise ``|a^T e|^2`` is exponential with mean sigma^2 and median
  ``sigma^2 ln 2``. Both an additive (constant sigma per channel) and a proportional
  (sigma = rho |G|) noise model are fitted; the one whose normalised squares spread
  least (interquartile range of their logarithm) is kept.

Sigma here is always the standard deviation of the complex error: ``E|e|^2 = sigma^2``.

Examples
--------
>>> import numpy as np
>>> from app.engine.core.fdata import FrequencyData
>>> from app.engine.identification.noise import estimate_noise
>>> rng = np.random.default_rng(0)
>>> w = np.linspace(1.0, 100.0, 2000)
>>> g = 1.0 / (1.0 + 1j * w / 30.0)
>>> e = 0.01 * (rng.standard_normal(w.size) + 1j * rng.standard_normal(w.size)) / np.sqrt(2)
>>> est = estimate_noise(FrequencyData(w, (("y", "u"),), (g + e)[None, :]))
>>> est.source, bool(abs(est.sigma[0, 0] / 0.01 - 1.0) < 0.15)
('estimated', True)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from app.engine.core.errors import InvalidParameterError
from app.engine.core.fdata import FrequencyData
from app.engine.core.jsonable import nullable
from app.engine.core.statespace import FloatArray

NoiseSource = Literal["std", "coherence", "estimated"]

#: Degree of the local polynomial the roughness estimate removes (windows of DEGREE + 2).
DEFAULT_DEGREE = 3
#: Smallest sigma, as a fraction of the channel's largest |G|: keeps 1 / sigma weights
#: finite where the coherence is exactly 1 or a channel is exactly zero.
SIGMA_FLOOR_REL = 1e-9


@dataclass(frozen=True)
class NoiseEstimate:
    """Per-point noise of a measurement.

    Attributes
    ----------
    sigma
        (K, F) standard deviation of the complex error at each point, ``E|e|^2 = sigma^2``.
    level
        Relative noise level ``sqrt(sum sigma^2 / sum |G|^2)``: the NRMSE the noise alone
        gives, directly comparable with a fit's NRMSE.
    level_abs
        RMS sigma over all points, in the response's units.
    per_channel
        Relative level of each channel, in ``fd.channels`` order.
    source
        ``"std"``, ``"coherence"`` or ``"estimated"``.
    model
        ``"given"`` (std), ``"coherence"``, ``"additive"`` or ``"proportional"``.
    n_averages
        Number of averages behind a coherence-based estimate (given or estimated), else None.
    n_averages_estimated
        True when ``n_averages`` was inferred from the data's roughness.
    """

    sigma: FloatArray
    level: float
    level_abs: float
    per_channel: tuple[float, ...]
    source: NoiseSource
    model: str
    n_averages: float | None = None
    n_averages_estimated: bool = False

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (the per-point sigma is left out; it is as large as the data)."""
        # nullable: a level is not finite when the data cannot give one (docs/service.md)
        f = nullable
        return {
            "level": f(self.level), "level_abs": f(self.level_abs), "per_channel": [f(x) for x in self.per_channel],
            "source": self.source, "model": self.model, "n_averages": self.n_averages,
            "n_averages_estimated": self.n_averages_estimated,
        }


def annihilators(omega_rad_s: npt.ArrayLike, degree: int = DEFAULT_DEGREE) -> FloatArray:
    """Unit vectors that annihilate polynomials of ``degree`` on consecutive windows.

    Parameters
    ----------
    omega_rad_s
        (F,) increasing grid.
    degree
        Polynomial degree d removed; windows have d + 2 points.

    Returns
    -------
    ndarray, shape (F - d - 1, d + 2)
        Row j is orthogonal to 1, x, ..., x^d on points j .. j + d + 1 and has unit norm.
    """
    w = np.asarray(omega_rad_s, dtype=np.float64)
    q = degree + 2
    idx = np.arange(w.size - q + 1)[:, None] + np.arange(q)[None, :]
    win = w[idx]
    span = win[:, -1:] - win[:, :1]
    x = (win - np.mean(win, axis=1, keepdims=True)) / span  # in [-1, 1]: a well-conditioned basis
    V = x[:, :, None] ** np.arange(degree + 1)[None, None, :]  # (J, q, d+1)
    u, _, _ = np.linalg.svd(V, full_matrices=True)
    return np.ascontiguousarray(u[:, :, -1])


def _window_squares(y: npt.NDArray[np.complex128], a: FloatArray) -> FloatArray:
    """|a_j^T y[window j]|^2 for every window j."""
    q = a.shape[1]
    idx = np.arange(a.shape[0])[:, None] + np.arange(q)[None, :]
    return np.abs(np.sum(a * y[idx], axis=1)) ** 2


def _log_iqr(z: FloatArray) -> float:
    z = z[z > 0]
    if z.size < 4:
        return math.inf
    q25, q75 = np.quantile(z, [0.25, 0.75])
    return float(math.log(q75 / q25)) if q25 > 0 else math.inf


def _smooth_power(y: npt.NDArray[np.complex128], half: int = 2) -> FloatArray:
    """Running mean of |y|^2 over 2 half + 1 points (edges use the points there are)."""
    p = np.abs(y) ** 2
    c = np.concatenate([[0.0], np.cumsum(p)])
    n = p.size
    lo = np.clip(np.arange(n) - half, 0, n)
    hi = np.clip(np.arange(n) + half + 1, 0, n)
    return (c[hi] - c[lo]) / (hi - lo)


def estimate_noise(
    fd: FrequencyData,
    n_averages: float | None = None,
    method: Literal["auto", "std", "coherence", "estimated"] = "auto",
    degree: int = DEFAULT_DEGREE,
) -> NoiseEstimate:
    """Estimate the per-point noise of ``fd``.

    Parameters
    ----------
    fd
        The measurement.
    n_averages
        Number of averages behind the coherence column, if known.
    method
        ``"auto"`` uses std if present, else coherence if present, else the roughness
        estimate; or force one (``"std"``/``"coherence"`` need their column).
    degree
        Local polynomial degree of the roughness estimate.

    Returns
    -------
    NoiseEstimate

    Raises
    ------
    InvalidParameterError
        A forced source whose column is missing, ``n_averages <= 0``, or too few
        frequencies (fewer than ``degree + 6``) to estimate roughness.
    """
    if n_averages is not None and not (n_averages > 0 and math.isfinite(n_averages)):
        raise InvalidParameterError("n_averages must be a positive number", field="n_averages")
    if method not in ("auto", "std", "coherence", "estimated"):
        raise InvalidParameterError(
            f"method must be auto, std, coherence or estimated, not {method!r}", field="method"
        )
    if degree < 0 or degree > 8:
        raise InvalidParameterError("degree must lie in 0..8", field="degree")
    if method == "std" and fd.std is None:
        raise InvalidParameterError("the measurement has no std column", field="std")
    if method == "coherence" and fd.coherence is None:
        raise InvalidParameterError("the measurement has no coherence column", field="coherence")
    y = fd.response
    gmax = np.max(np.abs(y), axis=1, keepdims=True)
    floor = SIGMA_FLOOR_REL * np.where(gmax > 0, gmax, 1.0)

    if method == "std" or (method == "auto" and fd.std is not None):
        assert fd.std is not None
        return _finish(fd, np.maximum(fd.std, floor), "std", "given")

    needs_roughness = not (
        (method == "coherence" or (method == "auto" and fd.coherence is not None)) and n_averages is not None
    )
    if needs_roughness and fd.points < degree + 6:
        raise InvalidParameterError(
            f"estimating the noise from the data needs at least {degree + 6} frequencies; "
            f"the measurement has {fd.points}",
            field="omega_rad_s",
        )
    a = annihilators(fd.omega_rad_s, degree) if needs_roughness else None
    q = degree + 2

    if method == "coherence" or (method == "auto" and fd.coherence is not None):
        assert fd.coherence is not None
        g2 = np.clip(fd.coherence, 1e-12, 1.0)
        shape2 = np.abs(y) ** 2 * (1.0 - g2) / g2  # sigma^2 * n_d
        if n_averages is None:
            assert a is not None
            n_avg = _averages_from_roughness(y, shape2, a, q)
            sigma = np.sqrt(shape2 / n_avg)
            return _finish(fd, np.maximum(sigma, floor), "coherence", "coherence", n_avg, True)
        sigma = np.sqrt(shape2 / n_averages)
        return _finish(fd, np.maximum(sigma, floor), "coherence", "coherence", float(n_averages), False)

    assert a is not None
    sig, model = _roughness_sigma(y, a, q)
    return _finish(fd, np.maximum(sig, floor), "estimated", model)


def _averages_from_roughness(y: npt.NDArray[np.complex128], shape2: FloatArray, a: FloatArray, q: int) -> float:
    """The number of averages behind a coherence column, from the data's roughness: the median ratio
    of the windows' squared annihilated data to their coherence-shaped variance."""
    idx = np.arange(a.shape[0])[:, None] + np.arange(q)[None, :]
    ratios = []
    for k in range(y.shape[0]):
        d = _window_squares(y[k], a)
        s = np.sum(a**2 * shape2[k][idx], axis=1)
        ok = s > 0
        ratios.append(d[ok] / s[ok])
    r = np.concatenate(ratios)
    med = float(np.median(r)) if r.size else 0.0
    if med <= 0:
        raise InvalidParameterError(
            "the coherence is 1 everywhere and the data shows no roughness; give std",
            field="coherence",
        )
    return math.log(2.0) / med


def _roughness_sigma(y: npt.NDArray[np.complex128], a: FloatArray, q: int) -> tuple[FloatArray, str]:
    """Per-point sigma from the roughness, per channel the better of an additive and a proportional
    noise model (the narrower spread of the normalised window squares); the model's name."""
    sig = np.empty(y.shape, dtype=np.float64)
    models: list[str] = []
    for k in range(y.shape[0]):
        d = _window_squares(y[k], a)
        power = _smooth_power(y[k])
        idx = np.arange(a.shape[0])[:, None] + np.arange(q)[None, :]
        pw = np.sum(a**2 * power[idx], axis=1)  # sum a_i^2 |G_i|^2 over the window
        s2_add = float(np.median(d)) / math.log(2.0)
        ok = pw > 0
        rho2 = float(np.median(d[ok] / pw[ok])) / math.log(2.0) if np.any(ok) else 0.0
        spread_add = _log_iqr(d / s2_add) if s2_add > 0 else math.inf
        spread_prop = _log_iqr(d[ok] / (rho2 * pw[ok])) if rho2 > 0 else math.inf
        if spread_prop < spread_add:
            sig[k] = np.sqrt(rho2 * power)
            models.append("proportional")
        else:
            sig[k] = math.sqrt(s2_add)
            models.append("additive")
    return sig, models[0] if len(set(models)) == 1 else "mixed:" + ",".join(models)


def _finish(
    fd: FrequencyData,
    sigma: FloatArray,
    source: NoiseSource,
    model: str,
    n_averages: float | None = None,
    n_estimated: bool = False,
) -> NoiseEstimate:
    y2 = np.abs(fd.response) ** 2
    total = float(np.sum(y2))
    per = tuple(
        math.sqrt(float(np.sum(sigma[k] ** 2)) / float(np.sum(y2[k]))) if np.sum(y2[k]) > 0 else math.inf
        for k in range(sigma.shape[0])
    )
    sigma = np.ascontiguousarray(sigma, dtype=np.float64)
    sigma.setflags(write=False)
    return NoiseEstimate(
        sigma=sigma,
        level=math.sqrt(float(np.sum(sigma**2)) / total) if total > 0 else math.inf,
        level_abs=float(np.sqrt(np.mean(sigma**2))),
        per_channel=per, source=source, model=model, n_averages=n_averages,
        n_averages_estimated=n_estimated,
    )
