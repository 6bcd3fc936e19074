"""The stability answers (app/engine/stability/analysis.py) pinned against closed forms and
the documented construction computed here (issue 18, docs/testing.md): b_max of a 1-DOF
oscillator (2 k zeta (1 + zeta) at omega_n sqrt(1 + 2 zeta)), K_t converted from N/mm^2 to
the model's units, the milling lobes of the model's or a measurement's FRFs (the closed-form
receptance sampled here), the root-locus names at a first gain k carried in
kappa = k / (1 + k D) against a direct eigenvalue solve of A - kappa B C.
"""

from __future__ import annotations

import numpy as np
import pytest

from app.engine.core.errors import UnknownChannelError
from app.engine.core.fdata import FrequencyData
from app.engine.core.statespace import StateSpace
from app.engine.stability import analysis
from app.engine.stability.analysis import (
    MillingSpec,
    _measured_column,
    model_root_locus_analysis,
    stability_analysis,
)
from app.engine.stability.milling import MillingSetup, milling_lobes_frf

M, K, ZETA = 0.5, 2.0e6, 0.04
C = 2 * ZETA * np.sqrt(K * M)
WN = np.sqrt(K / M)


def one_dof(units: dict[str, str] | None = None) -> StateSpace:
    A = np.array([[0.0, 1.0], [-K / M, -C / M]])
    return StateSpace.from_arrays(A, np.array([[0.0], [1.0 / M]]), np.array([[1.0, 0.0]]), inputs=["w"],
                                  outputs=["y_t"], units=units or {"length": "m", "force": "N"})


# two masses in a chain: x = tool (y_t), a = actuator (y_a); forces w on the tool, Fy on the actuator
MT, MA, KT, KA, CT, CA = 0.3, 1.2, 3.0e6, 8.0e6, 60.0, 400.0


def two_dof(d: float = 0.0) -> StateSpace:
    Mm = np.diag([MT, MA])
    Kk = np.array([[KT, -KT], [-KT, KT + KA]])
    Cc = np.array([[CT, -CT], [-CT, CT + CA]])
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [-np.linalg.solve(Mm, Kk), -np.linalg.solve(Mm, Cc)]])
    B = np.vstack([np.zeros((2, 2)), np.linalg.inv(Mm)])
    Cm = np.eye(2, 4)
    D = np.array([[d, 0.0], [0.0, 0.0]])
    return StateSpace.from_arrays(A, B, Cm, D, inputs=["w", "Fy"], outputs=["y_t", "y_a"],
                                  units={"length": "mm", "force": "N"})


def receptance(w: np.ndarray) -> np.ndarray:
    """(F, 2, 2) of two_dof() by a dense solve of (K - w^2 M + j w C) at each w."""
    Mm = np.diag([MT, MA])
    Kk = np.array([[KT, -KT], [-KT, KT + KA]])
    Cc = np.array([[CT, -CT], [-CT, CT + CA]])
    return np.linalg.inv(Kk[None] - (w**2)[:, None, None] * Mm[None] + 1j * w[:, None, None] * Cc[None])


# --------------------------------------------------------------------------- MillingSpec


def test_milling_spec_converts_k_t_and_keeps_the_rest() -> None:
    spec = MillingSpec(3, 1500.0, 0.45, 0.4, "up")
    s = spec.setup({"length": "mm", "force": "N"})
    assert (s.teeth, s.K_r, s.radial_immersion, s.mode) == (3, 0.45, 0.4, "up")
    assert s.K_t == pytest.approx(1500.0, rel=1e-12)  # N/mm^2 is N/mm^2
    assert spec.setup({"length": "m", "force": "N"}).K_t == pytest.approx(1.5e9, rel=1e-12)
    assert spec.setup({"length": "m", "force": "kN"}).K_t == pytest.approx(1.5e6, rel=1e-12)
    d = MillingSpec(2, 900.0)
    assert (d.K_r, d.radial_immersion, d.mode, d.x_channel, d.y_channel, d.measurement_id) == (
        0.3, 1.0, "down", None, None, None)


