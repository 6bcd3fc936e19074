"""Mode identity (issue 17): names by participation and energy share, carried by continuation.

Every continuation result is checked against an independent homotopy written here: plain
fixed-step eigenvalue tracking (a few thousand steps, nearest neighbour, each match
confirmed by its eigenvector), never against the engine's own earlier output.
"""

from __future__ import annotations

import numpy as np
import pytest

from app.engine.core import modes
from app.engine.core.statespace import StateSpace
from app.engine.core.threads import blas_threads
from app.engine.synthesis import from_model, synthesize
from app.engine.synthesis.design import cutting_metrics
from app.engine.synthesis.verify import Controller
from tests.engine.synthesis.synthesis_cases import published_model


@pytest.fixture(scope="module", autouse=True)
def _one_blas_thread():  # type: ignore[no-untyped-def]
    """Many small dense solves: one BLAS thread (the engine's loop policy) is far faster."""
    with blas_threads():
        yield


def track(A0: np.ndarray, A1: np.ndarray, starts: list[complex], t_end: float = 1.0, steps: int = 3000) -> list[complex]:
    """Eigenvalues of A0 + t A1 followed from ``starts`` (at t = 0) to ``t_end`` by fixed steps:
    at each step the nearest new eigenvalue, which must be a different one for every start and
    whose eigenvector must agree with the previous one (MAC > 0.5)."""
    lam, V = np.linalg.eig(A0)
    idx = [int(np.argmin(np.abs(lam - p))) for p in starts]
    cur, vec = lam[idx], V[:, idx]
    for t in np.linspace(0.0, t_end, steps + 1)[1:]:
        lam, V = np.linalg.eig(A0 + t * A1)
        js = [int(np.argmin(np.abs(lam - p))) for p in cur]
        assert len(set(js)) == len(js), f"two tracked modes meet at t = {t}"
        for k, j in enumerate(js):
            u, v = vec[:, k], V[:, j]
            mac = abs(np.vdot(u, v)) ** 2 / (np.vdot(u, u).real * np.vdot(v, v).real)
            assert mac > 0.5, f"eigenvector of mode {k} jumps at t = {t} (MAC {mac:.3g})"
        cur, vec = lam[js], V[:, js]
    return [complex(p) for p in cur]


def outputs_of(sys: StateSpace) -> dict[str, np.ndarray]:
    return {n: sys.C[i] for i, n in enumerate(sys.outputs)}


def upper(A: np.ndarray, near: float) -> complex:
    lam = np.linalg.eigvals(A)
    lam = lam[lam.imag > 0]
    return complex(lam[np.argmin(np.abs(np.abs(lam) - near))])


# --------------------------------------------------------------------------- naming


def test_eq_5_20_names_by_participation_with_the_numbers() -> None:
    sys = published_model("eq_5_20_identified")
    ms = modes.name_by_participation(sys.A, sys.B, outputs_of(sys))
    tool, pitch = ms.get("tool"), ms.get("pitching")
    assert tool is not None and pitch is not None
    assert tool.omega_n_rad_s == pytest.approx(542.34, abs=0.01)
    assert pitch.omega_n_rad_s == pytest.approx(201.46, abs=0.01)
    # the shares recomputed here: |C_i v_k| ||w_k^T B|| over the modes, per output
    lam, V = np.linalg.eig(sys.A)
    W = np.linalg.inv(V)
    share = {}
    for name, i in (("y_a", 0), ("y_t", 1)):
        P = {k: abs(V[i, k]) * np.linalg.norm(W[k] @ sys.B) for k in np.flatnonzero(lam.imag > 0)}
        share[name] = {round(abs(lam[k])): P[k] / sum(P.values()) for k in P}
    assert tool.participation["y_t"] == pytest.approx(share["y_t"][542], rel=1e-9)
    assert tool.participation["y_a"] == pytest.approx(share["y_a"][542], rel=1e-9)
    assert tool.confidence == pytest.approx(share["y_t"][542] / share["y_a"][542], rel=1e-9)
    assert pitch.confidence == pytest.approx(share["y_a"][201] / share["y_t"][201], rel=1e-9)
    assert tool.rule == pitch.rule == "participation" and tool.identity == "named"
    assert "ratio" in tool.reason


