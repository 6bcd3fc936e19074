"""Mode naming, continuation and matching on small mechanical models with closed-form modes (mutation tests).

The models are chains of masses and springs with proportional damping C = a M + b K, so their
modes are those of the undamped problem K phi = omega^2 M phi (solved here with
scipy.linalg.eigh, M-orthonormal phi), with damping ratio zeta_k = (a / omega_k + b omega_k) / 2
and poles -zeta omega +- j omega sqrt(1 - zeta^2). A displacement-over-force residue of mode k
is (S phi_k)(phi_k^T F) / (2 j omega_dk), so the participation shares of the module's rule are
recomputed here from phi alone.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
import scipy.linalg

from app.engine.core import modes
from app.engine.core.errors import InvalidParameterError


def chain(masses: list[float], springs: list[float], a: float, b: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(M, K, Cd) of ground -k0- m0 -k1- m1 -k2- m2 ... (springs[0] to ground)."""
    n = len(masses)
    M = np.diag(masses)
    K = np.zeros((n, n))
    for i, k in enumerate(springs):
        K[i, i] += k
        if i > 0:
            K[i - 1, i - 1] += k
            K[i - 1, i] -= k
            K[i, i - 1] -= k
    return M, K, a * M + b * K


def state_matrices(M: np.ndarray, K: np.ndarray, Cd: np.ndarray, forces: list[int], outputs: list[int]
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n = M.shape[0]
    Mi = np.linalg.inv(M)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-Mi @ K, -Mi @ Cd]])
    F = np.zeros((n, len(forces)))
    for j, i in enumerate(forces):
        F[i, j] = 1.0
    B = np.vstack([np.zeros((n, len(forces))), Mi @ F])
    S = np.zeros((len(outputs), 2 * n))
    for r, i in enumerate(outputs):
        S[r, i] = 1.0
    return A, B, S


