"""What an LMI synthesis will cost, from its sizes alone, before anything is built.

The LMIs are posed in cvxpy and solved by an interior-point method (Clarabel). Two
sizes drive the cost:

* ``n_vars``: scalar decision variables. State feedback (X symmetric n x n, Y nu x n):
  n(n+1)/2 + nu n. Output feedback (X, Y symmetric, Ahat n x n, Bhat n x ny,
  Chat nu x n, Dhat nu x ny): n(n+1) + n^2 + n ny + nu n + nu ny.
* the LMI blocks, each of dimension n or 2n plus the channel sizes.

cvxpy's canonicalisation holds, per LMI, a coefficient tensor over all variables; its
memory grows like ``n_vars**1.5`` and each interior-point iteration factors the
``n_vars x n_vars`` Schur complement, so the time grows like ``n_vars**2`` (dense LAPACK,
single-threaded BLAS as the server runs). The coefficients below are the largest of
measured runs (chain models of 8-32 states, each method, state and output feedback,
peak RSS above the interpreter's; an h2 output-feedback design on 20 states used
about 360 MB and 14.5 s; bmax state feedback on 24 states 184 MB and 107 s, several
solves). They are deliberately on the safe side: the estimate decides whether a
request is refused *before* it can grow a server to gigabytes (h2 on 100 states: more
than 9 GB when it was stopped).
"""

from __future__ import annotations

from dataclasses import dataclass

from app.engine.synthesis.plant import GeneralizedPlant

#: MB per ``n_vars**1.5`` (cvxpy canonicalisation and the solver's KKT system).
MEMORY_MB_PER_VARS15 = 0.04
#: Fixed memory of a synthesis (MB): the verification and the report.
MEMORY_BASE_MB = 30.0
#: Seconds per ``n_vars**2`` for one optimum-and-certificate pair of solves.
SECONDS_PER_VARS2 = 1e-4
#: bmax with state feedback searches the margin with many solves.
SOLVES = {"hinf": 1.0, "h2": 1.0, "lqr": 0.5, "mixed": 3.0, "bmax": 20.0}


@dataclass(frozen=True)
class SynthesisCost:
    """The estimate: sizes and the resources they imply."""

    method: str
    n_states: int
    output_feedback: bool
    n_vars: int
    memory_mb: float
    seconds: float


def lmi_variables(n: int, nu: int, ny: int, output_feedback: bool, method: str = "hinf") -> int:
    """Scalar decision variables of the LMI problem (module docstring)."""
    if method == "lqr":
        return n * (n + 1) // 2
    if output_feedback:
        return n * (n + 1) + n * n + n * ny + nu * n + nu * ny
    return n * (n + 1) // 2 + nu * n


def estimate(plant: GeneralizedPlant, method: str) -> SynthesisCost:
    """Memory (MB) and time (s) of ``synthesize(plant, method)``, from the plant's sizes.

    Parameters
    ----------
    plant
        The generalised plant (only its dimensions and whether the state is measured are used).
    method
        ``"hinf"``, ``"h2"``, ``"lqr"``, ``"mixed"`` or ``"bmax"``.
    """
    return estimate_sizes(method, plant.n, plant.nu, plant.ny, plant.state_measured())


def estimate_sizes(method: str, n: int, nu: int, ny: int, state_measured: bool) -> SynthesisCost:
    """:func:`estimate` from the sizes alone (before the plant is built).

    Parameters
    ----------
    n, nu, ny
        States, control inputs and measurements.
    state_measured
        Whether the measurements give the state (state feedback); pass True when it is
        not known yet to get the lower of the two estimates.
    """
    output_feedback = method != "lqr" and not state_measured
    nv = lmi_variables(n, nu, ny, output_feedback, method)
    solves = SOLVES.get(method, 3.0)
    memory = MEMORY_BASE_MB + MEMORY_MB_PER_VARS15 * nv**1.5
    seconds = solves * SECONDS_PER_VARS2 * nv**2
    return SynthesisCost(method, n, output_feedback, nv, memory, seconds)