def test_equal_participation_is_ambiguous_not_guessed() -> None:
    sys = published_model("eq_5_20_identified")
    # y_t and y_a read the same displacement: no mode drives one more than the other
    ms = modes.name_by_participation(sys.A, sys.B, {"y_a": sys.C[0], "y_t": sys.C[0] * 1.0})
    assert ms.get("tool") is None and ms.get("pitching") is None
    assert all(m.name.startswith("mode_") for m in ms.modes)


def test_a_model_without_y_t_and_y_a_is_named_by_order() -> None:
    sys = published_model("eq_5_20_identified")
    ms = modes.name_by_participation(sys.A, sys.B, {"q": sys.C[0]})
    assert [m.name for m in ms.modes] == ["mode_1", "mode_2"]
    assert [round(m.omega_n_rad_s) for m in ms.modes] == [201, 542]


# --------------------------------------------------------------------------- closed loops


@pytest.fixture(scope="module")
def bmax_design():  # type: ignore[no-untyped-def]
    sys = published_model("eq_5_20_identified")
    return sys, synthesize(from_model(sys), "bmax")


def test_eq_5_20_bmax_design_names_the_continuations(bmax_design) -> None:  # type: ignore[no-untyped-def]
    sys, r = bmax_design
    assert r.verified
    K = np.asarray(r.K)
    A1 = sys.B[:, [0]] @ K @ sys.C  # u = K y, y = C x (C = I)
    tool0, pitch0 = upper(sys.A, 542.0), upper(sys.A, 201.0)
    tool1, pitch1 = track(sys.A, A1, [tool0, pitch0])
    m = r.metrics
    np.testing.assert_allclose(m["tool_mode_frequency_rad_s"], abs(tool1), rtol=1e-9)
    np.testing.assert_allclose(m["tool_mode_zeta"], -tool1.real / abs(tool1), rtol=1e-9)
    np.testing.assert_allclose(m["pitching_mode_frequency_rad_s"], abs(pitch1), rtol=1e-9)
    np.testing.assert_allclose(m["pitching_mode_zeta"], -pitch1.real / abs(pitch1), rtol=1e-9)
    # the design barely damps the tool mode (0.0106 -> 0.029) and moves pitching down to 178 rad/s
    assert abs(tool1) == pytest.approx(542.4, abs=0.1) and abs(pitch1) == pytest.approx(178.4, abs=0.1)
    assert m["tool_mode"]["identity"] == "named" and m["tool_mode"]["rule"] == "continuation"
    # the mode that sets b_max: nearest the chatter frequency, the tool mode here
    lim = m["limiting_mode"]
    assert lim["name"] == "tool"
    assert lim["distance_rad_s"] == pytest.approx(abs(abs(tool1) - m["chatter_frequency_rad_s"]), rel=1e-9)
    assert sorted(x["name"] for x in m["modes"]) == ["pitching", "tool"]


def two_mode_plant(rng: np.random.Generator) -> StateSpace:
    """A base mass (actuator, y_a) carrying a light tool mass (y_t) on a spring; u on the base,
    w (the cutting force) on the tool; states [y_a, y_t, dy_a, dy_t]."""
    m_a, m_t = rng.uniform(0.8, 1.5), rng.uniform(0.05, 0.2)
    k_a, k_t = rng.uniform(2e4, 5e4), rng.uniform(1e4, 3e4)
    M = np.diag([m_a, m_t])
    Kmat = np.array([[k_a + k_t, -k_t], [-k_t, k_t]])
    Cd = rng.uniform(1e-4, 5e-4) * Kmat + rng.uniform(0.5, 2.0) * M
    Mi = np.linalg.inv(M)
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [-Mi @ Kmat, -Mi @ Cd]])
    B = np.vstack([np.zeros((2, 2)), Mi @ np.eye(2)])
    names = ["y_a", "y_t", "dy_a", "dy_t"]
    return StateSpace.from_arrays(A, B, np.eye(4), inputs=["u", "w"], outputs=names, states=names)