def test_milling_spec_dict() -> None:
    spec = MillingSpec(3, 1500.0, 0.45, 0.4, "up", y_channel=("y_a", "Fy"))
    setup = spec.setup({"length": "m", "force": "N"})
    out = spec.setup_dict(setup, ("y_t", "w"))
    assert out == {"teeth": 3, "K_t": setup.K_t, "K_r": 0.45, "radial_immersion": 0.4, "mode": "up",
                   "K_t_N_per_mm2": 1500.0, "x_channel": ["y_t", "w"], "y_channel": ["y_a", "Fy"]}
    assert "measurement_id" not in out
    spec2 = MillingSpec(2, 900.0, measurement_id=7)
    out2 = spec2.setup_dict(spec2.setup({}), ("y_t", "w"))
    assert out2["measurement_id"] == 7 and out2["y_channel"] is None and out2["x_channel"] == ["y_t", "w"]
    spec3 = MillingSpec(2, 900.0, measurement_id=0)
    assert spec3.setup_dict(spec3.setup({}), ("y_t", "w"))["measurement_id"] == 0


# --------------------------------------------------------------------------- measured columns


def measurement(channels: list[tuple[str, str]], units: dict[str, str] | None = None) -> FrequencyData:
    w = np.linspace(100.0, 12000.0, 1500)
    G = receptance(w)
    idx = {"y_t": 0, "y_a": 1, "w": 0, "Fy": 1}
    resp = np.array([G[:, idx[o], idx[i]] for o, i in channels])
    return FrequencyData(w, tuple(channels), resp, units=units or {"length": "mm", "force": "N", "time": "s"})


def test_measured_column_picks_the_row_or_refuses() -> None:
    fd = measurement([("y_t", "w"), ("y_a", "Fy")])
    G = receptance(fd.omega_rad_s)
    np.testing.assert_array_equal(_measured_column(fd, ("y_a", "Fy"), True), G[:, 1, 1])
    np.testing.assert_array_equal(_measured_column(fd, ("y_t", "w"), False), G[:, 0, 0])
    assert _measured_column(fd, ("y_t", "Fy"), False) is None
    with pytest.raises(UnknownChannelError) as e:
        _measured_column(fd, ("y_t", "Fy"), True)
    assert e.value.field == "milling.x_channel"
    assert str(e.value).startswith("channel y_t/Fy is not in the measurement; it has ['y_t/w', 'y_a/Fy']")


# --------------------------------------------------------------------------- stability_analysis


def test_b_max_of_a_one_dof_oscillator_in_closed_form() -> None:
    out = stability_analysis(one_dof({"length": "mm", "force": "N"}), "y_t", "w", 2000.0)
    b = 2 * K * ZETA * (1 + ZETA)
    assert out["b_max"] == pytest.approx(b, rel=1e-8)
    assert out["chatter_frequency_rad_s"] == pytest.approx(WN * np.sqrt(1 + 2 * ZETA), rel=1e-6)
    assert out["depth_limit"] == pytest.approx(b / 2000.0, rel=1e-8)  # N/mm / (N/mm^2) = mm
    assert out["cutting_coefficient_N_per_mm2"] == 2000.0
    assert out["cutting_coefficient"] == pytest.approx(2000.0, rel=1e-12)
    assert out["output"] == "y_t" and out["input"] == "w"
    assert out["milling"] is None and out["teeth"] == 1
    # the lobes' asymptote is the depth limit (turning, one tooth)
    assert out["asymptote"] == pytest.approx(b / 2000.0, rel=1e-6)
    # K_f in N/mm^2 on a metre model: 2e9 N/m^2
    out_m = stability_analysis(one_dof(), "y_t", "w", 2.0)
    assert out_m["cutting_coefficient"] == pytest.approx(2.0e6, rel=1e-12)
    assert out_m["depth_limit"] == pytest.approx(b / 2.0e6, rel=1e-8)


