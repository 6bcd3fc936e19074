"""What an analysis will cost, from its sizes alone, before anything is computed.

Each estimator takes the sizes that drive an analysis (states ``n``, frequencies ``F``,
channels, gains, order, evaluations) and returns a :class:`Cost`: memory (MB, the peak of
the analysis's own allocations) and wall time (s, one BLAS thread as the server runs). The
service compares them with its budgets before loading arrays (413 naming the field).

The forms follow the algorithms: a dense eigen- or Schur decomposition is ``n**3``; a
frequency response on the modal or Schur form is ``n F`` per channel; a root locus is one
eigenproblem per gain; a calibration builds the rig once per evaluation; an identification
solves, per order tried, least-squares problems of ``F * channels`` rows and about
``order * (channels + 1)`` columns for a few tens of iterations. The constants are the
largest measured / estimated ratios of ``python -m benchmarks.costs`` (this module's sizes:
models of 40-300 states, 1,000-10,000 frequencies; the seed rig at 1x-3x its elements,
186-550 states; identification of 4 channels at 400-8,000 points, orders 6-12 and auto up
to 12; diagnosis of 6 and 20 states) on a shared 2-core machine at load 4-6, rounded up,
times :data:`SAFETY`. They are deliberately on the safe side: a refusal must come before a
request can hold a server for minutes or grow it by gigabytes, and the default budgets
(2048 MB, 120 s) leave every analysis of the README's tour (the 186-state seed rig, the
published models) far below them.
"""

from __future__ import annotations

from dataclasses import dataclass

#: Factor over the largest measured ratio (machines differ; load varies).
SAFETY = 2.0
#: MB of a complex128 (or two float64) value.
_C16_MB = 16.0 / 2**20
#: Memory every analysis needs besides its arrays (MB): result lists, Python objects.
BASE_MB = 5.0

#: s per n**3 of one dense nonsymmetric eigenproblem (LAPACK geev, one thread).
EIG_S_PER_N3 = 2.5e-9
#: s per n**3 of a rig build (FE assembly, generalised eigenproblem, mode classification):
#: 0.086 s at 186 states, 0.29 s at 370.
BUILD_S_PER_N3 = 8e-9
#: s per state x frequency x channel of a frequency response on the decomposed model:
#: 0.057 s for 120 states x 1,000 frequencies x 4 channels, 0.27 s at 10,000.
FRF_S_PER_POINT = 4e-8
#: s per n**3 of a balanced reduction (the costlier method), besides 0.1 s fixed: 0.08-0.15 s at
#: 40 states, 0.25-0.51 s at 120.
REDUCE_S_PER_N3 = 1.5e-7
#: s per n**2 of b_max of one channel (the modal min Re G search and its refinement scan a
#: grid that grows with the modes): 0.60 s at 40 states, 6.4 s at 120.
STABILITY_S_PER_N2 = 5e-4
#: MB of b_max and the lobes besides a per-state term: the peak depends on the spread of the
#: modes (the lobes' speed ranges) more than on n: 36-225 MB measured for 20-120 states
#: (lightly damped modes between 50 and 5,000 rad/s, default and 40-80 lobes).
STABILITY_MB_FIXED = 300.0
#: MB per state of b_max (its frequency grid).
STABILITY_MB_PER_N = 0.65
#: s per gain per n**3 of a root locus (eigenvalues, branch matching): model loci 2.2 ms per
#: gain at 40 states, 6.8 ms at 120; the K_D locus of the seed rig (186 states) 33 ms.
LOCUS_S_PER_N3 = 5e-9
#: s per gain of a root locus besides the eigenproblem (branch bookkeeping, mode names).
LOCUS_S_PER_POINT = 2e-3
#: s per K_D point per n**3 of the PD optimum (closed-loop eig and b_max of each point):
#: 3.3 s for 21 points of the seed rig (186 states), 17 s at 370 states.
PD_S_PER_N3 = 2.5e-8
#: s per evaluation per n**3 of a modal calibration (eigenvalues of the rebuilt rig):
#: 30 evaluations 0.48 s at 186 states, 1.4 s at 370.
CALIBRATE_S_PER_N3 = 2.5e-9
#: s per (F * channels) * (order * (channels + 1))**2 of one identification at one order:
#: order 12 from 2,000 frequencies x 4 channels 10.7 s; order 6 from 400, 0.35 s.
IDENTIFY_S_PER_UNIT = 5e-7
#: Fits of an ``order="auto"`` search, in units of one fit at its ``max_order``.
AUTO_FITS = 3.0
#: A diagnosis: s per frequency x channel, per state x frequency x channel, per n**3, and
#: fixed: 0.31 s for 20 states x 400 frequencies x 4 channels, 0.92 s at 2,000, 0.47 s for
#: 60 states at 400.
DIAGNOSE_S_PER_POINT = 1e-4
DIAGNOSE_S_PER_STATE_POINT = 3e-6
DIAGNOSE_S_PER_N3 = 1e-6
DIAGNOSE_S_FIXED = 0.2
#: MB per frequency x channel of a diagnosis (residuals, candidate fits): 8.8 MB at 1,600, 44 MB at 8,000.
DIAGNOSE_MB_PER_POINT = 5.5e-3


@dataclass(frozen=True)
class Cost:
    """The estimate of one analysis: what it is (in words), memory (MB) and time (s)."""

    what: str
    memory_mb: float
    seconds: float


def _cost(what: str, memory_mb: float, seconds: float) -> Cost:
    return Cost(what, SAFETY * (BASE_MB + memory_mb), SAFETY * seconds)