def dominant_in_cutting_channel(A: np.ndarray, b: np.ndarray, c: np.ndarray) -> complex:
    """The upper pole with the largest |r_k| / |Re p_k| in c (sI - A)^-1 b: the old rule."""
    lam, V = np.linalg.eig(A)
    r = (c @ V) * np.linalg.solve(V, b)
    score = np.where(lam.imag > 0, np.abs(r) / np.abs(lam.real), -1.0)
    return complex(lam[int(np.argmax(score))])


@pytest.mark.parametrize("seed", range(5))
def test_names_follow_the_continuation_when_feedback_swaps_dominance(seed: int) -> None:
    rng = np.random.default_rng(1000 + seed)
    for _ in range(2000):
        sys = two_mode_plant(rng)
        ol = modes.name_by_participation(sys.A, sys.B, outputs_of(sys))
        if ol.get("tool") is None or ol.get("pitching") is None:
            continue
        tool0, pitch0 = ol.get("tool").pole, ol.get("pitching").pole  # type: ignore[union-attr]
        w_t = abs(tool0)
        # velocity feedback on both masses plus some stiffness: random, kept when it swaps dominance
        K = np.array([[rng.normal(0, 2e3), rng.normal(0, 2e3), rng.normal(0, 20.0), rng.normal(0, 8.0)]])
        Acl = sys.A + sys.B[:, [0]] @ K
        lam = np.linalg.eigvals(Acl)
        if np.any(lam.real >= 0) or np.sum(lam.imag > 0) != 2:
            continue
        b, c = sys.B[:, 1], sys.C[1]
        if abs(dominant_in_cutting_channel(sys.A, b, c) - tool0) > 1e-9 * w_t:
            continue  # the open-loop tool mode must dominate the cutting channel
        dom = dominant_in_cutting_channel(Acl, b, c)
        nearest_tool = min((q for q in lam if q.imag > 0), key=lambda q: abs(abs(q) - w_t))
        if abs(dom - nearest_tool) < 1e-9 * w_t:
            continue  # (a cheap pre-filter: the dominant pole is the one nearest the old tool frequency)
        tool1, pitch1 = track(sys.A, Acl - sys.A, [tool0, pitch0], steps=2000)
        if abs(dom - pitch1) > 1e-9 * w_t:
            continue  # and the feedback must hand dominance to the pitching mode's continuation
        break
    else:
        pytest.fail("no feedback swapping dominance was drawn")
    m = cutting_metrics(from_model(sys), Controller.static(K))
    np.testing.assert_allclose(m["tool_mode_frequency_rad_s"], abs(tool1), rtol=1e-9)
    np.testing.assert_allclose(m["pitching_mode_frequency_rad_s"], abs(pitch1), rtol=1e-9)
    np.testing.assert_allclose(m["tool_mode_zeta"], -tool1.real / abs(tool1), rtol=1e-9)