def lobe_points_closed_form(out: dict, kf: float, teeth: int) -> None:
    """Every lobe point: b_lim = -1 / (2 K_f Re G), n = 60 omega / (N (2 pi k + eps)),
    eps = 3 pi + 2 arg G... checked through the phase condition of the 1-DOF G."""
    for lobe in out["lobes"]:
        for n, b, w in zip(lobe["spindle_speed_rpm"], lobe["b_lim"], lobe["chatter_frequency_rad_s"], strict=True):
            G = 1.0 / (K - M * w * w + 1j * C * w)
            assert b == pytest.approx(-1.0 / (2 * kf * G.real), rel=1e-6)
            # the tooth period T = 60 / (N n) holds k + eps / 2 pi waves: w T = 2 pi k + eps
            eps = 3 * np.pi + 2 * np.angle(G)
            assert (w * 60.0 / (teeth * n) - eps) / (2 * np.pi) == pytest.approx(lobe["k"], abs=1e-6)


def test_lobes_follow_teeth_speeds_and_points() -> None:
    kf = 2000.0
    sys = one_dof({"length": "mm", "force": "N"})
    out = stability_analysis(sys, "y_t", "w", kf, teeth=2, lobes=3, spindle_speed_rpm=[3000.0, 9000.0],
                             envelope_points=57)
    assert out["teeth"] == 2 and len(out["lobes"]) >= 1
    lobe_points_closed_form(out, kf, 2)
    env = out["envelope"]
    assert len(env["spindle_speed_rpm"]) == 57
    assert env["spindle_speed_rpm"][0] == pytest.approx(3000.0) and env["spindle_speed_rpm"][-1] == pytest.approx(9000.0)
    assert out["b_lim_unit"] == "mm"
    default = stability_analysis(sys, "y_t", "w", kf, lobes=2, envelope_points=11)
    assert default["teeth"] == 1 and len(default["envelope"]["spindle_speed_rpm"]) == 11
    assert [lobe["k"] for lobe in default["lobes"]] == [0, 1]
    lobe_points_closed_form(default, kf, 1)


def test_stability_answer_with_model_milling() -> None:
    sys = two_dof()
    spec = MillingSpec(2, 800.0, 0.3, 0.5, "up", y_channel=("y_a", "Fy"))
    out = stability_analysis(sys, "y_t", "w", 800.0, spindle_speed_rpm=[2000.0, 8000.0], lobes=2,
                             envelope_points=40, milling=spec)
    mill = out["milling"]
    assert mill["method"] == "zero-order approximation (Altintas and Budak 1995)"
    assert mill["setup"]["x_channel"] == ["y_t", "w"] and mill["setup"]["y_channel"] == ["y_a", "Fy"]
    assert mill["setup"]["K_t"] == pytest.approx(800.0, rel=1e-12)  # mm model
    assert len(mill["lobes"]) >= 1 and len(mill["envelope"]["spindle_speed_rpm"]) == 40
    assert mill["envelope"]["spindle_speed_rpm"][0] == pytest.approx(2000.0)
    assert mill["envelope"]["spindle_speed_rpm"][-1] == pytest.approx(8000.0)
    # each lobe point against the closed-form receptance: a_lim = 2 pi / (N K_t Re mu), mu an
    # eigenvalue of [alpha_0][G] with the cross terms of the model
    from app.engine.stability.milling import averaged_directional_matrix

    setup = MillingSetup(2, 800.0, 0.3, 0.5, "up")
    alpha = averaged_directional_matrix(setup)
    for lobe in mill["lobes"]:
        for a, w in zip(lobe["b_lim"], lobe["chatter_frequency_rad_s"], strict=True):
            G = receptance(np.array([w]))[0]
            mu = np.linalg.eigvals(alpha @ G)
            assert min(abs(a - 2 * np.pi / (2 * 800.0 * m.real)) / a for m in mu if m.real > 0) < 1e-5