def frequency_response(n: int, points: int, outputs: int, inputs: int) -> Cost:
    """G(j omega) of an ``n``-state model at ``points`` frequencies for ``outputs x inputs`` channels.

    Memory: the decomposition (a few ``n x n`` complex), the ``n x points`` resolvent per
    input, and per channel the response with its real, imaginary, magnitude and phase as
    Python floats (32 bytes each) in the answer.
    """
    k = outputs * inputs
    memory = _C16_MB * (8 * n * n + n * points * inputs) + 4 * 32 * points * k / 2**20
    seconds = 0.01 + EIG_S_PER_N3 * n**3 + FRF_S_PER_POINT * n * points * (outputs + inputs) + 2e-6 * points * k
    return _cost(f"the frequency response of {n} states at {points} frequencies ({k} channels)", memory, seconds)


def stability(n: int, envelope_points: int = 500, lobes: int = 0) -> Cost:
    """b_max of one channel of an ``n``-state model and its lobe diagram (``lobes`` lobes)."""
    memory = (STABILITY_MB_FIXED + STABILITY_MB_PER_N * n + _C16_MB * 12 * n * n
              + 32 * (lobes + 1) * envelope_points * 4 / 2**20)
    seconds = 0.05 + STABILITY_S_PER_N2 * n**2 + EIG_S_PER_N3 * n**3 + 1e-5 * (lobes + 1) * envelope_points
    return _cost(f"b_max and the lobes of {n} states", memory, seconds)


def root_locus(n: int, points: int) -> Cost:
    """A root locus of an ``n``-state loop at ``points`` gains."""
    memory = _C16_MB * (10 * n * n + 4 * points * n)
    seconds = points * (LOCUS_S_PER_N3 * n**3 + LOCUS_S_PER_POINT)
    return _cost(f"a root locus of {n} states at {points} gains", memory, seconds)


def reduce(n: int) -> Cost:
    """A modal or balanced reduction of an ``n``-state model."""
    return _cost(f"the reduction of {n} states", _C16_MB * 12 * n * n, 0.1 + REDUCE_S_PER_N3 * n**3)


def rig_build(n: int) -> Cost:
    """Building the closed-loop FE model of a rig of ``n`` states (eq. 5.9) with its modes."""
    return _cost(f"the build of a {n}-state rig", _C16_MB * 24 * n * n, BUILD_S_PER_N3 * n**3)


def rig_root_locus(n: int, points: int) -> Cost:
    """The K_D root locus of an ``n``-state rig at ``points`` gains (the build included)."""
    b, r = rig_build(n), root_locus(n, points)
    return Cost(f"the K_D root locus of a {n}-state rig at {points} gains", max(b.memory_mb, r.memory_mb),
                b.seconds + r.seconds)


def pd_optimum(n: int, points: int) -> Cost:
    """The PD optimum of an ``n``-state rig over ``points`` K_D values (the build included)."""
    b = rig_build(n)
    memory = _C16_MB * (16 * n * n + 4 * points * n)
    return Cost(f"the PD optimum of a {n}-state rig over {points} K_D values",
                max(b.memory_mb, SAFETY * (BASE_MB + memory)), b.seconds + SAFETY * PD_S_PER_N3 * points * n**3)


def kd_sweep(n: int, points: int) -> Cost:
    """The design sweep of an ``n``-state rig over ``points`` K_D values (as the PD optimum's)."""
    c = pd_optimum(n, points)
    return Cost(f"the K_D sweep of a {n}-state rig over {points} values", c.memory_mb, c.seconds)


def calibrate(n: int, evaluations: int, points: int = 0, channels: int = 0) -> Cost:
    """A calibration of an ``n``-state rig: at most ``evaluations`` builds (the Jacobian's included).

    ``points`` and ``channels`` > 0: an FRF calibration (each evaluation also evaluates the
    rig's response at the measurement's frequencies).
    """
    b = rig_build(n)
    per = SAFETY * (CALIBRATE_S_PER_N3 * n**3 + 5e-3)
    memory = b.memory_mb
    if points:
        frf = frequency_response(n, points, channels, 1)
        per += frf.seconds
        memory += frf.memory_mb
    what = f"a calibration of a {n}-state rig with up to {evaluations} evaluations"
    return Cost(what, memory, b.seconds + per * (evaluations + 1))


def identify(order: int, points: int, channels: int, auto: bool = False) -> Cost:
    """An identification of ``order`` states from ``points`` frequencies of ``channels`` channels.

    ``auto``: the criterion search up to ``order``, estimated as :data:`AUTO_FITS` fits at
    that order (measured 1.3-2.7x one fit: the search stops four orders past the noise
    floor). A search that does run to a high ``max_order`` costs more and is stopped by the
    time limit instead.
    """
    cols = order * (channels + 1)
    rows = points * channels
    memory = 16 * rows * cols * 3 / 2**20
    seconds = (AUTO_FITS if auto else 1.0) * (0.05 + IDENTIFY_S_PER_UNIT * rows * cols**2)
    kind = f"orders up to {order}" if auto else f"order {order}"
    return _cost(f"the identification ({kind}) from {points} frequencies x {channels} channels", memory, seconds)


def diagnose(n: int, points: int, channels: int) -> Cost:
    """A diagnosis of an ``n``-state model against ``points`` frequencies of ``channels`` channels."""
    k = points * channels
    memory = DIAGNOSE_MB_PER_POINT * k + _C16_MB * 24 * n * n
    seconds = (DIAGNOSE_S_FIXED + DIAGNOSE_S_PER_POINT * k + DIAGNOSE_S_PER_STATE_POINT * n * k
               + DIAGNOSE_S_PER_N3 * n**3)
    return _cost(f"the diagnosis of {n} states against {points} frequencies x {channels} channels", memory, seconds)