@pytest.mark.parametrize("seed", [2000])
def test_names_follow_the_continuation_when_feedback_swaps_the_frequency_order(seed: int) -> None:
    """Feedback (stiffness and velocity) that moves the tool mode past the pitching mode in
    frequency: naming by the nearest frequency would swap them; the names follow the
    continuation (checked by the independent tracker)."""
    rng = np.random.default_rng(seed)
    for _ in range(3000):
        sys = two_mode_plant(rng)
        ol = modes.name_by_participation(sys.A, sys.B, outputs_of(sys))
        if ol.get("tool") is None or ol.get("pitching") is None:
            continue
        K = np.array([[rng.normal(0, 3e4), rng.normal(0, 3e4), rng.normal(0, 20.0), rng.normal(0, 8.0)]])
        Acl = sys.A + sys.B[:, [0]] @ K
        lam = np.linalg.eigvals(Acl)
        if np.any(lam.real >= 0) or np.sum(lam.imag > 0) != 2:
            continue
        tool0, pitch0 = ol.get("tool").pole, ol.get("pitching").pole  # type: ignore[union-attr]
        # a cheap pre-filter (the frequency order of the closed-loop pair against the open
        # loop's can only change if the nearest-frequency match is not a permutation or the
        # continuation says so); the independent tracker decides
        cl = modes.closed_loop_modes(sys.A, Acl, ol).modes
        ct, cp = cl.get("tool"), cl.get("pitching")
        if ct is None or cp is None or (abs(tool0) > abs(pitch0)) == (ct.omega_n_rad_s > cp.omega_n_rad_s):
            continue
        tool1, pitch1 = track(sys.A, Acl - sys.A, [tool0, pitch0], steps=2000)
        if (abs(tool0) > abs(pitch0)) != (abs(tool1) > abs(pitch1)):
            break
    else:
        pytest.fail("no feedback swapping the frequency order was drawn")
    m = cutting_metrics(from_model(sys), Controller.static(K))
    np.testing.assert_allclose(m["tool_mode_frequency_rad_s"], abs(tool1), rtol=1e-9)
    np.testing.assert_allclose(m["pitching_mode_frequency_rad_s"], abs(pitch1), rtol=1e-9)
    # the nearest-frequency rule would have called the other mode tool
    upper_cl = [q for q in lam if q.imag > 0]
    nearest = min(upper_cl, key=lambda q: abs(abs(q) - abs(tool0)))
    assert abs(nearest - pitch1) < 1e-9 * abs(pitch1)


def test_a_controller_state_is_named_as_such() -> None:
    """A second-order controller with its own lightly damped pair (a notch-like filter at
    900 rad/s) driven by y_t: that pair is a controller mode, not a plant mode."""
    sys = published_model("eq_5_20_identified")
    p = from_model(sys)
    wk, zk = 900.0, 0.05
    Ak = np.array([[0.0, 1.0], [-wk**2, -2 * zk * wk]])
    Bk = np.array([[0.0, 0.0, 0.0, 0.0], [0.0, 1e3, 0.0, 0.0]])
    Ck = np.array([[0.0, 1e-2]])
    ctrl = Controller(Ak, Bk, Ck, np.zeros((1, 4)))
    m = cutting_metrics(p, ctrl)
    names = {x["name"]: x for x in m["modes"]}
    ctrl_modes = [x for x in m["modes"] if x["identity"] == "controller_state"]
    assert len(ctrl_modes) == 1 and ctrl_modes[0]["name"].startswith("controller_")
    assert ctrl_modes[0]["omega_n_rad_s"] == pytest.approx(900.0, rel=0.05)
    assert "tool" in names and "pitching" in names
    # the tool mode is the tracked one (the controller's states start uncoupled, t = 0)
    from app.engine.synthesis.verify import closed_loop

    Acl = closed_loop(p, ctrl).A
    A0 = np.zeros_like(Acl)
    A0[:4, :4], A0[4:, 4:] = sys.A, Ak
    tool1, = track(A0, Acl - A0, [upper(sys.A, 542.0)])
    np.testing.assert_allclose(m["tool_mode_frequency_rad_s"], abs(tool1), rtol=1e-9)


def test_an_unresolvable_crossing_is_reported_ambiguous() -> None:
    """Two modes meeting in a Jordan block (eigenvalues a +/- sqrt(t - 1/2)): which leaves as
    which is undecidable, and the continuation says so instead of guessing."""
    a = complex(-1.0, 10.0)

    def real_form(M: np.ndarray) -> np.ndarray:
        return np.kron(M.real, np.eye(2)) + np.kron(M.imag, np.array([[0.0, 1.0], [-1.0, 0.0]]))

    M0 = np.array([[a, 1.0], [-0.5, a]], dtype=complex)
    M1 = np.array([[0.0, 0.0], [1.0, 0.0]], dtype=complex)
    A0, A1 = real_form(M0), real_form(M1)
    lam, V = np.linalg.eig(A0)
    up = np.flatnonzero(lam.imag > 0)
    up = up[np.argsort(np.abs(lam[up]))]
    start = modes.ModeSet(tuple(
        modes.NamedMode(n, complex(lam[j]), "named", "frequency_order", None, "given", vector=V[:, j])
        for n, j in zip(("pitching", "tool"), up, strict=True)), (), 4)
    c = modes.continue_modes(A0, A1, start)
    assert c.unresolved and set(c.unresolved[0][1]) == {"pitching", "tool"}
    assert all(m.identity == "ambiguous" for m in c.modes.modes)
    assert c.modes.get("tool") is None and "could not tell" in c.modes.modes[0].reason


