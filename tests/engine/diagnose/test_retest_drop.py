"""The re-test after a joint refit drops an accepted effect that is no longer significant (issue 13).

Two cases, both from generated data whose truth the algorithm does not see:

* the mechanism, on eq. 5.20 (milliseconds): the measurement has an actuator lag on u (800 rad/s)
  and nothing else. A greedy search that had accepted an input gain on u first (the lag's drop in
  magnitude above 800 rad/s looks like a gain below 1 to a fit that ignores the phase, and a gain is the
  simpler explanation in the tie-break order) then accepts the lag; refitted together, the gain goes
  back to 1 and costs nothing to remove: the re-test drops it and reports it in ``dropped`` and
  ``rejected``. The first acceptance is forced here (the search itself ranks the lag first on these
  data), so the test exercises exactly the path a greedy mistake takes;
* the natural case, on the seed rig (in test_joint_refinement.py, which has the measurement: aluminium
  +4 %, K_D -10 %, a 0.3 ms delay): the first round, without a delay in the model yet, forms the group
  of rig parameters with a third one that soaks up part of the delay's phase; once the delay is accepted
  and everything refitted, that third parameter is no longer significant and is dropped.
"""

from __future__ import annotations

import numpy as np

from app.engine.diagnose.base import Parts, fit_effects, parts_of
from app.engine.diagnose.dynamics import propose_gain, propose_lag
from app.engine.diagnose.residual import build_shared, chi_square
from app.engine.diagnose.search import Step, _joint_fit, retest
from tests.engine.diagnose.diagnose_cases import channel_matrix, eq520, measurement

W = np.geomspace(20.0, 3000.0, 300)


def test_a_greedy_gain_is_dropped_once_the_lag_explains_the_data() -> None:
    G = channel_matrix(eq520(), W)
    G[[0, 2]] /= 1.0 + 1j * W / 800.0  # actuator lag on u (the channels driven by u)
    sh = build_shared(eq520(), [measurement(G, 5, omega=W)])
    chi0 = chi_square(sh.Gm - sh.G0, sh.sigma)
    # round 1 (forced): the input gain on u, fitted alone, absorbs part of the lag's magnitude drop
    gain = fit_effects([propose_gain(sh, Parts.identity(sh.n), "input_gain", {"input": "u"})], [], sh).effects[0]
    assert gain.theta[0] < 0.97  # it does soak up something
    chi1 = chi_square(sh.Gm - parts_of([gain], sh).response(sh.G0), sh.sigma)
    assert chi1 < chi0 - 100.0
    # round 2: the lag on top, then the joint refit of both
    lag = fit_effects([propose_lag(sh, parts_of([gain], sh), "actuator_lag", {"input": "u"})], [gain], sh).effects[0]
    accepted, jf, _ = _joint_fit([gain, lag], sh)
    assert abs(accepted[0].theta[0] - 1.0) < 0.02  # refitted together the gain lets go
    steps = [Step(gain, chi0, chi1, 1, 0.0, 1.0), Step(lag, chi1, jf.chi_square, 1, 0.0, 1.0)]
    rejected: list[dict] = []
    dropped: list[dict] = []
    kept, chi = retest(accepted, steps, sh, jf.chi_square, float(np.log(2 * sh.n)), {}, rejected, 1, dropped)
    assert [e.kind for e in kept] == ["actuator_lag"] and len(steps) == 1
    np.testing.assert_allclose(np.exp(kept[0].theta[0]), 800.0, rtol=0.02)
    assert [r["kind"] for r in dropped] == ["input_gain"]
    assert dropped[0] in rejected and dropped[0]["reason"].startswith("dropped after the joint refit")
    assert dropped[0]["p_value"] >= 0.01
    # the lag alone explains the data as well as both did
    assert chi <= jf.chi_square + 3.0



def test_the_search_itself_finds_the_lag_alone() -> None:
    """The same data through the whole search: the lag, nothing else (no gain left behind)."""
    from app.engine.diagnose import diagnose

    G = channel_matrix(eq520(), W)
    G[[0, 2]] /= 1.0 + 1j * W / 800.0
    d = diagnose(eq520(), [measurement(G, 5, omega=W)], effects=["input_gain", "actuator_lag"]).to_dict()
    assert [e["kind"] for e in d["effects"]] == ["actuator_lag"], [e["evidence"] for e in d["effects"]]