def test_milling_x_channel_defaults_to_the_turning_channel() -> None:
    sys = two_dof()
    spec = MillingSpec(2, 800.0, 0.3, 1.0, "down")
    out = stability_analysis(sys, "y_a", "Fy", 800.0, lobes=1, envelope_points=20, milling=spec)
    assert out["milling"]["setup"]["x_channel"] == ["y_a", "Fy"] and out["milling"]["setup"]["y_channel"] is None
    setup = MillingSetup(2, 800.0, 0.3, 1.0, "down")
    from app.engine.stability.milling import averaged_directional_matrix

    axx = averaged_directional_matrix(setup)[0, 0]
    for lobe in out["milling"]["lobes"]:
        for a, w in zip(lobe["b_lim"], lobe["chatter_frequency_rad_s"], strict=True):
            g = receptance(np.array([w]))[0][1, 1]
            assert a == pytest.approx(2 * np.pi / (2 * 800.0 * (axx * g).real), rel=1e-5)


@pytest.mark.parametrize("cross", [True, False])
def test_stability_answer_with_measured_milling(cross: bool) -> None:
    chans = [("y_t", "w"), ("y_a", "Fy")] + ([("y_t", "Fy"), ("y_a", "w")] if cross else [])
    fd = measurement(chans, {"length": "m", "force": "N", "time": "s"})
    spec = MillingSpec(2, 800.0, 0.3, 0.5, "up", x_channel=("y_t", "w"), y_channel=("y_a", "Fy"),
                       measurement_id=4)
    out = stability_analysis(two_dof(), "y_t", "w", 800.0, spindle_speed_rpm=[2000.0, 8000.0], lobes=2,
                             envelope_points=30, milling=spec, measured=fd)
    mill = out["milling"]
    assert mill["method"] == "zero-order approximation (Altintas and Budak 1995), measured FRFs"
    assert mill["setup"]["measurement_id"] == 4
    assert mill["setup"]["K_t"] == pytest.approx(8.0e8, rel=1e-12)  # the measurement's units (m)
    G = receptance(fd.omega_rad_s)
    setup = MillingSetup(2, 8.0e8, 0.3, 0.5, "up")
    ref = milling_lobes_frf(fd.omega_rad_s, setup, G[:, 0, 0], G[:, 1, 1], G[:, 0, 1] if cross else None,
                            G[:, 1, 0] if cross else None, (2000.0, 8000.0), 2, 30, "m").to_dict()
    assert mill["b_lim_unit"] == "m"
    for key in ("lobes", "envelope", "asymptote"):
        assert mill[key] == ref[key]


def test_measured_milling_without_y_and_a_missing_channel() -> None:
    fd = measurement([("y_t", "w"), ("y_a", "w")])
    spec = MillingSpec(2, 800.0, x_channel=("y_a", "w"))
    out = stability_analysis(two_dof(), "y_t", "w", 800.0, lobes=1, envelope_points=10, milling=spec, measured=fd)
    G = receptance(fd.omega_rad_s)
    ref = milling_lobes_frf(fd.omega_rad_s, MillingSetup(2, 800.0, 0.3, 1.0), G[:, 1, 0], None, None, None, None, 1, 10,
                            "mm").to_dict()
    assert out["milling"]["lobes"] == ref["lobes"] and out["milling"]["envelope"] == ref["envelope"]
    with pytest.raises(UnknownChannelError):
        stability_analysis(two_dof(), "y_t", "w", 800.0, lobes=1, envelope_points=10, measured=fd,
                           milling=MillingSpec(2, 800.0, y_channel=("y_a", "Fy")))


# --------------------------------------------------------------------------- model root locus


def closed_loop_poles(sys: StateSpace, k: float, ii: int = 0, oi: int = 0) -> np.ndarray:
    kappa = k / (1.0 + k * sys.D[oi, ii])
    return np.linalg.eigvals(sys.A - kappa * np.outer(sys.B[:, ii], sys.C[oi, :]))