def closed_form(M: np.ndarray, K: np.ndarray, a: float, b: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(omega, zeta, phi) by the undamped generalised eigenproblem."""
    w2, phi = scipy.linalg.eigh(K, M)
    w = np.sqrt(w2)
    return w, (a / w + b * w) / 2, phi


def upper_pole(w: float, z: float) -> complex:
    return complex(-z * w, w * math.sqrt(1 - z * z))


def shares(phi: np.ndarray, w: np.ndarray, z: np.ndarray, out: int, forces: list[int]) -> np.ndarray:
    P = np.abs(phi[out, :]) * np.linalg.norm(phi[forces, :], axis=0) / (w * np.sqrt(1 - z * z))
    return P / P.sum()


# 3 masses: base (y_a at q0), a middle mass, the tool (y_t at q2)
MASSES, SPRINGS, DA, DB = [2.0, 1.0, 0.5], [4000.0, 1500.0, 900.0], 0.5, 2e-4
M3, K3, C3 = chain(MASSES, SPRINGS, DA, DB)
A3, B3, S3 = state_matrices(M3, K3, C3, [0, 2], [0, 2])
W3, Z3, PHI3 = closed_form(M3, K3, DA, DB)
OUT3 = {"y_a": S3[0], "y_t": S3[1]}


def test_poles_and_participation_shares_match_the_closed_form() -> None:
    ms = modes.name_by_participation(A3, B3, OUT3)
    assert ms.n_states == 6 and ms.output_names == ("y_a", "y_t") and len(ms.modes) == 3
    for m, w, z in zip(ms.modes, W3, Z3, strict=True):
        assert m.pole == pytest.approx(upper_pole(w, z), rel=1e-10)
        assert m.omega_n_rad_s == pytest.approx(w, rel=1e-10) and m.zeta == pytest.approx(z, rel=1e-8)
    s_t, s_a = shares(PHI3, W3, Z3, 2, [0, 2]), shares(PHI3, W3, Z3, 0, [0, 2])
    for k, m in enumerate(ms.modes):
        assert m.participation["y_t"] == pytest.approx(s_t[k], rel=1e-9)
        assert m.participation["y_a"] == pytest.approx(s_a[k], rel=1e-9)
        np.testing.assert_allclose(np.abs(m.outputs), np.abs(S3 @ m.vector), rtol=1e-12)
        assert np.linalg.norm(m.vector) == pytest.approx(1.0, rel=1e-12)
    # the rule: among significant modes, tool = largest y_t share where it beats y_a, pitching likewise
    sig = (s_t >= 0.05) | (s_a >= 0.05)
    tool_c = [k for k in range(3) if sig[k] and s_t[k] > s_a[k]]
    pit_c = [k for k in range(3) if sig[k] and s_a[k] > s_t[k]]
    kt = max(tool_c, key=lambda k: s_t[k])
    kp = max(pit_c, key=lambda k: s_a[k])

    def margin(k: int, mine: np.ndarray, other: np.ndarray, cands: list[int]) -> float:
        rest = sorted((mine[c] for c in cands if c != k), reverse=True)
        return min(mine[k] / other[k], mine[k] / rest[0] if rest else math.inf)

    mt, mp = ms.modes[kt], ms.modes[kp]
    assert mt.confidence == pytest.approx(margin(kt, s_t, s_a, tool_c), rel=1e-9)
    assert mp.confidence == pytest.approx(margin(kp, s_a, s_t, pit_c), rel=1e-9)
    for m, name in ((mt, "tool"), (mp, "pitching")):
        if m.confidence >= modes.AMBIGUOUS_MARGIN:
            assert m.name == name and m.identity == "named" and m.rule == "participation"
            assert m.reason.startswith(f"{name}: ")
        else:
            assert m.identity == "ambiguous" and m.name.startswith("mode_")
    others = [m for k, m in enumerate(ms.modes) if k not in (kt, kp)]
    for m in others:
        assert m.rule == "frequency_order" and m.identity == "named" and m.confidence is None
    assert ms.get("tool") is mt or mt.identity == "ambiguous"


def two_dof(k2: float = 1000.0, m2: float = 0.2, a: float = 0.2, b: float = 1e-4):  # noqa: ANN201
    M, K, Cd = chain([1.0, m2], [10000.0, k2], a, b)
    A, B, S = state_matrices(M, K, Cd, [0], [0, 1])
    return A, B, S, closed_form(M, K, a, b)


def test_a_two_dof_chain_names_tool_and_pitching_with_the_ratio_margin() -> None:
    A, B, S, (w, z, phi) = two_dof()
    ms = modes.name_by_participation(A, B, {"y_a": S[0], "y_t": S[1]})
    s_t, s_a = shares(phi, w, z, 1, [0]), shares(phi, w, z, 0, [0])
    kt = int(np.argmax(s_t - s_a))
    kp = 1 - kt
    tool, pit = ms.get("tool"), ms.get("pitching")
    assert tool is ms.modes[kt] and pit is ms.modes[kp]
    assert tool.confidence == pytest.approx(s_t[kt] / s_a[kt], rel=1e-9)
    assert pit.confidence == pytest.approx(s_a[kp] / s_t[kp], rel=1e-9)
    assert tool.participation == {"y_t": pytest.approx(s_t[kt], rel=1e-9), "y_a": pytest.approx(s_a[kt], rel=1e-9)}
    assert tool.certain and pit.certain
    # custom output names for the rule
    ms2 = modes.name_by_participation(A, B, {"base": S[0], "tip": S[1]}, tool_output="tip", base_output="base")
    assert ms2.get("tool").pole == tool.pole and ms2.get("tool").participation["tip"] == pytest.approx(s_t[kt])


def test_equal_shares_are_ambiguous() -> None:
    # two identical uncoupled oscillators seen equally at both outputs: no mode is more y_t than y_a
    A = np.zeros((4, 4))
    A[0, 2] = A[1, 3] = 1.0
    A[2, 0], A[3, 1], A[2, 2], A[3, 3] = -100.0, -400.0, -0.2, -0.4
    B = np.array([[0.0], [0.0], [1.0], [1.0]])
    c1 = np.array([1.0, 1.0, 0.0, 0.0])
    c2 = np.array([1.0, 1.0 + 1e-3, 0.0, 0.0])  # y_t a little more on the second mode
    ms = modes.name_by_participation(A, B, {"y_a": c1, "y_t": c2})
    amb = [m for m in ms.modes if m.identity == "ambiguous"]
    assert len(amb) == 2 and all(m.name.startswith("mode_") for m in amb)
    assert all(m.rule == "participation" and m.confidence < modes.AMBIGUOUS_MARGIN for m in amb)
    assert all("could be" in m.reason for m in amb)
    assert ms.get("tool") is None and ms.get("pitching") is None


def test_a_mode_below_the_significant_share_is_not_a_candidate() -> None:
    # three uncoupled oscillators: the third is nearly invisible at both outputs
    n = 3
    w = np.array([10.0, 20.0, 30.0])
    A = np.zeros((2 * n, 2 * n))
    A[:n, n:] = np.eye(n)
    A[n:, :n] = -np.diag(w**2)
    A[n:, n:] = -np.diag(0.02 * w)
    B = np.vstack([np.zeros((n, 1)), np.ones((n, 1))])
    ya = np.concatenate([[1.0, 0.1, 1e-3], np.zeros(n)])
    yt = np.concatenate([[0.1, 1.0, 1e-3], np.zeros(n)])
    ms = modes.name_by_participation(A, B, {"y_a": ya, "y_t": yt})
    assert [m.name for m in ms.modes] == ["pitching", "tool", "mode_3"]
    third = ms.modes[2]
    assert third.rule == "frequency_order" and set(third.participation) == {"y_t", "y_a"}
    assert third.participation["y_t"] < 0.05
    # the tool's runner-up: none (the third is not significant), so the margin is the ratio
    assert ms.get("tool").confidence == pytest.approx(ms.get("tool").participation["y_t"]
                                                      / ms.get("tool").participation["y_a"], rel=1e-12)


def test_without_both_outputs_modes_are_named_by_frequency() -> None:
    ms = modes.name_by_participation(A3, B3, {"y_t": S3[1], "z": S3[0]})
    assert [m.name for m in ms.modes] == ["mode_1", "mode_2", "mode_3"]
    assert all(m.rule == "frequency_order" and m.participation == {} for m in ms.modes)
    assert [m.reason for m in ms.modes] == [f"oscillating mode {k} by natural frequency" for k in (1, 2, 3)]
    ms = modes.name_by_participation(np.diag([-1.0, -2.0]), np.ones((2, 1)), {"y_t": [1.0, 0.0], "y_a": [0.0, 1.0]})
    assert ms.modes == () and ms.n_states == 2
    with pytest.raises(InvalidParameterError) as exc:
        modes.name_by_participation(A3, B3[:4], OUT3)
    assert exc.value.field == "B"


@pytest.mark.parametrize("A", [np.ones((2, 3)), np.ones(3), [[0.0, math.nan], [1.0, 0.0]]])
def test_eig_refuses_bad_matrices(A: object) -> None:
    with pytest.raises(InvalidParameterError) as exc:
        modes.names_from_indices(A, None, (), {})
    assert exc.value.field == "A"


def test_oscillating_keeps_upper_members_by_modulus() -> None:
    lam = np.array([-1 + 5j, -1 - 5j, -3.0, -0.5 + 1j, -0.5 - 1j, 2j * 1e-10, -1e-3 + 2e-9j])
    np.testing.assert_array_equal(modes._oscillating(lam), [3, 0])
    lam = np.array([-1 + 2e-9j, -1 + 0.5e-9j])  # scale 1: threshold 1e-9
    np.testing.assert_array_equal(modes._oscillating(lam), [0])
    lam = np.array([100 + 0j, -1 + 5e-8j, -1 + 2e-7j])  # scale 100: threshold 1e-7
    np.testing.assert_array_equal(modes._oscillating(lam), [2])
    assert modes._oscillating(np.array([], dtype=complex)).size == 0


def test_mac_by_hand() -> None:
    u = np.array([1.0, 1j, 0.0])
    assert modes.mac(u, (2 - 3j) * u) == pytest.approx(1.0, rel=1e-15)
    assert modes.mac(np.array([1.0, 0.0]), np.array([0.0, 1.0])) == 0.0
    assert modes.mac(np.array([1.0, 1.0]), np.array([1.0, 0.0])) == pytest.approx(0.5, rel=1e-15)
    assert modes.mac(np.array([1.0, 2.0]), np.array([2.0, -1j])) == pytest.approx(abs(2 - 2j) ** 2 / (5 * 5))
    assert modes.mac(np.zeros(2), np.array([1.0, 0.0])) == 0.0 and modes.mac(np.array([1.0, 0.0]), np.zeros(2)) == 0.0
    U = np.array([[1.0, 0.0], [1.0, 1.0]])
    V = np.array([[1.0, 0.0], [0.0, 3.0]])
    Mm = modes._mac_matrix(U, V)
    want = [[modes.mac(U[:, i], V[:, j]) for j in range(2)] for i in range(2)]
    np.testing.assert_allclose(Mm, want, rtol=1e-15)
    assert modes._mac_matrix(np.zeros((2, 1)), V)[0, 0] == 0.0


def test_names_from_indices() -> None:
    ms = modes.names_from_indices(A3, S3, ["y_a", "y_t"], {"tool": 3, "pitching": 1, "x": None},
                                  confidence={"tool": 0.7})
    assert [m.name for m in ms.modes] == ["pitching", "mode_2", "tool"]
    t, p = ms.get("tool"), ms.get("pitching")
    assert t.rule == "energy_share" and t.confidence == 0.7 and p.confidence is None
    assert t.reason == "tool: mode 3 by the rig's energy-share criterion"
    assert t.pole == pytest.approx(upper_pole(W3[2], Z3[2]), rel=1e-10)
    np.testing.assert_allclose(t.outputs, S3 @ t.vector, rtol=1e-15)
    assert ms.output_names == ("y_a", "y_t") and ms.n_states == 6
    ms = modes.names_from_indices(A3, None, [], {"tool": 2}, rule="r", reason="given")
    assert ms.modes[1].name == "tool" and ms.modes[1].rule == "r" and ms.modes[1].reason == "given"
    assert ms.modes[0].outputs is None and ms.modes[0].reason == "oscillating mode 1 by natural frequency"
    for bad in (0, 4, True, 1.0, "1"):
        with pytest.raises(InvalidParameterError) as exc:
            modes.names_from_indices(A3, None, [], {"tool": bad})
        assert exc.value.field == "mode"
    assert modes.names_from_indices(A3, None, [], {"tool": 1}).modes[0].name == "tool"


def test_names_from_rig_kinds() -> None:
    rig = [SimpleNamespace(index=3, kind="tool_bending", tool_energy_share=0.8, base_energy_share=0.1),
           SimpleNamespace(index=1, kind="pitching", tool_energy_share=0.2, base_energy_share=0.6),
           SimpleNamespace(index=2, kind="other", tool_energy_share=0.5, base_energy_share=0.5)]
    ms = modes.names_from_rig_kinds(A3, S3, ["y_a", "y_t"], rig)
    t, p, o = ms.get("tool"), ms.get("pitching"), ms.modes[1]
    assert t.confidence == 0.8 and p.confidence == 0.6 and o.name == "mode_2"
    assert t.reason == "tool: strain-energy share 0.8 in the rig's tool parts"
    assert p.reason == "pitching: strain-energy share 0.6 in the rig's base parts"
    assert o.reason == "oscillating mode 2 by natural frequency"


def test_names_for_model_and_model_modes() -> None:
    ms = modes.names_for_model(A3, B3, S3, ["y_a", "y_t"], {"tool_mode_index": 2})
    assert ms.modes[1].name == "tool" and ms.modes[1].rule == "energy_share" and ms.get("pitching") is None
    ms = modes.names_for_model(A3, B3, S3, ["y_a", "y_t"], {"pitching_mode_index": 1, "tool_mode_index": None})
    assert ms.modes[0].name == "pitching"
    ref = modes.name_by_participation(A3, B3, OUT3)
    for meta in (None, {}, {"tool_mode_index": None}):
        got = modes.names_for_model(A3, B3, S3, ["y_a", "y_t"], meta)
        assert [(m.name, m.pole, m.confidence) for m in got.modes] == [(m.name, m.pole, m.confidence)
                                                                        for m in ref.modes]
    assert modes.model_modes(A3, B3, S3, ["y_a", "y_t"], {"tool_mode_index": 3}).modes[2].name == "tool"
    child = modes.model_modes(A3, B3, S3, ["y_a", "y_t"], None,
                              parent=(A3, B3, S3, ["y_a", "y_t"], {"tool_mode_index": 3}))
    assert child.modes[2].name == "tool" and child.modes[2].rule == "frequency_and_shape"


def test_named_mode_properties_and_dict() -> None:
    m = modes.NamedMode("tool", complex(-3.0, 4.0), "named", "r", float("inf"), "why", {"y_t": np.float64(0.5)})
    assert m.omega_n_rad_s == 5.0 and m.zeta == pytest.approx(0.6) and m.certain
    d = m.to_dict()
    assert d == {"name": "tool", "pole_real": -3.0, "pole_imag": 4.0, "omega_n_rad_s": 5.0, "zeta": pytest.approx(0.6),
                 "identity": "named", "rule": "r", "confidence": None, "reason": "why", "participation": {"y_t": 0.5}}
    assert type(d["participation"]["y_t"]) is float
    assert modes.NamedMode("a", 0j, "ambiguous", "r", 0.25, "").to_dict()["confidence"] == 0.25
    assert modes.NamedMode("a", 0j, "ambiguous", "r", None, "").to_dict()["confidence"] is None
    z = modes.NamedMode("a", 0j, "ambiguous", "r", None, "")
    assert z.zeta == 1.0 and not z.certain and type(z.to_dict()["confidence"]) is type(None)


def ms_of(*poles: complex, names: tuple[str, ...] | None = None) -> modes.ModeSet:
    names = names or tuple(f"m{k}" for k in range(len(poles)))
    return modes.ModeSet(tuple(modes.NamedMode(n, p, "named", "r", None, "") for n, p in zip(names, poles, strict=True)),
                         ("y",), 2 * len(poles))


def test_mode_set_lookups() -> None:
    s = ms_of(complex(-1, 10), complex(-2, 30))
    assert s.get("m1").pole == complex(-2, 30) and s.get("zz") is None
    assert s.nearest(18.0).name == "m0" and s.nearest(22.0).name == "m1" and s.nearest(1e6).name == "m1"
    assert modes.ModeSet(()).nearest(3.0) is None
    assert s.name_of(complex(-1, -10)).name == "m0" and s.name_of(complex(-2, 30)).name == "m1"
    assert s.name_of(complex(-1, 10 + 1e-6)).name == "m0"
    assert s.name_of(complex(-1, 10 + 1e-4)) is None
    assert s.name_of(complex(-1, 10 + 1e-4), rtol=1e-4).name == "m0"
    assert ms_of(complex(0.0, 0.5)).name_of(complex(0.0, 0.5 + 0.9e-6)).name == "m0"  # floor of 1 on the scale
    assert ms_of(complex(0.0, 0.5)).name_of(complex(0.0, 0.5 + 1.1e-6)) is None
    assert [d["name"] for d in s.to_list()] == ["m0", "m1"]


def oscillators(w: list[float], z: list[float]) -> np.ndarray:
    n = len(w)
    A = np.zeros((2 * n, 2 * n))
    A[:n, n:] = np.eye(n)
    A[n:, :n] = -np.diag(np.square(w))
    A[n:, n:] = -np.diag(2 * np.array(z) * np.array(w))
    return A


def start_of(A: np.ndarray, names: tuple[str, ...]) -> modes.ModeSet:
    return modes.names_from_indices(A, None, [], {n: k + 1 for k, n in enumerate(names)}, rule="given")


def test_continuation_follows_a_frequency_crossing_by_the_eigenvectors() -> None:
    # uncoupled: "tool" from 10 to 30 rad/s through "pitching" at 20 rad/s
    A0 = oscillators([10.0, 20.0], [0.02, 0.05])
    A1 = oscillators([30.0, 20.0], [0.02 / 3, 0.05]) - A0  # keeps 2 zeta w = 0.4 for the tool
    start = start_of(A0, ("tool", "pitching"))
    c = modes.continue_modes(A0, A1, start, what="K_D")
    assert c.unresolved == () and c.steps >= 20 and c.refused_steps >= 0
    t, p = c.modes.get("tool"), c.modes.get("pitching")
    # the smallest MAC of the named modes along the path is the smaller of the two modes' own
    assert c.min_mac == pytest.approx(min(t.confidence, p.confidence), rel=1e-12)
    assert modes.MAC_MIN <= t.confidence < 1.0
    assert t.pole == pytest.approx(upper_pole(30.0, 0.02 / 3), rel=1e-10)
    assert p.pole == pytest.approx(upper_pole(20.0, 0.05), rel=1e-10)
    assert t.identity == "named" and t.rule == "continuation"
    assert "K_D" in t.reason and "10 rad/s" in t.reason and "given" in t.reason
    assert [m.name for m in c.modes.modes] == ["pitching", "tool"]  # by frequency at the end
    half = modes.continue_modes(A0, A1, start, t_end=0.25)
    assert half.modes.get("tool").omega_n_rad_s == pytest.approx(math.sqrt(100 + 0.25 * 800), rel=1e-10)
    zero = modes.continue_modes(A0, A1, start, t_end=0.0)
    assert zero.steps == 0 and zero.modes.get("tool").pole == start.get("tool").pole


def test_a_start_pole_that_is_not_an_eigenvalue_and_bad_paths_are_refused() -> None:
    A0 = oscillators([10.0, 20.0], [0.02, 0.05])
    bad = modes.ModeSet((modes.NamedMode("tool", complex(-0.2, 10.1), "named", "r", None, ""),), (), 4)
    with pytest.raises(InvalidParameterError) as exc:
        modes.continue_modes(A0, np.zeros_like(A0), bad)
    assert exc.value.field == "modes"
    start = start_of(A0, ("tool", "pitching"))
    with pytest.raises(InvalidParameterError) as exc:
        modes.continue_modes(A0, np.zeros((2, 2)), start)
    assert exc.value.field == "A1"
    for t_end in (-0.1, math.inf, math.nan):
        with pytest.raises(InvalidParameterError) as exc:
            modes.continue_modes(A0, np.zeros_like(A0), start, t_end=t_end)
        assert exc.value.field == "t_end"


def test_a_named_pair_that_becomes_overdamped_is_reported() -> None:
    # the tool's damping from 0.02 to 2 (two real poles -w (z +- sqrt(z^2 - 1)))
    A0 = oscillators([10.0, 20.0], [0.02, 0.05])
    A1 = oscillators([10.0, 20.0], [2.0, 0.05]) - A0
    c = modes.continue_modes(A0, A1, start_of(A0, ("tool", "pitching")))
    t = c.modes.get("tool")
    assert t.identity == "ambiguous" and "overdamped" in t.reason
    slow = -10.0 * (2.0 - math.sqrt(3.0))
    assert t.pole == pytest.approx(complex(slow, 0.0), abs=1e-9)
    assert c.modes.get("pitching").identity == "named"
    # a pair named otherwise (mode_1) that becomes overdamped is not reported as tool/pitching
    c2 = modes.continue_modes(A0, A1, start_of(A0, ("mode_1", "pitching")))
    assert c2.modes.get("mode_1") is None and [m.name for m in c2.modes.modes] == ["pitching"]


def test_a_controller_pair_is_named_as_controller_state() -> None:
    # plant: two oscillators; a controller with its own pair at 50 rad/s fed by the first, feeding it back
    Ap = oscillators([10.0, 20.0], [0.02, 0.05])
    Ak = oscillators([50.0], [0.1])
    Acl = scipy.linalg.block_diag(Ap, Ak)
    Acl[2, 4] = 5.0     # the controller's first state drives the plant's first velocity
    Acl[5, 0] = 100.0   # the plant's first displacement drives the controller
    start = start_of(Ap, ("tool", "pitching"))
    c = modes.closed_loop_modes(Ap, Acl, start)
    names = [m.name for m in c.modes.modes]
    ctrl = [m for m in c.modes.modes if m.identity == "controller_state"]
    assert len(ctrl) == 1 and ctrl[0].name == f"controller_{names.index(ctrl[0].name) + 1}"
    lam = np.linalg.eigvals(Acl)
    up = lam[lam.imag > 0]
    assert min(abs(up - ctrl[0].pole)) < 1e-9 * abs(ctrl[0].pole)
    assert ctrl[0].omega_n_rad_s == pytest.approx(50.0, rel=0.1)
    t = c.modes.get("tool")
    assert min(abs(up - t.pole)) < 1e-9 * abs(t.pole) and t.omega_n_rad_s == pytest.approx(10.0, rel=0.1)
    with pytest.raises(InvalidParameterError) as exc:
        modes.closed_loop_modes(Ap, Ap[:3, :3], start)
    assert exc.value.field == "A_closed"
    with pytest.raises(InvalidParameterError):
        modes.closed_loop_modes(Ap, np.zeros((6, 5)), start)


def test_real_poles_that_become_a_pair_are_a_new_ambiguous_mode() -> None:
    # plant: one oscillator and two real poles -30, -31 that the change couples into a pair
    A0 = scipy.linalg.block_diag(oscillators([10.0], [0.05]), np.diag([-30.0, -31.0]))
    A1 = np.zeros_like(A0)
    A1[2, 3], A1[3, 2] = 25.0, -25.0
    start = start_of(oscillators([10.0], [0.05]), ("tool",))
    start = modes.ModeSet(start.modes, (), 4)  # every state is the plant's: no controller states
    c = modes.continue_modes(A0, A1, start)
    new = [m for m in c.modes.modes if m.name != "tool"]
    assert len(new) == 1 and new[0].identity == "ambiguous" and new[0].name.startswith("mode_")
    assert "real" in new[0].reason
    lam = np.linalg.eigvals(A0 + A1)
    assert min(abs(lam - new[0].pole)) < 1e-9 * abs(new[0].pole)


def test_locus_names() -> None:
    s = ms_of(complex(-1, 10), complex(-2, 30), names=("tool", "pitching"))
    row = np.array([-2 - 30j, -5.0, -1 + 10j, -1 - 10j, -2 + 30j + 1e-4])
    assert modes.locus_names(row, s) == ("pitching", None, "tool", "tool", None)
    assert modes.locus_names(np.array([-1 + 10j + 5e-6]), s) == ("tool",)


def test_carry_names_keeps_the_parents_names_at_its_poles() -> None:
    parent = modes.names_from_indices(A3, S3, ["y_a", "y_t"], {"tool": 3, "pitching": 1}, confidence={"tool": 0.9})
    # a modal reduction keeping modes 1 and 3 (their exact eigenvalues), plus a foreign pair
    keep = [upper_pole(W3[0], Z3[0]), upper_pole(W3[2], Z3[2]), complex(-1.0, 123.0)]
    blocks = [np.array([[p.real, p.imag], [-p.imag, p.real]]) for p in keep]
    Ac = scipy.linalg.block_diag(*blocks)
    Cc = np.ones((2, 6))
    ch = modes.carry_names(parent, Ac, Cc)
    assert [m.name for m in ch.modes] == ["pitching", "tool", "mode_3"]
    t = ch.get("tool")
    assert t.confidence == 0.9 and t.rule == "kept_by_reduction" and "energy_share" in t.reason
    np.testing.assert_allclose(t.outputs, Cc @ t.vector)
    other = ch.modes[2]
    assert other.identity == "ambiguous" and other.pole == pytest.approx(keep[2])
    assert ch.output_names == ("y_a", "y_t") and ch.n_states == 6
    assert modes.carry_names(parent, Ac).modes[0].outputs is None
    assert modes.carry_names(parent, Ac, rule="x").modes[0].rule == "x"


def test_match_to_parent_by_frequency_and_shape() -> None:
    parent = modes.names_from_indices(A3, S3, ["y_a", "y_t"], {"tool": 3, "pitching": 1})
    # the child: the same chain 5 % stiffer (frequencies x sqrt(1.05), the same shapes), outputs reversed
    M, K, Cd = chain(MASSES, [1.05 * k for k in SPRINGS], DA, DB)
    Ac, _, Sc = state_matrices(M, K, Cd, [0], [2, 0])
    ch = modes.match_to_parent(parent, Ac, Sc, ["y_t", "y_a"])
    assert [m.name for m in ch.modes] == ["pitching", "mode_2", "tool"]
    t = ch.get("tool")
    assert t.confidence == pytest.approx(1.0, abs=1e-9) and t.identity == "named" and t.rule == "frequency_and_shape"
    assert "0.0247" in t.reason  # sqrt(1.05) - 1 relative
    # mode 2 matched the parent's unnamed mode_2: it keeps that name and is named
    assert ch.modes[1].identity == "named" and ch.output_names == ("y_t", "y_a") and ch.n_states == 6
    # 30 % stiffer: outside the 10 % window
    M, K, Cd = chain(MASSES, [1.3 * k for k in SPRINGS], DA, DB)
    Ac2, _, Sc2 = state_matrices(M, K, Cd, [0], [2, 0])
    far = modes.match_to_parent(parent, Ac2, Sc2, ["y_t", "y_a"])
    assert all(m.identity == "ambiguous" and m.name.startswith("mode_") for m in far.modes)
    assert all("window" in m.reason for m in far.modes)
    wide = modes.match_to_parent(parent, Ac2, Sc2, ["y_t", "y_a"], tolerance=0.2)
    assert wide.get("tool") is not None


def test_match_to_parent_refuses_a_disagreeing_shape_and_a_close_runner_up() -> None:
    # parent: two oscillators seen at y only by the first; child: the same frequencies, shapes swapped
    A = oscillators([10.0, 15.0], [0.02, 0.02])
    C = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
    parent = modes.names_from_indices(A, C, ["y_t", "y_a"], {"tool": 1, "pitching": 2})
    Cs = C[::-1]
    ch = modes.match_to_parent(parent, A, Cs, ["y_t", "y_a"])
    assert all(m.identity == "ambiguous" for m in ch.modes)
    assert all("shape disagrees" in m.reason for m in ch.modes)
    assert all(m.confidence == pytest.approx(0.0, abs=1e-12) for m in ch.modes)
    # two child modes at nearly the same frequency with the same shape as the parent's: too close to call
    Ach = oscillators([10.0, 10.001], [0.02, 0.02])
    Cch = np.array([[1.0, 1.0, 0.0, 0.0], [1.0, 1.0, 0.0, 0.0]])
    one = modes.names_from_indices(oscillators([10.0], [0.02]), np.array([[1.0, 0.0], [1.0, 0.0]]), ["y_t", "y_a"],
                                   {"tool": 1})
    ch = modes.match_to_parent(one, Ach, Cch, ["y_t", "y_a"])
    matched = [m for m in ch.modes if "could be" in m.reason]
    assert len(matched) == 1 and "about as well" in matched[0].reason and ch.get("tool") is None
    # no shared outputs: no shape, MAC 0: ambiguous
    ch = modes.match_to_parent(parent, A, C, ["p", "q"])
    assert all(m.identity == "ambiguous" for m in ch.modes)
    # a parent without output shapes, or a child without oscillating modes: nothing matched
    bare = modes.names_from_indices(A, None, [], {"tool": 1})
    assert all(m.identity == "ambiguous" for m in modes.match_to_parent(bare, A, C, ["y_t", "y_a"]).modes)
    assert modes.match_to_parent(parent, np.diag([-1.0, -2.0]), np.eye(2), ["y_t", "y_a"]).modes == ()


def test_plant_outputs() -> None:
    C2 = np.array([[1.0, 0.0], [0.0, 2.0]])
    out = modes.plant_outputs(["y_a", "y_t"], C2, tool_row=[9.0, 9.0])
    assert list(out) == ["y_a", "y_t"] and out["y_t"].tolist() == [0.0, 2.0]
    out = modes.plant_outputs(["y_a"], C2[:1], tool_row=np.array([[3.0, 4.0]]))
    assert out["y_t"].tolist() == [3.0, 4.0] and out["y_t"].dtype == np.float64
    assert list(modes.plant_outputs(["y_a"], [1.0, 0.0])) == ["y_a"]


def test_cutting_mode_metrics_by_closed_form_damping() -> None:
    # the loop adds proportional damping: the same shapes, zeta_k = (a / w_k + b w_k) / 2 with the new a, b
    a2, b2 = 3.0, 1e-3
    Acl, _, _ = state_matrices(M3, K3, a2 * M3 + b2 * K3, [0], [0])
    open_loop = modes.names_from_indices(A3, S3, ["y_a", "y_t"], {"tool": 3, "pitching": 1})
    z2 = (a2 / W3 + b2 * W3) / 2
    m = modes.cutting_mode_metrics(open_loop, A3, Acl, W3[1] + 1.0)
    assert m["tool_mode_zeta"] == pytest.approx(z2[2], rel=1e-9)
    assert m["tool_mode_frequency_rad_s"] == pytest.approx(W3[2], rel=1e-9)
    assert m["pitching_mode_zeta"] == pytest.approx(z2[0], rel=1e-9)
    assert m["pitching_mode_frequency_rad_s"] == pytest.approx(W3[0], rel=1e-9)
    assert m["tool_mode"]["name"] == "tool" and m["tool_mode"]["identity"] == "named"
    assert set(m["tool_mode"]) == {"name", "omega_n_rad_s", "zeta", "identity", "rule", "confidence", "reason"}
    lim = m["limiting_mode"]
    assert lim["name"] == "mode_2" and lim["distance_rad_s"] == pytest.approx(1.0, rel=1e-6)
    assert [x["name"] for x in m["modes"]] == ["pitching", "mode_2", "tool"]
    none = modes.cutting_mode_metrics(open_loop, A3, Acl, None)
    assert none["limiting_mode"] is None


def test_cutting_mode_metrics_without_a_tool_mode_or_with_an_overdamped_one() -> None:
    A0 = oscillators([10.0, 20.0], [0.02, 0.05])
    only_p = start_of(A0, ("mode_1", "pitching"))
    m = modes.cutting_mode_metrics(only_p, A0, A0, 10.0)
    assert m["tool_mode_zeta"] is None and m["tool_mode_frequency_rad_s"] is None
    assert m["tool_mode"] == {"name": None, "identity": "ambiguous",
                              "reason": "the open loop has no tool mode by its rule"}
    assert m["pitching_mode_zeta"] == pytest.approx(0.05, rel=1e-9)
    over = oscillators([10.0, 20.0], [2.0, 0.05])
    m = modes.cutting_mode_metrics(start_of(A0, ("tool", "pitching")), A0, over, 10.0)
    assert m["tool_mode_zeta"] is None and m["tool_mode_frequency_rad_s"] is None
    assert m["tool_mode"]["identity"] == "ambiguous" and "overdamped" in m["tool_mode"]["reason"]


def test_name_poles_and_mode_table() -> None:
    s = ms_of(complex(-1, 10), names=("tool",))
    out = modes.name_poles([{"real": -1.0, "imag": -10.0, "x": 1}, {"real": -5.0, "imag": 0.0}], s)
    assert out["poles"] == [{"real": -1.0, "imag": -10.0, "x": 1, "mode": "tool", "identity": "named"},
                            {"real": -5.0, "imag": 0.0, "mode": None, "identity": None}]
    assert out["modes"] == s.to_list()
    t = modes.mode_table(s)
    assert set(t["mode_rules"]) == {"energy_share", "participation", "frequency_order", "frequency_and_shape",
                                    "continuation"}
    assert "1.1" in t["mode_rules"]["participation"] and "0.9" in t["mode_rules"]["continuation"]
    assert "0.1" in t["mode_rules"]["frequency_and_shape"] and "0.9" in t["mode_rules"]["frequency_and_shape"]


# --------------------------------------------------------------------------- second round


def uncoupled(w: list[float], z: list[float], ya: list[float], yt: list[float]
              ) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray], np.ndarray, np.ndarray]:
    """Uncoupled oscillators q_k'' + 2 z w q_k' + w^2 q_k = f, outputs y = sum c_k q_k: the residue of
    mode k at output c is c_k / (2 j w_dk), so the participation P is |c_k| / w_dk (times 1/2)."""
    n = len(w)
    A = oscillators(w, z)
    B = np.vstack([np.zeros((n, 1)), np.ones((n, 1))])
    out = {"y_a": np.concatenate([ya, np.zeros(n)]), "y_t": np.concatenate([yt, np.zeros(n)])}
    wd = np.array(w) * np.sqrt(1 - np.square(z))
    Pa, Pt = np.abs(ya) / wd, np.abs(yt) / wd
    return A, B, out, Pt / Pt.sum(), Pa / max(Pa.sum(), 1e-300)


def test_two_tool_candidates_the_best_share_wins_with_the_runner_up_margin() -> None:
    A, B, out, s_t, s_a = uncoupled([10.0, 20.0, 30.0], [0.02, 0.02, 0.02], [1.0, 0.1, 0.05], [0.3, 1.5, 1.0])
    ms = modes.name_by_participation(A, B, out)
    cands = [k for k in range(3) if s_t[k] > s_a[k]]
    assert len(cands) == 2
    kt = max(cands, key=lambda k: s_t[k])
    assert kt == 1 and ms.modes[1].name == "tool"
    other = [k for k in cands if k != kt][0]
    want = min(s_t[kt] / s_a[kt], s_t[kt] / s_t[other])
    t = ms.get("tool")
    assert t.confidence == pytest.approx(want, rel=1e-9)
    assert "x the next candidate's" in t.reason and "at y_t against" in t.reason and "at y_a" in t.reason
    assert t.reason.startswith("tool: share of the residues")
    p = ms.get("pitching")
    assert p is ms.modes[0] and "at y_a against" in p.reason and "next candidate" not in p.reason
    assert p.confidence == pytest.approx(s_a[0] / s_t[0], rel=1e-9)
    assert ms.output_names == ("y_a", "y_t")


def test_an_output_that_sees_no_mode_gives_infinite_ratios() -> None:
    A, B, out, s_t, _ = uncoupled([10.0, 20.0], [0.02, 0.02], [0.0, 0.0], [1.0, 0.5])
    ms = modes.name_by_participation(A, B, out)
    t = ms.get("tool")
    assert t is ms.modes[0] and ms.get("pitching") is None
    assert t.participation == {"y_t": pytest.approx(s_t[0], rel=1e-12), "y_a": 0.0}
    assert t.confidence == pytest.approx(s_t[0] / s_t[1], rel=1e-9)  # the ratio is infinite, the runner-up decides
    assert "ratio inf" in t.reason
    assert ms.modes[1].participation == {"y_t": pytest.approx(s_t[1], rel=1e-12), "y_a": 0.0}


def test_a_single_oscillating_mode_takes_the_whole_share_of_both_outputs() -> None:
    A, B, out, s_t, s_a = uncoupled([10.0], [0.05], [0.2], [1.0])
    ms = modes.name_by_participation(A, B, out)
    # one mode takes all of each output: the shares are equal (1 and 1), so it is no candidate
    assert s_t[0] == s_a[0] == 1.0
    m = ms.modes[0]
    assert m.name == "mode_1" and m.rule == "frequency_order" and m.participation == {"y_t": 1.0, "y_a": 1.0}


def test_ambiguous_modes_keep_their_shares_and_the_messages() -> None:
    A = np.zeros((4, 4))
    A[0, 2] = A[1, 3] = 1.0
    A[2, 0], A[3, 1], A[2, 2], A[3, 3] = -100.0, -400.0, -0.2, -0.4
    B = np.array([[0.0], [0.0], [1.0], [1.0]])
    ms = modes.name_by_participation(A, B, {"y_a": np.array([1.0, 1.0, 0.0, 0.0]),
                                            "y_t": np.array([1.0, 1.0 + 1e-3, 0.0, 0.0])})
    for m in ms.modes:
        assert set(m.participation) == {"y_t", "y_a"} and all(v > 0.05 for v in m.participation.values())
        assert "margin below 1.1" in m.reason
    with pytest.raises(InvalidParameterError) as exc:
        modes.name_by_participation(A3, B3[:4], OUT3)
    assert "4 rows" in exc.value.detail and "6 states" in exc.value.detail
    ms = modes.name_by_participation(A3, B3, {"y_t": S3[1], "z": S3[0]})
    assert ms.output_names == ("y_t", "z") and ms.n_states == 6
    with pytest.raises(InvalidParameterError) as exc:
        modes.names_from_indices(np.ones((2, 3)), None, (), {})
    assert "(2, 3)" in exc.value.detail


def test_names_from_indices_details() -> None:
    ms = modes.names_from_indices(A3, S3, ["y_a", "y_t"], {"tool": 3})
    assert [m.rule for m in ms.modes] == ["frequency_order", "frequency_order", "energy_share"]
    with pytest.raises(InvalidParameterError) as exc:
        modes.names_from_indices(A3, None, [], {"tool": 4})
    assert "tool" in exc.value.detail and "4" in exc.value.detail and "3 oscillating" in exc.value.detail
    rig = [SimpleNamespace(index=3, kind="tool_bending", tool_energy_share=0.8, base_energy_share=0.1)]
    ms = modes.names_from_rig_kinds(A3, S3, ["y_a", "y_t"], rig)
    np.testing.assert_allclose(ms.get("tool").outputs, S3 @ ms.get("tool").vector, rtol=1e-15)


def test_mac_matrix_of_short_vectors() -> None:
    U = np.array([[0.1, 0.0], [0.1, 0.1]])
    V = np.array([[0.1, 0.0], [0.0, 0.03]])
    want = [[modes.mac(U[:, i], V[:, j]) for j in range(2)] for i in range(2)]
    np.testing.assert_allclose(modes._mac_matrix(U, V), want, rtol=1e-14)


def test_start_poles_are_matched_within_1e_6_relative_with_a_floor_of_1() -> None:
    A0 = oscillators([10.0, 20.0], [0.02, 0.05])
    p = start_of(A0, ("tool", "pitching")).get("tool").pole
    near = modes.ModeSet((modes.NamedMode("tool", p + 5e-6j, "named", "r", None, ""),), (), 4)
    assert modes.continue_modes(A0, np.zeros_like(A0), near, t_end=0.0).modes.get("tool") is not None
    slow = oscillators([0.5], [0.1])
    q = start_of(slow, ("tool",)).get("tool").pole
    with pytest.raises(InvalidParameterError) as exc:
        modes.continue_modes(slow, np.zeros_like(slow), modes.ModeSet(
            (modes.NamedMode("tool", q + 1.5e-6j, "named", "r", None, ""),), (), 2), t_end=0.0)
    assert "tool" in exc.value.detail
    assert modes.continue_modes(slow, np.zeros_like(slow), modes.ModeSet(
        (modes.NamedMode("tool", q + 0.5e-6j, "named", "r", None, ""),), (), 2), t_end=0.0).modes.get("tool")


def test_an_easy_path_takes_twenty_steps_and_says_so() -> None:
    A0 = oscillators([10.0, 20.0], [0.02, 0.05])
    A1 = oscillators([10.0, 20.0], [0.03, 0.06]) - A0
    start = modes.ModeSet(start_of(A0, ("tool", "pitching")).modes, ("y",), 4)
    c = modes.continue_modes(A0, A1, start)
    assert (c.steps, c.refused_steps) == (20, 0)
    t = c.modes.get("tool")
    assert "under the controller (20 steps" in t.reason
    lam = np.linalg.eigvals(A0 + A1)
    np.testing.assert_allclose((A0 + A1) @ t.vector, t.pole * t.vector, atol=1e-10)
    assert c.modes.output_names == ("y",) and c.modes.n_states == 4
    assert min(abs(lam - t.pole)) < 1e-10
    half = modes.continue_modes(A0, 2 * A1, start, t_end=0.5)
    assert (half.steps, half.refused_steps) == (20, 0)
    none = modes.continue_modes(A0, A1, modes.ModeSet((), (), 4))
    assert none.min_mac == 1.0 and all(m.identity == "ambiguous" for m in none.modes.modes)
    with pytest.raises(InvalidParameterError) as exc:
        modes.continue_modes(A0, np.zeros((2, 2)), start)
    assert "(4, 4)" in exc.value.detail and "(2, 2)" in exc.value.detail
    with pytest.raises(InvalidParameterError) as exc:
        modes.continue_modes(A0, A1, start, t_end=-0.5)
    assert "-0.5" in exc.value.detail


def test_a_one_state_path() -> None:
    c = modes.continue_modes(np.array([[-1.0]]), np.array([[-1.0]]), modes.ModeSet((), (), 1))
    assert c.steps == 20 and c.modes.modes == ()


def jordan() -> tuple[np.ndarray, np.ndarray, modes.ModeSet]:
    """Two modes meeting in a Jordan block at t = 1/2 (eigenvalues a +- sqrt(t - 1/2)), in real form."""
    a = complex(-1.0, 10.0)

    def real_form(M: np.ndarray) -> np.ndarray:
        return np.kron(M.real, np.eye(2)) + np.kron(M.imag, np.array([[0.0, 1.0], [-1.0, 0.0]]))

    A0 = real_form(np.array([[a, 1.0], [-0.5, a]], dtype=complex))
    A1 = real_form(np.array([[0.0, 0.0], [1.0, 0.0]], dtype=complex))
    lam, V = np.linalg.eig(A0)
    up = np.flatnonzero(lam.imag > 0)
    up = up[np.argsort(np.abs(lam[up]))]
    start = modes.ModeSet(tuple(modes.NamedMode(n, complex(lam[j]), "named", "given", None, "", vector=V[:, j])
                                for n, j in zip(("pitching", "tool"), up, strict=True)), ("y",), 4)
    return A0, A1, start


def test_an_unresolved_crossing_makes_both_modes_ambiguous() -> None:
    A0, A1, start = jordan()
    c = modes.continue_modes(A0, A1, start, what="K_D")
    assert len(c.unresolved) >= 1 and set(c.unresolved[0][1]) == {"pitching", "tool"}
    assert 0.5 - 1e-6 < c.unresolved[0][0] < 0.5 + 1e-6 and c.refused_steps > 0
    assert all(m.identity == "ambiguous" and m.rule == "continuation" for m in c.modes.modes)
    assert [m.name for m in c.modes.modes] == ["mode_1", "mode_2"]
    assert all("could not tell" in m.reason for m in c.modes.modes)
    lam = np.linalg.eigvals(A0 + A1)
    for m in c.modes.modes:
        assert min(abs(lam - m.pole)) < 1e-9 and m.vector is not None
    # only eigenvalues inside the radius are held to the checks: none here, so no refusal
    r = modes.continue_modes(A0, A1, start, radius_rad_s=1.0)
    assert r.refused_steps == 0 and r.unresolved == () and r.steps == 20
    m = modes.cutting_mode_metrics(start, A0, A0 + A1, 10.0)
    for name in ("tool", "pitching"):
        assert m[f"{name}_mode_zeta"] is None
        brief = m[f"{name}_mode"]
        assert brief["identity"] == "ambiguous" and brief["name"].startswith("mode_") and name in brief["reason"]


def test_overdamped_pitching_after_a_continued_tool_and_the_end_vectors() -> None:
    A0 = oscillators([10.0, 20.0], [0.02, 0.05])
    A1 = oscillators([10.0, 20.0], [0.02, 3.0]) - A0
    c = modes.continue_modes(A0, A1, start_of(A0, ("tool", "pitching")))
    p = c.modes.get("pitching")
    assert p.identity == "ambiguous" and p.rule == "continuation" and isinstance(p.confidence, float)
    assert p.pole == pytest.approx(complex(-20.0 * (3.0 - math.sqrt(8.0)), 0.0), abs=1e-9)
    Aend = A0 + A1
    for m in c.modes.modes:
        np.testing.assert_allclose(Aend @ m.vector, m.pole * m.vector, atol=1e-9 * abs(m.pole))
    # the same with the states in the other order (so that eig lists the two real poles the other way)
    P = np.eye(4)[[1, 0, 3, 2]]
    c2 = modes.continue_modes(P @ A0 @ P.T, P @ A1 @ P.T, start_of(P @ A0 @ P.T, ("tool", "pitching")))
    assert c2.modes.get("pitching").pole == pytest.approx(p.pole, abs=1e-9)


def test_a_pair_grown_from_a_controller_state_and_a_plant_pole_is_not_a_controller_mode() -> None:
    # plant: an oscillator and a real pole -30; controller: one real state -31; the loop couples them into a pair
    Ap = scipy.linalg.block_diag(oscillators([10.0], [0.05]), np.array([[-30.0]]))
    Acl = scipy.linalg.block_diag(Ap, np.array([[-31.0]]))
    Acl[2, 3], Acl[3, 2] = 25.0, -25.0
    start = modes.ModeSet(start_of(oscillators([10.0], [0.05]), ("tool",)).modes, ("y",), 3)
    c = modes.closed_loop_modes(Ap, Acl, start, what="K_D")
    grown = [m for m in c.modes.modes if m.name != "tool"]
    assert len(grown) == 1 and grown[0].identity == "ambiguous" and grown[0].rule == "continuation"
    assert "(controller_state and real)" in grown[0].reason or "(real and controller_state)" in grown[0].reason
    k = [m.name for m in c.modes.modes].index(grown[0].name)
    assert grown[0].name == f"mode_{k + 1}"
    np.testing.assert_allclose(Acl @ grown[0].vector, grown[0].pole * grown[0].vector, atol=1e-9 * abs(grown[0].pole))
    assert "K_D" in c.modes.get("tool").reason


def test_a_controller_pair_has_the_continuation_rule_a_reason_and_its_vector() -> None:
    Ap = oscillators([10.0, 20.0], [0.02, 0.05])
    Ak = oscillators([50.0], [0.1])
    Acl = scipy.linalg.block_diag(Ap, Ak)
    Acl[2, 4], Acl[5, 0] = 5.0, 100.0
    start = start_of(Ap, ("tool", "pitching"))
    c = modes.closed_loop_modes(Ap, Acl, start)
    ctrl = [m for m in c.modes.modes if m.identity == "controller_state"][0]
    assert ctrl.rule == "continuation" and "created by the controller" in ctrl.reason
    np.testing.assert_allclose(Acl @ ctrl.vector, ctrl.pole * ctrl.vector, atol=1e-9 * abs(ctrl.pole))
    assert "under the controller" in c.modes.get("tool").reason
    with pytest.raises(InvalidParameterError) as exc:
        modes.closed_loop_modes(Ap, np.zeros((6, 5)), start)
    assert exc.value.field == "A_closed" and "(6, 5)" in exc.value.detail
    with pytest.raises(InvalidParameterError) as exc:
        modes.closed_loop_modes(Ap, Ap[:3, :3], start)
    assert "(3, 3)" in exc.value.detail and "4" in exc.value.detail


def replace_n_states(s: modes.ModeSet, n: int) -> modes.ModeSet:
    return modes.ModeSet(s.modes, s.output_names, n)


def test_closed_loop_modes_sets_the_plant_state_count() -> None:
    Ap = oscillators([10.0, 20.0], [0.02, 0.05])
    Ak = oscillators([50.0], [0.1])
    Acl = scipy.linalg.block_diag(Ap, Ak)
    Acl[2, 4], Acl[5, 0] = 5.0, 100.0
    start = replace_n_states(start_of(Ap, ("tool", "pitching")), 0)
    c = modes.closed_loop_modes(Ap, Acl, start)
    assert len([m for m in c.modes.modes if m.identity == "controller_state"]) == 1


def test_locus_names_floor_and_carry_names_details() -> None:
    s = ms_of(complex(0.0, 0.5), names=("tool",))
    assert modes.locus_names(np.array([1.5e-6 + 0.5j]), s) == (None,)
    assert modes.locus_names(np.array([0.5e-6 + 0.5j]), s) == ("tool",)
    parent = modes.names_from_indices(A3, S3, ["y_a", "y_t"], {"tool": 3, "pitching": 1}, confidence={"tool": 0.9})
    pt = parent.get("tool")
    blocks = [np.array([[p.real, p.imag], [-p.imag, p.real]]) for p in (pt.pole * (1 + 1e-4), complex(-1.0, 123.0))]
    Ac = scipy.linalg.block_diag(*blocks)
    Cc = np.arange(8.0).reshape(2, 4)
    assert modes.carry_names(parent, Ac, Cc).get("tool") is None
    ch = modes.carry_names(parent, Ac, Cc, rtol=1e-3)
    t = ch.get("tool")
    assert t.identity == "named" and t.pole == pytest.approx(pt.pole * (1 + 1e-4), rel=1e-12)
    assert t.participation == dict(pt.participation)
    other = ch.modes[1]
    assert other.rule == "kept_by_reduction" and isinstance(other.reason, str) and other.reason
    np.testing.assert_allclose(Ac @ other.vector, other.pole * other.vector, atol=1e-9 * abs(other.pole))
    np.testing.assert_allclose(other.outputs, Cc @ other.vector, rtol=1e-14)
    ms = modes.names_from_indices(A3, S3, ["y_a", "y_t"], {"tool": 3})
    ms = modes.ModeSet(tuple(m if m.name != "tool" else modes.NamedMode("tool", m.pole, "ambiguous", "r", 0.5, "x",
                                                                         {"y_t": 0.7})
                             for m in ms.modes), ms.output_names, 6)
    kept = modes.carry_names(ms, A3).get("tool")
    assert kept.identity == "ambiguous" and kept.participation == {"y_t": 0.7}


def test_match_to_parent_details() -> None:
    A = oscillators([10.0, 20.0], [0.02, 0.02])
    C = np.array([[1.0, 0.3, 0.0, 0.0], [0.2, 1.0, 0.0, 0.0]])
    parent = modes.names_from_indices(A, C, ["y_t", "y_a"], {"tool": 1, "pitching": 2})
    parent = modes.ModeSet(tuple(modes.NamedMode(m.name, m.pole, m.identity, m.rule, m.confidence, m.reason,
                                                 {"y_t": 0.25}, m.vector, m.outputs) for m in parent.modes),
                           parent.output_names, 4)
    # one child mode only, at the tool's frequency
    one = oscillators([10.2], [0.02])
    ch = modes.match_to_parent(parent, one, np.array([[1.0, 0.0], [0.2, 0.0]]), ["y_t", "y_a"])
    assert ch.modes[0].name == "tool" and ch.modes[0].participation == {"y_t": 0.25}
    # a parent mode with no child in its window does not stop the others from matching
    child = oscillators([20.5, 50.0], [0.02, 0.02])
    ch = modes.match_to_parent(parent, child, np.array([[0.3, 0.0, 0.0, 0.0], [1.0, 1.0, 0.0, 0.0]]),
                               ["y_t", "y_a"])
    assert ch.modes[0].name == "pitching" and ch.modes[1].name == "mode_2" and ch.modes[1].identity == "ambiguous"
    np.testing.assert_allclose(ch.modes[1].pole, upper_pole(50.0, 0.02), rtol=1e-12)
    np.testing.assert_allclose(child @ ch.modes[1].vector, ch.modes[1].pole * ch.modes[1].vector, atol=1e-9)
    assert ch.modes[1].outputs is not None
    # 5 % apart with the same shape: the frequency decides, not ambiguous
    two = oscillators([10.0, 10.5], [0.02, 0.02])
    Ct = np.array([[1.0, 1.0, 0.0, 0.0], [0.2, 0.2, 0.0, 0.0]])
    ch = modes.match_to_parent(modes.ModeSet((parent.get("tool"),), parent.output_names, 4), two, Ct, ["y_t", "y_a"])
    assert ch.modes[0].name == "tool" and ch.modes[0].identity == "named"
    # 3 % and 3.5 % away with the same shape: too close to call
    two = oscillators([10.3, 10.35], [0.02, 0.02])
    ch = modes.match_to_parent(modes.ModeSet((parent.get("tool"),), parent.output_names, 4), two, Ct, ["y_t", "y_a"])
    assert ch.get("tool") is None and any("about as well" in m.reason for m in ch.modes)
    # unmatched modes in the early return keep their place names, poles, vectors and outputs
    bare = modes.names_from_indices(A, None, [], {"tool": 1})
    ch = modes.match_to_parent(bare, child, C, ["y_t", "y_a"])
    assert [m.name for m in ch.modes] == ["mode_1", "mode_2"] and ch.output_names == ("y_t", "y_a") and ch.n_states == 4
    for m in ch.modes:
        np.testing.assert_allclose(child @ m.vector, m.pole * m.vector, atol=1e-9)
        np.testing.assert_allclose(m.outputs, C @ m.vector, rtol=1e-14)


def test_plant_outputs_are_float_rows() -> None:
    out = modes.plant_outputs(["y_a"], [[1, 0]], tool_row=[[3, 4]])
    assert out["y_a"].dtype == np.float64 and out["y_t"].dtype == np.float64
    assert out["y_t"].shape == (2,) and out["y_t"].tolist() == [3.0, 4.0]


def test_model_modes_by_participation_and_against_a_parent_without_meta() -> None:
    ref = modes.name_by_participation(A3, B3, OUT3)
    got = modes.model_modes(A3, B3, S3, ["y_a", "y_t"])
    assert [(m.name, m.confidence) for m in got.modes] == [(m.name, m.confidence) for m in ref.modes]
    child = modes.model_modes(A3, B3, S3, ["y_a", "y_t"], None, parent=(A3, B3, S3, ["y_a", "y_t"], None))
    assert [m.name for m in child.modes] == [m.name for m in ref.modes]


def test_name_poles_uses_a_tight_tolerance() -> None:
    s = ms_of(complex(-1, 10), names=("tool",))
    out = modes.name_poles([{"real": -1.0, "imag": 12.0}], s)
    assert out["poles"][0]["mode"] is None