# --------------------------------------------------------------------------- rig: K_D, reduction


@pytest.fixture(scope="module")
def rig():  # type: ignore[no-untyped-def]
    from app.engine.structure.rig import build_rig, load_preset

    return build_rig(load_preset("seed-rig"))


def test_kd_sweep_names_agree_with_root_locus_labels(rig) -> None:  # type: ignore[no-untyped-def]
    """K_D from the base design up to 1000 N s/m, through the pitching pair's meeting with its
    conjugate on the real axis near 700 N s/m (the closest approach of any two branches)."""
    from app.engine.stability.analysis import rig_mode_names
    from app.engine.stability.rootlocus import affine_root_locus, label_branches

    A0, A1 = rig.kd_affine()
    base = float(rig.kd_base_Ns_per_m)
    names = rig_mode_names(rig)
    assert names.get("tool").omega_n_rad_s == pytest.approx(546.0, abs=0.5)  # type: ignore[union-attr]
    assert names.get("pitching").omega_n_rad_s == pytest.approx(204.0, abs=0.5)  # type: ignore[union-attr]
    assert names.get("tool").rule == "energy_share"  # type: ignore[union-attr]
    gains = np.unique(np.concatenate([np.linspace(5.0, 1000.0, 30), [base]]))
    locus = affine_root_locus(A0, A1, gains, gain_name="kd_Ns_per_m", radius_rad_s=3000.0, check_gains=2)
    locus = label_branches(locus, base, {"tool_bending": names.get("tool").pole,  # type: ignore[union-attr]
                                         "pitching": names.get("pitching").pole})  # type: ignore[union-attr]
    for k_end in (1000.0, 5.0):
        c = modes.continue_modes(A0 + base * A1, np.sign(k_end - base) * A1, names, abs(k_end - base),
                                 what="K_D", radius_rad_s=3000.0)
        i = int(np.argmin(np.abs(locus.gains - k_end)))
        tool = c.modes.get("tool")
        assert tool is not None and tool.identity == "named"
        np.testing.assert_allclose(tool.pole, locus.branch("tool_bending")[i], rtol=1e-7)
        pitch = c.modes.get("pitching")
        assert pitch is not None
        on_branch = [locus.branch("pitching")[i], locus.branch("pitching_conjugate")[i]]
        assert min(abs(pitch.pole - q) for q in on_branch) <= 1e-7 * abs(pitch.pole)
        if k_end == 1000.0:  # past the real axis: overdamped, said so
            assert pitch.identity == "ambiguous" and "overdamped" in pitch.reason
        else:
            assert pitch.identity == "named"
    # and the root locus answer carries the same names on its branches
    from app.engine.stability.analysis import rig_root_locus_analysis

    out = rig_root_locus_analysis(rig, 5.0, 1000.0, points=30, radius_rad_s=3000.0)
    for br in out["branches"]:
        if br["label"] in ("tool_bending", "tool_bending_conjugate"):
            assert br["mode"] == "tool"
        if br["label"] in ("pitching", "pitching_conjugate"):
            assert br["mode"] == "pitching"