@pytest.mark.parametrize(("d", "g0"), [(0.0, 0.0), (2.0e-7, 0.0), (2.0e-7, 4.0e6), (0.0, 1.0e6)])
def test_model_root_locus_names_at_the_first_gain(d: float, g0: float) -> None:
    sys = two_dof(d)
    out = model_root_locus_analysis(sys, "w", "y_t", g0, 6.0e6, 25)
    assert out["input"] == "w" and out["output"] == "y_t"
    assert out["gains"][0] == g0 and out["gains"][-1] == 6.0e6 and len(out["gains"]) >= 25
    assert out["direct_check_gains"] == analysis.CHECK_GAINS == 10
    assert out["radius_rad_s"] is None
    # the branch poles at every gain are the closed loop's eigenvalues (kappa = k / (1 + k D))
    for i, k in enumerate(out["gains"]):
        direct = closed_loop_poles(sys, k)
        for br in out["branches"]:
            z = complex(br["real"][i], br["imag"][i])
            assert np.min(np.abs(direct - z)) <= 1e-6 * abs(z)
    # the named modes are the closed loop's at the first gain
    direct = closed_loop_poles(sys, g0)
    named = {m["name"]: complex(m["pole_real"], m["pole_imag"]) for m in out["modes"]}
    assert "tool" in named and len(named) == 2
    for p in named.values():
        assert np.min(np.abs(direct - p)) <= 1e-7 * abs(p)
    # the tool mode is the higher pair (the tool mass on the stiffer arm moves most)
    assert abs(named["tool"]) == max(abs(p) for p in named.values())
    tool_branches = [br for br in out["branches"] if br["mode"] == "tool"]
    assert len(tool_branches) == 2
    for br in tool_branches:
        z0 = complex(br["real"][0], br["imag"][0])
        assert abs(z0 - named["tool"]) < 1e-6 * abs(z0) or abs(z0 - np.conj(named["tool"])) < 1e-6 * abs(z0)


def test_model_root_locus_radius() -> None:
    out = model_root_locus_analysis(two_dof(), "w", "y_t", 0.0, 1.0e6, 10, radius_rad_s=3500.0)
    assert out["radius_rad_s"] == 3500.0
    # the pitching pair (about 2000 rad/s) within the radius, the tool pair (about 3600 and up) not
    first = [complex(br["real"][0], br["imag"][0]) for br in out["branches"]]
    assert len(first) == 2 and all(abs(z) <= 3500.0 for z in first)
    assert out["n_branches_total"] == 4


# --------------------------------------------------------------------------- rig answers


@pytest.fixture(scope="module")
def rig():  # type: ignore[no-untyped-def]
    from app.engine.structure.rig import build_rig, load_preset

    return build_rig(load_preset("seed-rig"))


