"""b_max under parameter uncertainty (Monte Carlo / Latin hypercube) and rig parameter sweeps.

A rig parameter known only to a few per cent (Young's modulus, a flexure web, an
actuator gain) makes b_max of eq. (5.15)'s g_yt,w a random variable. This module draws
the parameters, rebuilds the rig for each sample and computes its b_max, and condenses
the samples into percentiles, a histogram and per-parameter sensitivities.

Reproducibility. Sample i's uniforms come from ``numpy.random.SeedSequence(seed,
spawn_key=(0, i))`` alone (Latin hypercube: plus one permutation per parameter from
``spawn_key=(1, j)``), and each sample's b_max depends only on its parameter values, so
the results are identical bit for bit however the samples are split among workers
(every evaluation runs with one BLAS thread).

The fast path (:class:`RigSampler`). Per sample only what the parameters touch is
rebuilt: a parameter of ``actuators``/``sensors`` keeps the supported structure's
undamped modal decomposition (M psi = mu K psi, the expensive part of
:func:`app.engine.structure.rig.build_rig`), which is reused; structural parameters
re-assemble and re-solve it. The closed loop is never decomposed with eigenvectors:
its poles come from ``eigvals`` (stability and the frequency grid), and the channel is
evaluated from four open-loop modal sums through the PD feedback (the closed loop of
eq. 5.9 written as G = H_oi - H_oP K (I + H_PP K)^-1 H_Pi with K(s) = diag(K_P - k_s +
K_D s / (tau_D s + 1))), O(modes) per frequency. The minimum of Re G found on the
pole-placed grid of :func:`app.engine.stability.bmax.omega_grid` is refined by bounded
Brent minimisation and verified by a dense LU solve of the closed loop (same 1e-8 as
:func:`app.engine.stability.bmax.b_max`). A sample whose closed loop is unstable is
stable at no depth: its b_max is 0.

Sensitivities. Spearman's rank correlation of each parameter with b_max, and a
first-order variance share S_j = Var(E[b_max | X_j]) / Var(b_max) estimated from
equal-count bins of X_j (Saltelli et al. 2008, ch. 1; a given-data estimator, biased
up by about bins/samples).

References
----------
Source, chapter 5, eqs. (5.1)-(5.9) (the rig) and section 5.3 (b_max).
McKay, M. D., Beckman, R. J. and Conover, W. J. (1979), "A comparison of three methods
for selecting values of input variables", Technometrics 21, 239-245 (Latin hypercube).
Saltelli, A. et al. (2008), *Global Sensitivity Analysis: The Primer*, Wiley.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
import scipy.linalg
import scipy.optimize
import scipy.stats

from app.engine.core.errors import EngineError, InvalidParameterError, NotConvergedError
from app.engine.core.statespace import FloatArray
from app.engine.stability.bmax import VERIFY_RTOL, omega_grid
from app.engine.structure.beam import reduce_dofs
from app.engine.structure.rig import RigDescription, build_rig, get_parameter, with_parameters

DISTRIBUTIONS = ("normal", "lognormal", "uniform", "truncated_normal")
SAMPLING = ("random", "latin_hypercube")
PERCENTILES = (1, 5, 50, 95, 99)
_U_EDGE = 2.0**-53


# --------------------------------------------------------------------------- distributions


@dataclass(frozen=True)
class Distribution:
    """One parameter's distribution.

    ``normal(mean, std)``; ``lognormal(mean, std)`` with the mean and standard deviation
    of the quantity itself (not of its logarithm: sigma^2 = ln(1 + std^2/mean^2),
    mu = ln(mean) - sigma^2/2); ``uniform(low, high)``; ``truncated_normal(mean, std,
    low, high)`` (the normal restricted to [low, high]).
    """

    dist: str
    mean: float | None = None
    std: float | None = None
    low: float | None = None
    high: float | None = None

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any], field: str) -> Distribution:
        """Validate ``{"dist": ..., ...}``; errors name ``field`` (the parameter path)."""
        if not isinstance(doc, Mapping):
            raise InvalidParameterError(f"{field} must be an object like {{'dist': 'normal', 'mean', 'std'}}",
                                        field=field)
        doc = {k: v for k, v in doc.items() if v is not None}  # an absent and a null bound are the same
        dist = doc.get("dist")
        if dist not in DISTRIBUTIONS:
            raise InvalidParameterError(f"{field}.dist must be one of {list(DISTRIBUTIONS)}, got {dist!r}",
                                        field=f"{field}.dist")
        need = {"normal": ("mean", "std"), "lognormal": ("mean", "std"), "uniform": ("low", "high"),
                "truncated_normal": ("mean", "std", "low", "high")}[dist]
        extra = sorted(set(doc) - {"dist", *need})
        if extra:
            raise InvalidParameterError(f"{field}.{extra[0]} is not a parameter of a {dist} distribution "
                                        f"(it takes {list(need)})", field=f"{field}.{extra[0]}")
        vals: dict[str, float] = {}
        for k in need:
            v = doc.get(k)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(float(v)):
                raise InvalidParameterError(f"{field}.{k} must be a finite number", field=f"{field}.{k}")
            vals[k] = float(v)
        if "std" in vals and vals["std"] < 0:
            raise InvalidParameterError(f"{field}.std must be >= 0", field=f"{field}.std")
        if dist == "lognormal" and vals["mean"] <= 0:
            raise InvalidParameterError(f"{field}.mean of a lognormal must be > 0", field=f"{field}.mean")
        if "low" in vals and not vals["low"] <= vals["high"]:
            raise InvalidParameterError(f"{field}.low must be <= high", field=f"{field}.high")
        if dist == "truncated_normal":
            if not vals["low"] <= vals["mean"] <= vals["high"]:
                raise InvalidParameterError(f"{field}.mean must lie in [low, high]", field=f"{field}.mean")
        return cls(dist, vals.get("mean"), vals.get("std"), vals.get("low"), vals.get("high"))

    def ppf(self, u: npt.ArrayLike) -> FloatArray:
        """Inverse CDF at probabilities ``u`` in (0, 1)."""
        q = np.clip(np.asarray(u, dtype=float), _U_EDGE, 1.0 - _U_EDGE)
        if self.dist == "uniform":
            assert self.low is not None and self.high is not None
            return self.low + q * (self.high - self.low)
        assert self.mean is not None and self.std is not None
        if self.std == 0:
            return np.full(q.shape, self.mean)
        if self.dist == "normal":
            return np.asarray(scipy.stats.norm.ppf(q, loc=self.mean, scale=self.std), dtype=float)
        if self.dist == "lognormal":
            s2 = math.log1p((self.std / self.mean) ** 2)
            mu = math.log(self.mean) - 0.5 * s2
            return np.exp(mu + math.sqrt(s2) * scipy.stats.norm.ppf(q))
        assert self.low is not None and self.high is not None
        if self.low == self.high:
            return np.full(q.shape, self.low)
        a, b = (self.low - self.mean) / self.std, (self.high - self.mean) / self.std
        return np.asarray(scipy.stats.truncnorm.ppf(q, a, b, loc=self.mean, scale=self.std), dtype=float)

    def to_dict(self) -> dict[str, Any]:
        return {k: v for k, v in (("dist", self.dist), ("mean", self.mean), ("std", self.std),
                                  ("low", self.low), ("high", self.high)) if v is not None}


def sample_uniforms(n_params: int, start: int, stop: int, seed: int, sampling: str = "random",
                    total: int | None = None) -> FloatArray:
    """Uniforms of samples ``start..stop-1``, shape (stop - start, n_params).

    Sample i's numbers come from ``SeedSequence(seed, spawn_key=(0, i))`` only, so any
    split of the samples gives the same values. Latin hypercube (``total`` samples in
    all) places sample i of parameter j in stratum perm_j[i], perm_j drawn from
    ``SeedSequence(seed, spawn_key=(1, j))``.
    """
    if sampling not in SAMPLING:
        raise InvalidParameterError(f"sampling must be one of {list(SAMPLING)}", field="sampling")
    if seed < 0:
        raise InvalidParameterError("seed must be >= 0", field="seed")
    u = np.empty((stop - start, n_params))
    for r, i in enumerate(range(start, stop)):
        u[r] = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(0, i))).random(n_params)
    if sampling == "latin_hypercube":
        if total is None or total < stop:
            raise InvalidParameterError("Latin hypercube sampling needs the total sample count", field="samples")
        for j in range(n_params):
            perm = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(1, j))).permutation(total)
            u[:, j] = (perm[start:stop] + u[:, j]) / total
    return u


# --------------------------------------------------------------------------- the fast path

_TOKEN = re.compile(r"([^.\[\]]+)|\[(\d+)\]")


def _tokens(path: str) -> list[str | int]:
    """``"actuators[0].kd_Ns_per_m"`` -> ``["actuators", 0, "kd_Ns_per_m"]`` (the rig's path syntax)."""
    return [m.group(1) if m.group(1) is not None else int(m.group(2)) for m in _TOKEN.finditer(path)]


_NON_STRUCTURAL = ("actuators", "sensors", "mode_criterion", "name", "description", "assumptions")


@dataclass
class _Structure:
    chain: Any
    kept: npt.NDArray[np.int64]
    Phi: FloatArray
    omega: FloatArray
    modal_c: FloatArray


def _structure(desc: RigDescription) -> _Structure:
    """The supported structure's undamped modes (mass-normalised) and modal damping (eq. 5.4)."""
    chain = desc.chain()
    Ms, Ks = chain.assemble()
    if desc.support.type == "clamped":
        M, K, kept = reduce_dofs(Ms, Ks, [0, 1])
    else:
        M, K, kept = reduce_dofs(Ms, Ks, [])
        K[0, 0] += desc.support.k_translational_N_per_m
        K[1, 1] += desc.support.k_rotational_Nm_per_rad
    try:
        mu, Psi = scipy.linalg.eigh(M, K)
    except np.linalg.LinAlgError:
        raise InvalidParameterError("the structure is not held against rigid motion", field="support") from None
    if not np.all(mu > 0):
        raise InvalidParameterError("the mass matrix is not positive definite", field="segments")
    order = np.argsort(-mu)
    mu, Psi = mu[order], Psi[:, order]
    omega = 1.0 / np.sqrt(mu)
    Phi = Psi / np.sqrt(mu)[None, :]
    nq = M.shape[0]
    if desc.damping.type == "rayleigh":
        modal_c = desc.damping.alpha_per_s + desc.damping.beta_s * omega**2
    else:
        zeta = np.full(nq, desc.damping.other_zeta)
        for mode, z in desc.damping.modes:
            if mode > nq:
                raise InvalidParameterError(f"damping mode {mode} does not exist", field="damping.modes")
            zeta[mode - 1] = z
        modal_c = 2.0 * zeta * omega
    return _Structure(chain, kept, Phi, omega, modal_c)


def _structure_key(desc: RigDescription) -> str:
    doc = desc.to_dict()
    return json.dumps({k: v for k, v in doc.items() if k not in _NON_STRUCTURAL}, sort_keys=True)


@dataclass(frozen=True)
class SampleResult:
    """b_max of one sample (``status``: ok, unstable, invalid, failed) and why not."""

    b_max: float
    chatter_frequency_rad_s: float
    status: str
    reason: str = ""


@dataclass
class RigSampler:
    """b_max of a rig's channel for parameter values at JSON paths, reusing the structure.

    Parameters
    ----------
    desc
        The nominal rig.
    paths
        Parameter paths (``"materials.aluminium.E_Pa"``, ``"actuators[0].kd_Ns_per_m"``).
    output, input
        The channel (default the cutting transfer function y_t / w).
    """

    desc: RigDescription
    paths: tuple[str, ...]
    output: str = "y_t"
    input: str = "w"
    _cache: dict[str, _Structure] = field(default_factory=dict, repr=False, compare=False)
    _base_json: str | None = field(default=None, repr=False, compare=False)
    _tokens: list[list[str | int]] = field(default_factory=list, repr=False, compare=False)
    _integer: tuple[bool, ...] = field(default=(), repr=False, compare=False)

    def __post_init__(self) -> None:
        integer = []
        for p in self.paths:
            v = get_parameter(self.desc, p)  # refuses a path that does not exist (field = the path)
            if isinstance(v, bool) or not isinstance(v, int | float):
                raise InvalidParameterError(f"parameter {p!r} is not a number in the rig (it is {v!r})", field=p)
            integer.append(isinstance(v, int))
        self._integer = tuple(integer)
        if self.output not in [s.output for s in self.desc.sensors]:
            raise InvalidParameterError(f"output {self.output!r} is not a sensor of the rig", field="output")
        if self.input not in [a.input for a in self.desc.actuators]:
            raise InvalidParameterError(f"input {self.input!r} is not an actuator input of the rig", field="input")

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_cache"] = {}  # workers rebuild it
        return state

    def nominal_values(self) -> FloatArray:
        return np.array([float(get_parameter(self.desc, p)) for p in self.paths])

    def _struct(self, desc: RigDescription) -> _Structure:
        key = _structure_key(desc)
        s = self._cache.get(key)
        if s is None:
            s = _structure(desc)
            self._cache.clear()  # keep one: samples that vary the structure never repeat
            self._cache[key] = s
        return s

    def with_values(self, values: Sequence[float] | FloatArray) -> RigDescription:
        """The rig with ``values`` at ``paths``, re-validated (as :func:`with_parameters`).

        A parameter that is an integer in the rig (a node number, a count of elements) takes
        integral values only, written as integers; any other value is refused naming the path
        (a sample then reports that reason, not the rig's refusal of a float node).

        The document is copied through JSON text, not ``copy.deepcopy`` (10 x faster on the
        seed rig: 0.2 against 2 ms, a tenth of a sample's cost).
        """
        if self._base_json is None:
            self._base_json = json.dumps(self.desc.to_dict())
            self._tokens = [_tokens(p) for p in self.paths]
        doc = json.loads(self._base_json)
        for path, tokens, integer, v in zip(self.paths, self._tokens, self._integer, values, strict=True):
            node = doc
            for t in tokens[:-1]:
                node = node[t]
            x = float(v)
            if integer and not x.is_integer():
                raise InvalidParameterError(f"parameter {path!r} is an integer in the rig (a node number or a count); "
                                            f"{x:g} is not", field=path)
            node[tokens[-1]] = int(x) if integer else x
        return RigDescription.from_dict(doc)

    def evaluate(self, values: Sequence[float] | FloatArray) -> SampleResult:
        """b_max of the rig with ``values`` at ``paths`` (one BLAS thread: see module doc)."""
        try:
            desc = self.with_values(values)
        except EngineError as exc:
            return SampleResult(0.0, 0.0, "invalid", str(exc))
        try:
            return channel_b_max(desc, self._struct(desc), self.output, self.input)
        except EngineError as exc:
            return SampleResult(0.0, 0.0, "failed", str(exc))


#: Structural modes whose peak open-loop contribution to the channel, |phi_o phi_i| / (omega c)
#: (and to the actuator paths), is below this fraction of the largest do not get grid
#: points of their own; they stay in every sum.
GRID_MODE_RTOL = 1e-6


def _grid(poles: npt.NDArray[np.complex128], omega: FloatArray, cm: FloatArray, r_direct: FloatArray,
          r_paths: FloatArray) -> FloatArray:
    """The b_max grid of :func:`omega_grid`, placed on the closed-loop poles that matter.

    A closed-loop pole gets its 61 points when it lies below twice the highest
    structural mode whose peak contribution (direct or through an actuator path) is
    at least ``GRID_MODE_RTOL`` of the largest; the logarithmic grid covers every pole.
    """
    peak = np.maximum(r_direct, r_paths) / np.maximum(omega * np.maximum(cm, 1e-300), 1e-300)
    keep = peak >= GRID_MODE_RTOL * float(np.max(peak))
    w_cut = 2.0 * float(np.max(omega[keep])) if np.any(keep) else float(np.max(np.abs(poles)))
    near = poles[np.abs(poles) <= w_cut]
    base = omega_grid(near)
    mags = np.abs(poles[poles != 0])
    lo, hi = float(mags.min()) * 1e-3, float(mags.max()) * 1e2
    logs = np.logspace(np.log10(lo), np.log10(hi), int(max(1.0, np.log10(hi / lo)) * 60) + 1)
    return np.unique(np.concatenate([base, logs]))


def _dense_loop(acts: Any, phi_a: FloatArray, omega: FloatArray, cm: FloatArray, phi_in: FloatArray,
                phi_o: FloatArray, velocity: bool) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(A, b, c) of the PD closed loop in modal coordinates z = [Omega eta; d eta/dt] plus one
    state per filtered derivative (as build_rig), from the actuators' and the channel's modal rows."""
    nq = omega.size
    n_s = 2 * nq
    filtered = [i for i, a in enumerate(acts) if a.tau_D_s > 0]
    n = n_s + len(filtered)
    A = np.zeros((n, n))
    A[:nq, nq:n_s] = np.diag(omega)
    A[nq:n_s, :nq] = -np.diag(omega)
    A[nq:n_s, nq:n_s] = -np.diag(cm)
    for i, a in enumerate(acts):
        f = np.concatenate([np.zeros(nq), phi_a[i]])
        yd = np.concatenate([phi_a[i] / omega, np.zeros(nq)])
        yv = np.concatenate([np.zeros(nq), phi_a[i]])
        if i in filtered:
            j = n_s + filtered.index(i)
            A[j, j] = -1.0 / a.tau_D_s
            A[j, :n_s] = yd
        if a.controller == "pd":
            A[:n_s, :n_s] += (a.ks_N_per_m - a.kp_N_per_m) * np.outer(f, yd)
            if i in filtered:
                j = n_s + filtered.index(i)
                A[:n_s, :n_s] -= a.kd_Ns_per_m * np.outer(f, yd) / a.tau_D_s
                A[:n_s, j] += a.kd_Ns_per_m * f / a.tau_D_s**2
            else:
                A[:n_s, :n_s] -= a.kd_Ns_per_m * np.outer(f, yv)
    b = np.zeros(n)
    b[nq:n_s] = phi_in
    c = np.zeros(n)
    if velocity:
        c[nq:n_s] = phi_o
    else:
        c[:nq] = phi_o / omega
    return A, b, c


def channel_b_max(desc: RigDescription, st: _Structure, output: str, input: str) -> SampleResult:
    """b_max of ``output``/``input`` of the rig's PD closed loop from its structure's modes."""
    chain, kept, Phi, omega, cm = st.chain, st.kept, st.Phi, st.omega, st.modal_c

    def shape(pos: Any) -> FloatArray:
        if pos.node is not None:
            c = np.zeros(chain.n_dofs)
            c[2 * (pos.node - 1)] = 1.0
        else:
            c = chain.shape_vector(pos.distance_m)
        return np.asarray(c[kept], dtype=float)

    acts = desc.actuators
    phi_a = np.array([shape(a.position) @ Phi for a in acts])  # (r, nq)
    j_in = [a.input for a in acts].index(input)
    sensor = next(s for s in desc.sensors if s.output == output)
    phi_o = shape(sensor.position) @ Phi
    velocity = sensor.quantity == "velocity"
    pd = [i for i, a in enumerate(acts) if a.controller == "pd"]

    # dense closed loop (modal coordinates, the filter states of build_rig): poles and the check
    A, b, c = _dense_loop(acts, phi_a, omega, cm, phi_a[j_in], phi_o, velocity)
    n = A.shape[0]
    poles = np.linalg.eigvals(A).astype(np.complex128)
    if np.any(poles.real >= 0):
        return SampleResult(0.0, 0.0, "unstable", f"{int(np.sum(poles.real >= 0))} closed-loop pole(s) with Re >= 0")

    P = len(pd)
    kp = np.array([acts[i].kp_N_per_m - acts[i].ks_N_per_m for i in pd])
    kd = np.array([acts[i].kd_Ns_per_m for i in pd])
    tau = np.array([acts[i].tau_D_s for i in pd])
    r_oi = phi_o * phi_a[j_in]
    r_oP = phi_o[None, :] * phi_a[pd]  # (P, nq)
    r_PP = phi_a[pd][:, None, :] * phi_a[pd][None, :, :]  # (P, P, nq)
    r_Pi = phi_a[pd] * phi_a[j_in][None, :]  # (P, nq)
    w2 = omega**2

    def G(w: FloatArray) -> npt.NDArray[np.complex128]:
        s = 1j * w
        den = 1.0 / (w2[None, :] - (w**2)[:, None] + s[:, None] * cm[None, :])  # (F, nq)
        h_oi = den @ r_oi
        if P == 1:  # one PD loop (the seed rig): scalar Sherman-Morrison
            k = kp[0] + kd[0] * s / (tau[0] * s + 1.0)
            g = h_oi - k * (den @ r_oP[0]) * (den @ r_Pi[0]) / (1.0 + k * (den @ r_PP[0, 0]))
        elif P:
            h_oP = den @ r_oP.T  # (F, P)
            h_PP = np.einsum("fq,abq->fab", den, r_PP)
            h_Pi = den @ r_Pi.T
            kk = kp[None, :] + kd[None, :] * s[:, None] / (tau[None, :] * s[:, None] + 1.0)  # (F, P)
            Mx = np.eye(P)[None] + h_PP * kk[:, None, :]  # I + H_PP K
            sol = np.linalg.solve(Mx, h_Pi[:, :, None])[:, :, 0]
            g = h_oi - np.einsum("fp,fp,fp->f", h_oP, kk, sol)
        else:
            g = h_oi
        return g * s if velocity else g

    w = _grid(poles, omega, cm, np.abs(r_oi), np.abs(phi_a).max(axis=0) * np.abs(phi_o))
    w = w[w > 0]
    re = np.concatenate([G(w[i:i + 4096]).real for i in range(0, w.size, 4096)])
    best = float(np.min(re))
    osc = poles[poles.imag > 0]
    scale = float(np.max(np.abs(G(np.abs(osc))))) if osc.size else float(np.max(np.abs(re)))
    if not best < -1e-14 * scale:  # the threshold of bmax.b_max
        return SampleResult(0.0, 0.0, "failed", f"Re G of {output}/{input} is never negative: no chatter limit")
    inner = np.flatnonzero((re[1:-1] <= re[:-2]) & (re[1:-1] <= re[2:])) + 1
    inner = inner[re[inner] <= 0.5 * best]
    found_w: list[float] = []
    found_v: list[float] = []
    for i in (int(j) for j in inner):
        a_, b_ = float(w[i - 1]), float(w[i + 1])
        res = scipy.optimize.minimize_scalar(lambda x: float(G(np.array([x]))[0].real), bounds=(a_, b_),
                                             method="bounded", options={"xatol": 1e-12 * b_, "maxiter": 200})
        x = float(res.x)
        v = float(res.fun)
        if re[i] < v:
            x, v = float(w[i]), float(re[i])
        found_w.append(x)
        found_v.append(v)
    if not found_w:  # minimum at an end of the grid
        k = int(np.argmin(re))
        found_w, found_v = [float(w[k])], [float(re[k])]
    k = int(np.argmin(found_v))
    w_c, min_re = found_w[k], found_v[k]
    # verify by a dense solve of the closed loop at the chatter frequency
    s_c = 1j * w_c
    g_ref = complex(c @ np.linalg.solve(s_c * np.eye(n) - A, b.astype(np.complex128)))
    if abs(g_ref.real - min_re) > VERIFY_RTOL * max(abs(g_ref), 1e-300):
        raise NotConvergedError(f"Re G at {w_c:.9g} rad/s: modal sums {min_re:.12g}, direct solve {g_ref.real:.12g}",
                                field="model")
    return SampleResult(-1.0 / (2.0 * g_ref.real), w_c, "ok")


# --------------------------------------------------------------------------- the study


@dataclass(frozen=True)
class RobustProblem:
    """A robust b_max study: rig, distributions, sample count, seed and sampling."""

    sampler: RigSampler
    distributions: tuple[Distribution, ...]
    samples: int
    seed: int
    sampling: str = "random"
    depth_limit: float | None = None

    def __post_init__(self) -> None:
        if len(self.distributions) != len(self.sampler.paths):
            raise InvalidParameterError("one distribution per parameter path", field="parameters")
        if not self.sampler.paths:
            raise InvalidParameterError("at least one uncertain parameter is needed", field="parameters")
        if self.samples < 2:
            raise InvalidParameterError("samples must be at least 2", field="samples")
        if self.sampling not in SAMPLING:
            raise InvalidParameterError(f"sampling must be one of {list(SAMPLING)}", field="sampling")
        if self.depth_limit is not None and not (math.isfinite(self.depth_limit) and self.depth_limit > 0):
            raise InvalidParameterError("depth_limit must be finite and > 0", field="depth_limit")

    def values(self, start: int, stop: int) -> FloatArray:
        """Parameter values of samples ``start..stop-1``, shape (stop - start, parameters)."""
        u = sample_uniforms(len(self.distributions), start, stop, self.seed, self.sampling, self.samples)
        return np.column_stack([d.ppf(u[:, j]) for j, d in enumerate(self.distributions)])

    def run_chunk(self, start: int, stop: int) -> list[SampleResult]:
        """Evaluate samples ``start..stop-1`` (a Dask task: pure, single BLAS thread)."""
        from app.engine.core.threads import blas_threads

        vals = self.values(start, stop)
        with blas_threads():
            return [self.sampler.evaluate(row) for row in vals]


def first_order_share(x: FloatArray, y: FloatArray, bins: int | None = None) -> float | None:
    """Var(E[y | x]) / Var(y) from equal-count bins of x (None when undefined)."""
    n = y.size
    vy = float(np.var(y))
    if n < 4 or vy == 0 or np.ptp(x) == 0:
        return None
    B = bins or max(2, int(round(math.sqrt(n) / 2)))
    order = np.argsort(x, kind="stable")
    groups = np.array_split(y[order], B)
    means = np.array([g.mean() for g in groups])
    sizes = np.array([g.size for g in groups])
    share = float(np.sum(sizes * (means - y.mean()) ** 2) / n / vy)
    return min(1.0, share)


def summarise(problem: RobustProblem, results: Sequence[SampleResult], nominal_b_max: float,
              unit: str) -> dict[str, Any]:
    """The robust b_max answer from all samples (in sample order)."""
    vals = problem.values(0, problem.samples)
    status = np.array([r.status for r in results])
    bm = np.array([r.b_max for r in results])
    use = (status == "ok") | (status == "unstable")
    if use.sum() < 2:
        reasons = sorted({r.reason for r in results if r.status not in ("ok", "unstable")})
        raise InvalidParameterError(f"fewer than two samples gave a b_max ({'; '.join(reasons[:3])})",
                                    field="parameters")
    y = bm[use]
    X = vals[use]
    pct = np.percentile(y, PERCENTILES)
    counts, edges = np.histogram(y, bins=max(10, min(50, int(math.sqrt(y.size)))))
    sens: dict[str, Any] = {}
    for j, p in enumerate(problem.sampler.paths):
        x = X[:, j]
        rho: float | None = None
        if np.ptp(x) > 0 and np.ptp(y) > 0:
            rho = float(scipy.stats.spearmanr(x, y).statistic)
            if not math.isfinite(rho):
                rho = None
        sens[p] = {"spearman": rho, "variance_share": first_order_share(x, y)}
    out: dict[str, Any] = {
        "b_max": {"percentiles": {str(q): float(v) for q, v in zip(PERCENTILES, pct, strict=True)},
                  "mean": float(np.mean(y)), "std": float(np.std(y, ddof=1)), "unit": unit},
        "nominal_b_max": float(nominal_b_max),
        "histogram": {"edges": edges.tolist(), "counts": counts.tolist()},
        "sensitivity": sens,
        "samples": problem.samples,
        "seed": problem.seed,
        "sampling": problem.sampling,
        "output": problem.sampler.output,
        "input": problem.sampler.input,
        "unstable_samples": int(np.sum(status == "unstable")),
        "failed_samples": int(np.sum(~use)),
        "failure_reasons": sorted({r.reason for r in results if r.status in ("invalid", "failed")})[:5],
    }
    if problem.depth_limit is not None:
        out["probability_below"] = float(np.mean(y < problem.depth_limit))
        out["depth_limit"] = problem.depth_limit
    return out


def samples_table(problem: RobustProblem, results: Sequence[SampleResult]) -> dict[str, Any]:
    """Every sample: index, parameter values, b_max, chatter frequency, status (for CSV)."""
    vals = problem.values(0, problem.samples)
    cols = ["sample", *problem.sampler.paths, "b_max", "chatter_frequency_rad_s", "status"]
    rows = [[i, *(float(v) for v in vals[i]), r.b_max, r.chatter_frequency_rad_s, r.status]
            for i, r in enumerate(results)]
    return {"columns": cols, "rows": rows}


def nominal_b_max(sampler: RigSampler) -> SampleResult:
    """b_max of the nominal rig by the fast path (the study's reference value)."""
    from app.engine.core.threads import blas_threads

    with blas_threads():
        return sampler.evaluate(sampler.nominal_values())


# --------------------------------------------------------------------------- sweeps

SWEEP_QUANTITIES = ("b_max", "tool_damping")


@dataclass(frozen=True)
class SweepProblem:
    """b_max or the tool-mode damping ratio over a grid of up to three rig parameters."""

    sampler: RigSampler
    axes: tuple[tuple[float, ...], ...]
    quantity: str = "b_max"

    def __post_init__(self) -> None:
        if not 1 <= len(self.axes) <= 3 or len(self.axes) != len(self.sampler.paths):
            raise InvalidParameterError("a sweep takes one to three parameters, each with its values", field="axes")
        for k, ax in enumerate(self.axes):
            if len(ax) < 1 or not all(math.isfinite(v) for v in ax):
                raise InvalidParameterError("axis values must be finite", field=f"axes[{k}].values")
        if self.quantity not in SWEEP_QUANTITIES:
            raise InvalidParameterError(f"quantity must be one of {list(SWEEP_QUANTITIES)}", field="quantity")

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(a) for a in self.axes)

    @property
    def size(self) -> int:
        return int(np.prod(self.shape))

    def point(self, flat: int) -> list[float]:
        idx = np.unravel_index(flat, self.shape)
        return [self.axes[k][int(i)] for k, i in enumerate(idx)]

    def run_chunk(self, start: int, stop: int) -> list[SampleResult]:
        from app.engine.core.threads import blas_threads

        out = []
        with blas_threads():
            for flat in range(start, stop):
                vals = self.point(flat)
                if self.quantity == "b_max":
                    out.append(self.sampler.evaluate(vals))
                    continue
                try:
                    desc = with_parameters(self.sampler.desc, dict(zip(self.sampler.paths, vals, strict=True)))
                    rig = build_rig(desc)
                except EngineError as exc:
                    out.append(SampleResult(0.0, 0.0, "invalid", str(exc)))
                    continue
                tool = rig.tool_mode
                if tool is None:
                    out.append(SampleResult(0.0, 0.0, "failed", "no mode meets the tool-bending criterion"))
                else:
                    out.append(SampleResult(tool.zeta, tool.omega_n_rad_s, "ok"))
        return out

    def summarise(self, results: Sequence[SampleResult], unit: str) -> dict[str, Any]:
        vals = np.array([r.b_max if r.status in ("ok", "unstable") else np.nan for r in results])
        grid = vals.reshape(self.shape)

        def nested(a: npt.NDArray[np.float64]) -> Any:
            if a.ndim == 0:
                return None if not np.isfinite(a) else float(a)
            return [nested(x) for x in a]

        return {
            "quantity": self.quantity,
            "unit": unit if self.quantity == "b_max" else "",
            "axes": [{"path": p, "values": list(ax)} for p, ax in zip(self.sampler.paths, self.axes, strict=True)],
            "values": nested(grid),
            "status": np.array([r.status for r in results]).reshape(self.shape).tolist(),
            "output": self.sampler.output,
            "input": self.sampler.input,
        }


__all__ = ["DISTRIBUTIONS", "Distribution", "PERCENTILES", "RigSampler", "RobustProblem", "SWEEP_QUANTITIES",
           "SampleResult", "SweepProblem", "channel_b_max", "first_order_share", "nominal_b_max",
           "sample_uniforms", "samples_table", "summarise"]