def test_reduction_keeps_names(rig) -> None:  # type: ignore[no-untyped-def]
    from app.engine.stability.analysis import rig_mode_names
    from app.engine.structure.modal import reduce

    full = rig_mode_names(rig)
    red = reduce(rig.model, 700.0, states_as_outputs=["y_a", "y_t", "dy_a", "dy_t"]).model
    for named in (modes.carry_names(full, red.A, red.C),
                  modes.match_to_parent(full, red.A, red.C, red.outputs),
                  modes.name_by_participation(red.A, red.B, outputs_of(red))):
        for name in ("tool", "pitching"):
            m = named.get(name)
            assert m is not None and m.identity == "named", (name, [x.reason for x in named.modes])
            np.testing.assert_allclose(m.pole, full.get(name).pole, rtol=1e-6)  # type: ignore[union-attr]


# --------------------------------------------------------------------------- identification, augmentation


def test_an_identified_model_of_eq_5_20_names_its_modes_like_eq_5_20() -> None:
    from app.engine.core.fdata import FrequencyData
    from app.engine.core.frequency import frequency_response
    from app.engine.identification.identify import identify

    d = published_model("eq_5_20_identified")
    truth = StateSpace.from_arrays(d.A, d.B, d.C[:2], inputs=["u", "w"], outputs=["y_a", "y_t"])
    w = np.logspace(np.log10(50.0), np.log10(1500.0), 400)
    G = frequency_response(truth, w).reshape(4, w.size)
    rng = np.random.default_rng(17)
    sigma = 0.01 * np.abs(G)
    meas = G + sigma * (rng.standard_normal(G.shape) + 1j * rng.standard_normal(G.shape)) / np.sqrt(2.0)
    chans = tuple((o, i) for o in truth.outputs for i in truth.inputs)
    ident = identify(FrequencyData(w, chans, meas), 4, velocity_outputs=True, state_form="measured_outputs").model
    parent = modes.name_by_participation(d.A, d.B, outputs_of(d))
    for named in (modes.name_by_participation(ident.A, ident.B, outputs_of(ident)),
                  modes.match_to_parent(parent, ident.A, ident.C, ident.outputs)):
        for name, w0 in (("tool", 542.34), ("pitching", 201.46)):
            m = named.get(name)
            assert m is not None and m.identity == "named"
            assert m.omega_n_rad_s == pytest.approx(w0, rel=0.01)


def test_a_diagnosed_mode_shift_names_the_mode_and_the_augmented_model_keeps_it() -> None:
    from app.engine.diagnose import diagnose
    from tests.engine.diagnose.diagnose_cases import eq520, measurement, shifted_mode_response

    model = eq520()
    G_true = shifted_mode_response(model, 1, 530.0, 0.015)
    rep = diagnose(model, [measurement(G_true, 7, True)], effects=["mode_shift"])
    d = rep.to_dict()
    (e,) = [x for x in d["effects"] if x["kind"] == "mode_shift"]
    assert e["parameters"]["mode_index"] == 1 and e["parameters"]["mode"] == "tool"
    assert "(tool)" in e["evidence"]
    aug = rep.augmented.model
    parent = modes.name_by_participation(model.A, model.B, outputs_of(model))
    named = modes.match_to_parent(parent, aug.A, aug.C, aug.outputs)
    tool = named.get("tool")
    assert tool is not None and tool.omega_n_rad_s == pytest.approx(530.0, rel=0.003)
    assert named.get("pitching").pole == pytest.approx(parent.get("pitching").pole, rel=1e-6)  # type: ignore[union-attr]


def test_approval_damping_uses_the_names() -> None:
    from app.engine.approval.modes import find_mode

    sys = published_model("eq_5_20_identified")
    assert find_mode(sys, "pitching").omega_n_rad_s == pytest.approx(201.46, abs=0.01)
    t = find_mode(sys, "tool")
    assert t.omega_n_rad_s == pytest.approx(542.34, abs=0.01) and "participation" in t.rule
    same = StateSpace.from_arrays(sys.A, sys.B, np.vstack([sys.C[0], sys.C[0]]), inputs=sys.inputs,
                                  outputs=["y_a", "y_t"])
    from app.engine.core.errors import InvalidParameterError

    with pytest.raises(InvalidParameterError, match="not decided") as err:
        find_mode(same, "tool")
    assert err.value.field == "mode"