def test_rig_root_locus_gains_poles_and_names(rig) -> None:  # type: ignore[no-untyped-def]
    from app.engine.stability.pdopt import kd_range

    A0, A1 = rig.kd_affine()
    base = float(rig.kd_base_Ns_per_m)
    out = analysis.rig_root_locus_analysis(rig, 5.0, 1000.0, points=12, radius_rad_s=3000.0)
    g = np.array(out["gains"])
    expected = np.unique(np.concatenate([np.linspace(5.0, 1000.0, 12), [base]]))
    assert g[0] == 5.0 and g[-1] == 1000.0 and base in g
    assert all(np.min(np.abs(g - e)) <= 1e-12 * e for e in expected)
    assert out["kd_base_Ns_per_m"] == base and out["kd_unit"] == "N s/m" and out["gain_name"] == "kd_Ns_per_m"
    assert out["radius_rad_s"] == 3000.0 and out["direct_check_gains"] == 10
    ib = int(np.flatnonzero(g == base)[0])
    labels = {br["label"]: br for br in out["branches"]}
    assert {"tool_bending", "tool_bending_conjugate", "pitching", "pitching_conjugate"} <= set(labels)
    names = analysis.rig_mode_names(rig)
    for i in (0, ib, len(g) - 1):
        direct = np.linalg.eigvals(A0 + g[i] * A1)
        for br in out["branches"]:
            z = complex(br["real"][i], br["imag"][i])
            assert abs(z) <= 3000.0 * (1 + 1e-9) or i != ib
            assert np.min(np.abs(direct - z)) <= 1e-6 * abs(z)
    # at the base K_D the tool-bending branch passes through the rig's tool mode, and is named so
    tool = names.get("tool")
    pitch = names.get("pitching")
    z = complex(labels["tool_bending"]["real"][ib], labels["tool_bending"]["imag"][ib])
    assert abs(z - complex(tool.pole.real, abs(tool.pole.imag))) <= 1e-7 * abs(z)
    z = complex(labels["pitching"]["real"][ib], labels["pitching"]["imag"][ib])
    assert abs(z - complex(pitch.pole.real, abs(pitch.pole.imag))) <= 1e-7 * abs(z)
    assert labels["tool_bending"]["mode"] == "tool" and labels["pitching_conjugate"]["mode"] == "pitching"
    assert [m["name"] for m in out["modes"]] == [m.name for m in names.modes]
    # the default range: from no derivative action to kd_range's top, the radius 5000 rad/s
    d = analysis.rig_root_locus_analysis(rig, points=5)
    lo, hi = kd_range(rig, 0.0, None)
    assert analysis.RIG_LOCUS_KD_MIN == 0.0 and lo == 0.0
    assert d["gains"][0] == 0.0 and d["gains"][-1] == pytest.approx(hi, rel=1e-12)
    assert d["radius_rad_s"] == 5000.0


def test_pd_optimum_answer_tracks_the_tool_mode(rig) -> None:  # type: ignore[no-untyped-def]
    from app.engine.stability.pdopt import pd_optimum

    out = analysis.pd_optimum_analysis(rig, 5.0, 1500.0, points=9)
    ref = pd_optimum(rig, 5.0, 1500.0, 9, "y_t", "w").to_dict()
    for key, val in ref.items():
        assert out[key] == val, key
    names = analysis.rig_mode_names(rig)
    tool = names.get("tool")
    tm = out["tracked_mode"]
    assert tm["name"] == "tool" and tm["omega_n_rad_s"] == tool.omega_n_rad_s
    assert tm["reason"] == (f"the root-locus branch through the tool mode at the base K_D "
                            f"({tool.omega_n_rad_s:.6g} rad/s), followed continuously in K_D; {tool.reason}")
    assert [m["name"] for m in out["modes"]] == [m.name for m in names.modes]
    assert "energy_share" in out["mode_rules"]


# --------------------------------------------------------------------------- defaults and paths


def test_defaults_channel_points_and_no_cutting_coefficient() -> None:
    out = stability_analysis(one_dof())
    assert (out["output"], out["input"]) == ("y_t", "w")
    assert out["b_max"] == pytest.approx(2 * K * ZETA * (1 + ZETA), rel=1e-8)
    assert out["cutting_coefficient_N_per_mm2"] is None and out["cutting_coefficient"] is None
    assert out["depth_limit"] is None
    assert len(out["envelope"]["spindle_speed_rpm"]) == 500


def test_milling_lobe_count_is_passed_on() -> None:
    spec = MillingSpec(2, 800.0, 0.3, 0.5, "up", y_channel=("y_a", "Fy"))
    out = stability_analysis(two_dof(), "y_t", "w", 800.0, lobes=1, envelope_points=20, milling=spec)
    assert [lobe["k"] for lobe in out["milling"]["lobes"]] == [0]
    assert [lobe["k"] for lobe in out["lobes"]] == [0]


