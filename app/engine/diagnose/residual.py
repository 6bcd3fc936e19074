"""Shared channels, noise level, the residual test and error figures (issue 6, steps 1-3).

The diagnosis works on a *flat* view of the comparison: every measured point of every
shared (output, input) channel of every excitation level is one entry of a few
vectors (the Laplace variable ``s = j omega``, the measured value, its noise standard
deviation, the model's response and integer codes for the output, the input, the
channel and the level). Every candidate effect is then a cheap vectorised correction
of the model's response computed once (section 5.5 of the seed compares models with
measurements point by point in the same way, Figures 5.12 and 5.13).

Noise convention: ``sigma`` is the standard deviation of the complex estimate,
``E|G_meas - G_true|^2 = sigma^2``, real and imaginary parts each carrying half.
Under that convention ``2 sum |R / sigma|^2`` is chi-square with ``2 N`` degrees of
freedom when the residual ``R = G_meas - G_model`` is noise (N complex points).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy import stats
from scipy.ndimage import median_filter

from app.engine.core.errors import InvalidParameterError, UnknownChannelError
from app.engine.core.fdata import FrequencyData
from app.engine.core.frequency import evaluator
from app.engine.core.statespace import ComplexArray, FloatArray, StateSpace, response_unit_factor
from app.engine.identification.fitmetrics import fit_metrics
from app.engine.identification.noise import estimate_noise

IntArray = npt.NDArray[np.int64]

#: Significance level of each of the two residual tests (size and whiteness).
ALPHA_RESIDUAL = 0.01
#: Running-median window (points) of the roughness noise estimator.
ROUGHNESS_WINDOW = 15
#: Smallest estimated noise, relative to |G_meas| (the resolution of the numbers).
SIGMA_FLOOR_REL = 1e-9
#: Replicates of the parametric bootstrap that calibrates the tests when the noise
#: level is estimated from the data (see :func:`residual_test`).
BOOTSTRAP_REPLICATES = 100


def unit_factor(model_units: dict[str, str], meas_units: dict[str, str]) -> float:
    """Factor turning a model response into the measurement's units (see
    :func:`app.engine.core.statespace.response_unit_factor`)."""
    return response_unit_factor(model_units, meas_units)


@dataclass(frozen=True)
class NoiseLevel:
    """Per-point noise standard deviation and where it came from.

    Attributes
    ----------
    sigma
        (N,) standard deviation of the complex estimate at every flat point.
    source
        ``"std"`` (the measurement's std column), ``"coherence"`` (from the coherence
        and the number of averages) or ``"estimated"`` (roughness of the residual about
        a local linear trend).
    dof
        Number of second differences behind an estimated sigma; ``inf`` when it is given.
    """

    sigma: FloatArray
    source: str
    dof: float


@dataclass(frozen=True)
class Shared:
    """The flat comparison data of a model and a measurement (all levels).

    ``G0`` is the model's response in the *measurement's* units (``factor`` times the
    model's). ``segments`` lists ``(start, stop)`` of every channel-and-level run of
    points in increasing frequency, for the whiteness test.
    """

    s: ComplexArray
    omega_rad_s: FloatArray
    Gm: ComplexArray
    G0: ComplexArray
    out_idx: IntArray
    in_idx: IntArray
    chan_idx: IntArray
    level_idx: IntArray
    channels: tuple[tuple[str, str], ...]
    levels: tuple[float | None, ...]
    outputs: tuple[str, ...]
    inputs: tuple[str, ...]
    segments: tuple[tuple[int, int], ...]
    factor: float
    noise: NoiseLevel
    std: FloatArray | None = None
    coherence: FloatArray | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def n(self) -> int:
        return int(self.s.size)

    @property
    def sigma(self) -> FloatArray:
        return self.noise.sigma

    def model_output_index(self, k: int) -> str:
        return self.outputs[k]

    def with_G0(self, G0: ComplexArray) -> Shared:
        """The same comparison with another model response (a rebuilt rig, say)."""
        return Shared(
            self.s, self.omega_rad_s, self.Gm, G0, self.out_idx, self.in_idx, self.chan_idx, self.level_idx,
            self.channels, self.levels, self.outputs, self.inputs, self.segments, self.factor, self.noise,
            self.std, self.coherence, dict(self.extra),
        )


def shared_channels(model: StateSpace, fds: Sequence[FrequencyData]) -> list[tuple[str, str]]:
    """The (output, input) channels the model and the measurement both have, measurement order."""
    out: list[tuple[str, str]] = []
    for fd in fds:
        for o, i in fd.channels:
            if o in model.outputs and i in model.inputs and (o, i) not in out:
                out.append((o, i))
    return out


def model_response_flat(
    model: StateSpace, fds: Sequence[FrequencyData], channels: Sequence[tuple[str, str]]
) -> ComplexArray:
    """The model's response at the flat points (model units), one decomposition for all levels."""
    outs = list(dict.fromkeys(o for o, _ in channels))
    ins = list(dict.fromkeys(i for _, i in channels))
    sub = model.select(outs, ins)
    ev = evaluator(sub)
    parts = []
    for fd in fds:
        g = ev.at(fd.omega_rad_s)
        for o, i in fd.channels:
            if (o, i) in channels:
                parts.append(g[outs.index(o), ins.index(i), :])
    return np.concatenate(parts) if parts else np.zeros(0, dtype=np.complex128)


def build_shared(
    model: StateSpace,
    fds: Sequence[FrequencyData],
    n_averages: int | None = None,
) -> Shared:
    """Match the model and the measurement channel by channel and flatten them (step 1).

    Parameters
    ----------
    model
        Any stored model.
    fds
        The measurement, one FrequencyData per excitation level.
    n_averages
        Number of averages behind a ``coherence`` column (needed to turn coherence into
        a noise level; without it the level is estimated from the residual's
        roughness); ignored when a ``std`` column is present.

    Raises
    ------
    UnknownChannelError
        When no (output, input) channel is shared (``field="measurement_id"``).
    InvalidParameterError
        For an empty measurement or unknown units.
    """
    if not fds:
        raise InvalidParameterError("the measurement holds no data", field="measurement_id")
    channels = shared_channels(model, fds)
    if not channels:
        meas = sorted({f"{o}/{i}" for fd in fds for o, i in fd.channels})
        raise UnknownChannelError(
            f"the model and the measurement share no channel: the model maps inputs {list(model.inputs)} "
            f"to outputs {list(model.outputs)}, the measurement holds {meas}",
            field="measurement_id",
        )
    outputs = tuple(dict.fromkeys(o for o, _ in channels))
    inputs = tuple(dict.fromkeys(i for _, i in channels))
    units0 = fds[0].units
    for fd in fds:
        if fd.units != units0:
            raise InvalidParameterError("all excitation levels must use the same units", field="units")
    factor = unit_factor(model.units, units0)
    s_parts, gm_parts, o_parts, i_parts, c_parts, l_parts = [], [], [], [], [], []
    std_parts: list[FloatArray] = []
    coh_parts: list[FloatArray] = []
    has_std = all(fd.std is not None for fd in fds)
    has_coh = all(fd.coherence is not None for fd in fds)
    segments = []
    start = 0
    # excitation levels that share no channel with the model take no part
    fds = [fd for fd in fds if any(ch in channels for ch in fd.channels)]
    for lev, fd in enumerate(fds):
        for k, (o, i) in enumerate(fd.channels):
            if (o, i) not in channels:
                continue
            F = fd.points
            s_parts.append(1j * fd.omega_rad_s)
            gm_parts.append(fd.response[k])
            o_parts.append(np.full(F, outputs.index(o)))
            i_parts.append(np.full(F, inputs.index(i)))
            c_parts.append(np.full(F, channels.index((o, i))))
            l_parts.append(np.full(F, lev))
            if has_std:
                assert fd.std is not None
                std_parts.append(fd.std[k])
            if has_coh:
                assert fd.coherence is not None
                coh_parts.append(fd.coherence[k])
            segments.append((start, start + F))
            start += F
    s = np.concatenate(s_parts).astype(np.complex128)
    Gm = np.concatenate(gm_parts).astype(np.complex128)
    G0 = factor * model_response_flat(model, fds, channels)
    std = np.concatenate(std_parts) if has_std else None
    coh = np.concatenate(coh_parts) if has_coh else None
    segs = tuple(segments)
    if not np.any(np.abs(Gm) > 0):
        raise InvalidParameterError("the measured response is zero on every shared channel", field="measurement_id")
    # the resolution of the numbers themselves (printed or computed FRFs carry about 1e-10
    # relative rounding): an estimated noise level never goes below it, or a measurement
    # that *is* the model's own response would be "explained" by rounding patterns
    floor = np.empty(Gm.size)
    for a, b in segs:
        floor[a:b] = SIGMA_FLOOR_REL * (np.abs(Gm[a:b]) + 1e-3 * float(np.max(np.abs(Gm[a:b]))))
    if has_std or (has_coh and n_averages is not None):
        noise = _given_noise(fds, channels, n_averages)
    else:
        sig, used = roughness_sigma(Gm - G0, s.imag, segs, floor)
        noise = NoiseLevel(sig, "estimated", used)
    return Shared(
        s, s.imag.copy(), Gm, G0, np.concatenate(o_parts).astype(np.int64),
        np.concatenate(i_parts).astype(np.int64), np.concatenate(c_parts).astype(np.int64),
        np.concatenate(l_parts).astype(np.int64), tuple(channels),
        tuple(fd.excitation_level for fd in fds), outputs, inputs, segs, factor, noise, std, coh,
        {"sigma_floor": floor},
    )


def _second_difference_weights(w: FloatArray) -> FloatArray:
    """Unit-norm weights of the second divided difference on three neighbouring points.

    They annihilate any locally linear trend, so on a smooth response only noise (and
    curvature, which the running median ignores at sharp resonances) remains.
    """
    w0, w1, w2 = w[:-2], w[1:-1], w[2:]
    a = 1.0 / ((w0 - w1) * (w0 - w2))
    b = 1.0 / ((w1 - w0) * (w1 - w2))
    c = 1.0 / ((w2 - w0) * (w2 - w1))
    norm = np.sqrt(a * a + b * b + c * c)
    return np.stack([a / norm, b / norm, c / norm], axis=0)


def _running_median(x: FloatArray, window: int) -> FloatArray:
    """Running median along the last axis (edges: nearest value)."""
    if x.shape[-1] <= window:
        return np.broadcast_to(np.median(x, axis=-1, keepdims=True), x.shape).copy()
    size = (1,) * (x.ndim - 1) + (window,)
    return np.asarray(median_filter(x, size=size, mode="nearest"), dtype=np.float64)


def roughness_sigma(
    R: ComplexArray, omega: FloatArray, segments: Sequence[tuple[int, int]], floor: FloatArray | None = None
) -> tuple[FloatArray, float]:
    """Noise standard deviation from the roughness of ``R`` about a local linear trend.

    For white complex noise of standard deviation sigma, the unit-norm second
    difference ``d`` has ``|d|^2 ~ sigma^2 Exp(1)``, whose median is ``sigma^2 ln 2``;
    a running median over ``ROUGHNESS_WINDOW`` points follows frequency-dependent
    noise and ignores the few points where a sharp resonance curves the residual. The
    estimate is biased (median of a mixture, Jensen) and correlated with the residual
    it came from; :func:`residual_test` calibrates for both by a parametric bootstrap.
    ``R`` may carry leading batch axes (bootstrap replicates).

    Returns
    -------
    sigma : array shaped like R
    points : float
        Number of second differences used.
    """
    sigma = np.empty(R.shape)
    used = 0
    for a, b in segments:
        r = R[..., a:b]
        w = omega[a:b]
        if r.shape[-1] < 5:
            raise InvalidParameterError(
                "estimating the noise from the data needs at least 5 frequencies per channel; "
                "give a std column instead", field="std",
            )
        W = _second_difference_weights(w)
        d = W[0] * r[..., :-2] + W[1] * r[..., 1:-1] + W[2] * r[..., 2:]
        med = _running_median(np.abs(d) ** 2, ROUGHNESS_WINDOW) / np.log(2.0)
        var = np.concatenate([med[..., :1], med, med[..., -1:]], axis=-1)
        sigma[..., a:b] = np.sqrt(np.maximum(var, 1e-300))
        used += r.shape[-1] - 2
    if floor is not None:
        sigma = np.maximum(sigma, floor)
    return sigma, float(used)


def _given_noise(
    fds: Sequence[FrequencyData], channels: Sequence[tuple[str, str]], n_averages: int | None
) -> NoiseLevel:
    """The noise level the measurement states: its std column, or its coherence with the
    number of averages, through :func:`app.engine.identification.noise.estimate_noise` (the one
    implementation identification and diagnosis share; the coherence route is the H1
    random error of Bendat and Piersol, Random Data, ch. 9)."""
    parts = []
    source = "std"
    for fd in fds:
        est = estimate_noise(fd, n_averages=n_averages)
        source = est.source
        for k, ch in enumerate(fd.channels):
            if ch in channels:
                parts.append(np.asarray(est.sigma[k], dtype=np.float64))
    return NoiseLevel(np.concatenate(parts), source, float("inf"))


@dataclass(frozen=True)
class ResidualTest:
    """Is the residual more than noise? (step 3)

    Attributes
    ----------
    statistic
        Reduced chi-square ``mean |R / sigma|^2`` (1 for noise).
    chi_square, dof
        ``2 sum |R / sigma|^2`` and its ``2 N`` degrees of freedom.
    p_value
        Probability of a chi-square at least this large from noise alone (an F test
        when sigma itself was estimated from the data).
    whiteness_z, whiteness_p_value
        Lag-one correlation of the normalised residual across neighbouring frequencies,
        as a standard normal score, and its one-sided p-value (noise is white over
        frequency, a missing effect is smooth and correlates positively).
    explained
        True when both p-values are at least ``alpha``: the residual is noise, there is
        nothing to explain.
    """

    statistic: float
    chi_square: float
    dof: int
    p_value: float
    whiteness_z: float
    whiteness_p_value: float
    alpha: float
    explained: bool

    def to_dict(self) -> dict[str, Any]:
        return {
            "statistic": self.statistic, "p_value": self.p_value,
            "whiteness_p_value": self.whiteness_p_value, "explained": self.explained,
            "chi_square": self.chi_square, "dof": self.dof, "whiteness_z": self.whiteness_z,
            "alpha": self.alpha,
        }


#: Shortest channel run for which the whiteness test has the power to gate the search.
WHITENESS_MIN_POINTS = 10


def white_but_large(test: ResidualTest, sh: Shared) -> bool:
    """The residual fails the size test but is white, on channels long enough to tell.

    Such a residual has no structure an effect could explain: it is noise larger than
    the stated level (or data not from this system). On short channels (fewer than
    ``WHITENESS_MIN_POINTS`` frequencies) whiteness cannot be judged and this is False.
    """
    if test.explained or test.whiteness_p_value < test.alpha:
        return False
    return min(b - a for a, b in sh.segments) >= WHITENESS_MIN_POINTS


def chi_square(R: ComplexArray, sigma: FloatArray) -> float:
    """``2 sum |R / sigma|^2``: chi-square with 2N degrees of freedom for noise."""
    r = R / sigma
    return float(2.0 * np.sum(r.real**2 + r.imag**2))


def _whiteness_parts(r: ComplexArray, segments: Sequence[tuple[int, int]]) -> tuple[FloatArray, FloatArray]:
    num = np.zeros(r.shape[:-1])
    den = np.zeros(r.shape[:-1])
    for a, b in segments:
        x = r[..., a:b]
        if x.shape[-1] < 2:
            continue
        prod = x[..., :-1] * np.conj(x[..., 1:])
        num = num + np.sum(prod.real, axis=-1)
        den = den + np.sum(np.abs(x[..., :-1]) ** 2 * np.abs(x[..., 1:]) ** 2, axis=-1) / 2.0
    return num, den


def whiteness(R: ComplexArray, sigma: FloatArray, segments: Sequence[tuple[int, int]]) -> tuple[float, float]:
    """Self-normalised lag-one correlation score across neighbouring frequencies.

    ``z = sum Re(r_f conj r_{f+1}) / sqrt(sum |r_f|^2 |r_{f+1}|^2 / 2)`` over every
    channel run; for circular white noise each term has mean zero and the terms are
    uncorrelated, so z is standard normal whatever the noise scale (with a sigma that
    does not depend on the residual). Returns ``(z, one-sided p)``.
    """
    num, den = _whiteness_parts(R / sigma, segments)
    if float(den) <= 0:
        return 0.0, 0.5
    z = float(num) / np.sqrt(float(den))
    return float(z), float(stats.norm.sf(z))


def _null_moments(sh: Shared) -> tuple[float, float, float, float]:
    """Mean and standard deviation of the two test statistics for pure noise, when sigma
    is estimated from the data by :func:`roughness_sigma`.

    Parametric bootstrap (Efron and Tibshirani, An Introduction to the Bootstrap,
    ch. 6): complex Gaussian noise with the estimated sigma profile is put through the
    same estimator and the same statistics ``BOOTSTRAP_REPLICATES`` times (fixed seed,
    so a diagnosis is reproducible). This absorbs the estimator's bias and its
    correlation with the residual, which would otherwise raise false alarms.
    """
    if "null_moments" in sh.extra:
        return sh.extra["null_moments"]  # type: ignore[no-any-return]
    rng = np.random.default_rng(20260613)
    shape = (BOOTSTRAP_REPLICATES, sh.n)
    n = sh.sigma / np.sqrt(2.0) * (rng.standard_normal(shape) + 1j * rng.standard_normal(shape))
    sig, _ = roughness_sigma(n, sh.omega_rad_s, sh.segments, sh.extra.get("sigma_floor"))
    r = n / sig
    st = np.mean(r.real**2 + r.imag**2, axis=-1)
    num, den = _whiteness_parts(r, sh.segments)
    zz = num / np.sqrt(np.maximum(den, 1e-300))
    mom = (float(np.mean(st)), float(np.std(st, ddof=1)), float(np.mean(zz)), float(np.std(zz, ddof=1)))
    sh.extra["null_moments"] = mom
    return mom


def residual_test(R: ComplexArray, sh: Shared, alpha: float = ALPHA_RESIDUAL) -> ResidualTest:
    """The two tests of step 3 on residual ``R`` at the flat points of ``sh``.

    With a given noise level (std column, coherence) the size test is exact:
    ``2 sum |R / sigma|^2`` against chi-square with 2N degrees of freedom, and the
    whiteness score against the standard normal. With an estimated noise level the
    sigma is re-estimated from ``R`` itself and both statistics are referred to their
    bootstrap null mean and spread (normal approximation, N is in the thousands).
    """
    dof = 2 * R.size
    if sh.noise.source == "estimated":
        sig, _ = roughness_sigma(R, sh.omega_rad_s, sh.segments, sh.extra.get("sigma_floor"))
        chi2 = chi_square(R, sig)
        red = chi2 / dof
        z, _ = whiteness(R, sig, sh.segments)
        m_s, s_s, m_z, s_z = _null_moments(sh)
        p = float(stats.norm.sf((red - m_s) / s_s))
        pw = float(stats.norm.sf((z - m_z) / s_z))
        z = (z - m_z) / s_z
    else:
        chi2 = chi_square(R, sh.sigma)
        red = chi2 / dof
        p = float(stats.chi2.sf(chi2, dof))
        z, pw = whiteness(R, sh.sigma, sh.segments)
    floor = sh.extra.get("sigma_floor")
    # a residual within ten times the resolution of the numbers is explained whatever its
    # (rounding) pattern: the whiteness score is scale-free and would see structure in it
    negligible = floor is not None and bool(np.all(np.abs(R) <= 10.0 * floor))
    return ResidualTest(red, chi2, dof, p, z, pw, alpha, bool((p >= alpha and pw >= alpha) or negligible))


def _level_views(sh: Shared) -> list[tuple[FrequencyData, list[tuple[int, int]]]]:
    """Each level's shared channels as a FrequencyData, with the flat segments of its rows."""
    if "level_views" in sh.extra:
        return sh.extra["level_views"]  # type: ignore[no-any-return]
    views = []
    for lev in range(len(sh.levels)):
        segs = [(a, b) for a, b in sh.segments if sh.level_idx[a] == lev]
        chans = tuple(sh.channels[int(sh.chan_idx[a])] for a, _ in segs)
        fd = FrequencyData(sh.omega_rad_s[segs[0][0]:segs[0][1]].copy(), chans,
                           np.array([sh.Gm[a:b] for a, b in segs]), excitation_level=sh.levels[lev])
        views.append((fd, segs))
    sh.extra["level_views"] = views
    return views


def error_figures(sh: Shared, G: ComplexArray) -> dict[str, Any]:
    """NRMSE, fit %, dB and phase errors of response ``G`` against the measurement.

    Computed by :func:`app.engine.identification.fitmetrics.fit_metrics` per excitation level
    (``nrmse = sqrt(sum |G_meas - G|^2 / sum |G_meas|^2)`` over the shared channels and
    band, ``db_rms`` the rms of ``20 log10(|G| / |G_meas|)``, ``phase_rms_deg`` the rms
    of the wrapped phase of ``G / G_meas``) and pooled exactly over the levels (sums of
    squares add). Per-channel rows carry ``excitation_level`` when there are several.
    """
    views = _level_views(sh)
    rss = yy = yc = db2 = ph2 = 0.0
    npts = 0
    per: list[dict[str, Any]] = []
    for fd, segs in views:
        g = np.array([G[a:b] for a, b in segs])
        fm = fit_metrics(fd, g)
        y2 = float(np.sum(np.abs(fd.response) ** 2))
        r2 = fm.nrmse**2 * y2
        rss += r2
        yy += y2
        yc += float(np.sum(np.abs(fd.response - fd.response.mean(axis=1, keepdims=True)) ** 2))
        n = fd.response.size
        db2 += fm.db_rms**2 * n
        ph2 += fm.phase_rms_deg**2 * n
        npts += n
        for ch in fm.per_channel:
            row = ch.to_dict()
            if len(views) > 1:
                row["excitation_level"] = fd.excitation_level
            per.append(row)
    out = {
        "nrmse": float(np.sqrt(rss / yy)) if yy > 0 else None,
        "fit_percent": float(100.0 * (1.0 - np.sqrt(rss / yc))) if yc > 0 else None,
        "db_rms": float(np.sqrt(db2 / npts)), "phase_rms_deg": float(np.sqrt(ph2 / npts)),
        "per_channel": [_finite(r) for r in per],
    }
    return _finite(out)


def _finite(d: dict[str, Any]) -> dict[str, Any]:
    """Non-finite figures (a channel whose data are all zero) become None: JSON has no inf."""
    return {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in d.items()}


def noise_nrmse(sh: Shared) -> float:
    """The NRMSE that noise alone would give: ``sqrt(sum sigma^2 / sum |G_meas|^2)``."""
    return float(np.sqrt(np.sum(sh.sigma**2) / np.sum(np.abs(sh.Gm) ** 2)))