def test_measured_milling_refuses_a_missing_x_channel_and_keeps_the_length_unit() -> None:
    fd = measurement([("y_t", "w"), ("y_a", "Fy")])  # mm
    for y in (None, ("y_a", "Fy")):
        with pytest.raises(UnknownChannelError) as e:
            stability_analysis(two_dof(), "y_t", "w", 800.0, lobes=1, envelope_points=10, measured=fd,
                               milling=MillingSpec(2, 800.0, x_channel=("y_t", "Fy"), y_channel=y))
        assert e.value.field == "milling.x_channel" and "channel y_t/Fy" in str(e.value)
    out = stability_analysis(two_dof(), "y_t", "w", 800.0, lobes=1, envelope_points=10, measured=fd,
                             milling=MillingSpec(2, 800.0, y_channel=("y_a", "Fy")))
    assert out["milling"]["b_lim_unit"] == "mm"


def test_model_root_locus_defaults() -> None:
    out = model_root_locus_analysis(two_dof(), "w", "y_t")
    assert out["gains"][0] == 0.0 and out["gains"][-1] == 1.0
    assert len(out["gains"]) == 200 + out["inserted_gains"]


def test_model_root_locus_names_at_a_first_gain_of_one() -> None:
    # the input in units 1e6 times smaller: k = 1 moves the poles far (A - B C with B 1e6 larger)
    base = two_dof()
    sys = StateSpace.from_arrays(base.A, base.B * 1e6, base.C, base.D, inputs=["w", "Fy"], outputs=["y_t", "y_a"],
                                 units={"length": "mm", "force": "N"})
    out = model_root_locus_analysis(sys, "w", "y_t", 1.0, 3.0, 5)
    direct = closed_loop_poles(sys, 1.0)
    open_loop = np.linalg.eigvals(sys.A)
    for m in out["modes"]:
        p = complex(m["pole_real"], m["pole_imag"])
        assert np.min(np.abs(direct - p)) <= 1e-7 * abs(p)
        assert np.min(np.abs(open_loop - p)) > 1e-3 * abs(p)


def test_rig_root_locus_default_points(rig) -> None:  # type: ignore[no-untyped-def]
    out = analysis.rig_root_locus_analysis(rig, 5.0, 1000.0, radius_rad_s=3000.0)
    base = float(rig.kd_base_Ns_per_m)
    expected = np.unique(np.concatenate([np.linspace(5.0, 1000.0, 200), [base]]))
    assert len(out["gains"]) == expected.size + out["inserted_gains"]


def test_pd_optimum_answer_default_points(rig) -> None:  # type: ignore[no-untyped-def]
    out = analysis.pd_optimum_analysis(rig, 5.0, 1500.0)
    # 41 evenly spaced gains of the documented default (plus the named ones it adds)
    kd = np.array(out["curve"]["kd"])
    assert np.sum(np.isin(np.round(np.linspace(5.0, 1500.0, 41), 9), np.round(kd, 9))) == 41
    assert not np.isin(np.round(np.linspace(5.0, 1500.0, 42)[1:-1], 9), np.round(kd, 9)).any()


def test_model_root_locus_reasons_name_the_gain_path() -> None:
    out = model_root_locus_analysis(two_dof(), "w", "y_t", 1.0e6, 2.0e6, 5)
    assert len(out["modes"]) == 2
    for m in out["modes"]:
        assert "under the gain from 0 to 1e+06 (" in m["reason"]


def test_pd_optimum_answer_of_another_input(rig) -> None:  # type: ignore[no-untyped-def]
    from app.engine.stability.pdopt import pd_optimum

    out = analysis.pd_optimum_analysis(rig, 5.0, 1500.0, 9, "y_t", "u")
    ref = pd_optimum(rig, 5.0, 1500.0, 9, "y_t", "u").to_dict()
    w = pd_optimum(rig, 5.0, 1500.0, 9, "y_t", "w").to_dict()
    assert ref["b_max_base"] != w["b_max_base"]
    for key, val in ref.items():
        assert out[key] == val, key
