"""Rig description, PD closed loop (eqs. 5.5-5.9) and the seed-rig preset figures."""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
import pytest

from app.engine.core.errors import InvalidParameterError
from app.engine.core.frequency import direct_response
from app.engine.structure.rig import (
    RigDescription,
    RigDescriptionError,
    RigModel,
    build_rig,
    get_parameter,
    list_presets,
    load_preset,
    with_parameters,
)
from tests.helpers import small_rig_doc

PUBLISHED_RAD_S = [204.0, 546.0, 1503.0]


@pytest.fixture(scope="module")
def seed() -> RigModel:
    return build_rig(load_preset("seed-rig"))


def small_rig(**over: Any) -> dict[str, Any]:
    """A three-segment rig with a PD actuator and a cancelled one, small enough to check."""
    return small_rig_doc(**over)


# ----------------------------------------------------------------------------- the preset


def test_preset_has_186_states_184_structural_plus_2_controller(seed: RigModel) -> None:
    assert seed.model.n_states == 186
    assert seed.n_structural_states == 184 and seed.n_controller_states == 2
    assert seed.chain.n_elements == 46 and seed.kept_dofs.size == 92
    assert seed.model.inputs == ("u", "w")
    assert seed.model.outputs == ("y_a", "y_t", "dy_a", "dy_t")


def test_preset_reproduces_the_published_frequencies_within_3_percent(seed: RigModel) -> None:
    np.testing.assert_allclose(seed.natural_frequencies_rad_s[:3], PUBLISHED_RAD_S, rtol=0.03)
    # the same figures straight from the eigenvalues of A (not the mode bookkeeping)
    lam = np.linalg.eigvals(seed.model.A)
    osc = np.sort(np.abs(lam[lam.imag > 1.0]))
    np.testing.assert_allclose(osc[:3], PUBLISHED_RAD_S, rtol=0.03)
    assert seed.model.is_stable()


def test_preset_mode_names(seed: RigModel) -> None:
    kinds = [m.kind for m in seed.modes[:3]]
    assert kinds == ["pitching", "tool_bending", "other"]
    assert seed.pitching_mode_index == 1 and seed.tool_mode_index == 2
    assert seed.modes[0].base_energy_share >= 0.5
    assert seed.modes[1].tool_energy_share >= 0.5


def test_preset_actuator_1_sits_on_the_45th_diagonal_entry(seed: RigModel) -> None:
    # K_s = -k_s c^T c in the 92 free DOFs: its only entry is (45, 45), 1-based
    desc = seed.description
    nodal = build_rig(with_parameters(desc, {}), coordinates="nodal")
    n = nodal.kept_dofs.size
    ks = desc.actuators[0].ks_N_per_m
    other = build_rig(with_parameters(desc, {"actuators[0].ks_N_per_m": ks + 1000.0}), coordinates="nodal")
    # the change of the acceleration rows is M^-1 * 1000 e_45 e_45^T: only column 45 changes
    dA = other.model.A[n:2 * n, :n] - nodal.model.A[n:2 * n, :n]
    cols = np.flatnonzero(np.max(np.abs(dA), axis=0) > 1e-9 * np.max(np.abs(dA)))
    assert cols.tolist() == [44]
    np.testing.assert_allclose(nodal.M @ dA[:, 44], np.eye(n)[44] * 1000.0, atol=1e-5 * 1000.0)


def test_preset_assumptions_are_written_down() -> None:
    desc = load_preset("seed-rig")
    text = " ".join(desc.assumptions)
    for word in ("chain order", "45th", "bending", "damping", "k_s", "tau_d", "units"):
        assert word in text.lower()
    assert "seed-rig" in [p["name"] for p in list_presets()]


# ----------------------------------------------------------------------------- the closed loop


def test_closed_loop_equals_feedback_algebra_on_the_open_loop_plant() -> None:
    """Eqs. (5.5)-(5.9) against the closed-loop formula applied to the bare structure."""
    doc = small_rig()
    rig = RigDescription.from_dict(doc)
    a = rig.actuators[0]
    bare = copy.deepcopy(doc)
    bare["actuators"][0].update({"ks_N_per_m": 0.0, "kp_N_per_m": 0.0, "kd_Ns_per_m": 0.0, "tau_D_s": 0.0})
    bare["actuators"][1]["tau_D_s"] = 0.0
    P = build_rig(RigDescription.from_dict(bare)).model
    cl = build_rig(rig).model
    assert cl.n_states == P.n_states + 2
    for s in [5j, 300j, 2000j, 1e4j, -3.0 + 700j]:
        g = direct_response(P, s)  # rows y_a, y_t, dy_a, dy_t; columns u, w
        k = a.ks_N_per_m - a.kp_N_per_m - a.kd_Ns_per_m * s / (a.tau_D_s * s + 1.0)  # f = u + k y_a
        ya = (g[0, :] + 0 * s) / (1.0 - g[0, 0] * k)  # y_a per (u, w)
        yt = g[1, :] + g[1, 0] * k * ya
        expected = np.vstack([ya, yt, s * ya, s * yt])
        np.testing.assert_allclose(direct_response(cl, s), expected, rtol=1e-9)


def test_kd_affine_is_exact(seed: RigModel) -> None:
    A0, A1 = seed.kd_affine()
    np.testing.assert_array_equal(A0 + seed.kd_base_Ns_per_m * A1, seed.model.A)
    other = build_rig(with_parameters(seed.description, {"actuators[0].kd_Ns_per_m": 17.0}))
    np.testing.assert_allclose(A0 + 17.0 * A1, other.model.A, rtol=0, atol=1e-12 * np.max(np.abs(A0)))
    np.testing.assert_allclose(seed.with_kd(17.0).A, other.model.A, rtol=0, atol=1e-12 * np.max(np.abs(A0)))


def test_modal_and_nodal_coordinates_are_the_same_system() -> None:
    rig = RigDescription.from_dict(small_rig())
    m, n = build_rig(rig, "modal"), build_rig(rig, "nodal")
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(m.model.A)),
                               np.sort_complex(np.linalg.eigvals(n.model.A)), rtol=1e-7)
    # the nodal form of eq. (5.6) is badly scaled (M^-1 K reaches 1e12 here), so its direct
    # solves carry ~1e-8 relative round-off; the modal form is checked to 1e-9 above
    for s in [10j, 800j, 5e3j]:
        np.testing.assert_allclose(direct_response(m.model, s), direct_response(n.model, s), rtol=1e-6)


def test_uniform_cantilever_rig_against_beam_theory() -> None:
    L, b, h, E, rho = 0.5, 0.01, 0.02, 2.0e11, 7800.0
    doc = {
        "materials": {"m": {"E_Pa": E, "density_kg_per_m3": rho}},
        "segments": [{"length_m": L, "elements": 20, "material": "m",
                      "section": {"b_m": b, "h_m": h, "bending_side": "b"}}],
        "damping": {"type": "modal", "other_zeta": 1e-4},
        "actuators": [{"input": "w", "position": {"distance_m": L}, "controller": "cancelled"}],
        "sensors": [{"output": "y_t", "position": {"distance_m": L}}],
    }
    m = build_rig(RigDescription.from_dict(doc))
    EI, rhoA = E * h * b**3 / 12, rho * b * h
    exact = [(x / L) ** 2 * np.sqrt(EI / rhoA) for x in (1.87510407, 4.69409113, 7.85475744)]
    np.testing.assert_allclose(m.natural_frequencies_rad_s[:3], exact, rtol=5e-4)
    g0 = direct_response(m.model, 0.0)[0, 0].real
    np.testing.assert_allclose(g0, L**3 / (3 * EI), rtol=1e-9)  # static tip compliance


def test_mode_shapes_start_at_the_clamp_and_are_normalised(seed: RigModel) -> None:
    shapes = seed.mode_shapes(3)
    assert [s.index for s in shapes] == [1, 2, 3]
    for s in shapes:
        assert s.positions_m.size == 47
        assert s.deflection[0] == 0.0 and s.slope_per_m[0] == 0.0
        assert np.max(np.abs(s.deflection)) == pytest.approx(1.0)
    # mode 1: small tool-end deflection relative to the spindle, mode 2: the tool end dominates
    d2 = shapes[1].deflection
    assert abs(d2[-1]) == pytest.approx(1.0)
    assert abs(d2[23]) < 0.3  # actuator 1 (node 24) nearly still in the tool mode


def test_frequency_response_through_the_engine(seed: RigModel) -> None:
    g = seed.frequency_response([100.0, 546.0], outputs=["y_t"], inputs=["w"])
    ref = direct_response(seed.model.select(["y_t"], ["w"]), 546j)[0, 0]
    np.testing.assert_allclose(g[0, 0, 1], ref, rtol=1e-9)


# ----------------------------------------------------------------------------- validation


@pytest.mark.parametrize("mutate, field", [
    (lambda d: d["segments"][1].update(length_m=0.0), "segments[1].length_m"),
    (lambda d: d["segments"][1].update(length_m=-0.1), "segments[1].length_m"),
    (lambda d: d["segments"][2].update(elements=0), "segments[2].elements"),
    (lambda d: d["segments"][2].update(elements=1.5), "segments[2].elements"),
    (lambda d: d["segments"][0].update(material="titanium"), "segments[0].material"),
    (lambda d: d["materials"]["al"].update(E_Pa=0.0), "materials.al.E_Pa"),
    (lambda d: d["materials"]["al"].update(E_Pa=-7e10), "materials.al.E_Pa"),
    (lambda d: d["actuators"][0].update(position={"distance_m": 0.5}), "actuators[0].position.distance_m"),
    (lambda d: d["actuators"][0].update(position={"node": 12}), "actuators[0].position.node"),
    (lambda d: d["sensors"][1].update(position={"distance_m": -0.01}), "sensors[1].position.distance_m"),
    (lambda d: d["sensors"][1].update(position={"node": 1}), "sensors[1].position"),
    (lambda d: d["sensors"][1].update(output="y_a"), "sensors[1].output"),
    (lambda d: d["actuators"][1].update(input="u"), "actuators[1].input"),
    (lambda d: d["actuators"][0].update(kd_Ns_per_m=-1.0), "actuators[0].kd_Ns_per_m"),
    (lambda d: d["segments"][0]["section"].update(bending_side="x"), "segments[0].section.bending_side"),
    (lambda d: d["segments"][0].update(colour="red"), "segments[0].colour"),
    (lambda d: d.update(units={"length": "mm", "force": "N", "time": "s"}), "units"),
    (lambda d: d.update(segments=[]), "segments"),
])
def test_bad_descriptions_are_refused_naming_the_field(mutate: Any, field: str) -> None:
    doc = small_rig()
    mutate(doc)
    with pytest.raises(RigDescriptionError) as err:
        RigDescription.from_dict(doc)
    assert err.value.field == field
    assert err.value.code == "InvalidRigDescription"


def test_round_trip_and_parameter_paths() -> None:
    desc = RigDescription.from_dict(small_rig())
    assert RigDescription.from_dict(desc.to_dict()) == desc
    assert get_parameter(desc, "materials.steel.E_Pa") == 2.1e11
    new = with_parameters(desc, {"materials.steel.E_Pa": 2.0e11, "actuators[0].kd_Ns_per_m": 12.0,
                                 "segments[2].section.I_m4": 3e-9})
    assert new.material("steel").E_Pa == 2.0e11 and new.actuators[0].kd_Ns_per_m == 12.0
    assert new.segments[2].section.I_m4 == 3e-9
    assert desc.actuators[0].kd_Ns_per_m == 30.0  # the original is untouched
    for path in ["materials.copper.E_Pa", "actuators[5].kd_Ns_per_m", "actuators[0].kd", "segments[0]..x"]:
        with pytest.raises(InvalidParameterError) as err:
            with_parameters(desc, {path: 1.0})
        assert err.value.field == path
    with pytest.raises(RigDescriptionError) as err2:
        with_parameters(desc, {"segments[1].length_m": -1.0})
    assert err2.value.field == "segments[1].length_m"


def test_unknown_preset_is_refused() -> None:
    with pytest.raises(InvalidParameterError) as err:
        load_preset("no-such-rig")
    assert err.value.field == "preset"


def test_spring_support_rigid_beam_on_a_rotational_spring() -> None:
    # a (nearly) rigid rod on a stiff translational and a soft rotational spring at its base:
    # omega = sqrt(k_r / J), J = m L^2 / 3 about the base
    # EI = 1e7 N m^2: the bending compliance L / EI = 4e-8 rad/(N m) is 1e-5 of the spring's
    L, rhoA, k_r = 0.4, 3.0, 250.0
    doc = {
        "materials": {"m": {"E_Pa": 1e13, "density_kg_per_m3": rhoA / 1e-4}},
        "segments": [{"length_m": L, "elements": 8, "material": "m",
                      "section": {"area_m2": 1e-4, "I_m4": 1e-6}}],
        "support": {"type": "springs", "k_translational_N_per_m": 1e12, "k_rotational_Nm_per_rad": k_r},
        "damping": {"type": "rayleigh", "alpha_per_s": 0.0, "beta_s": 0.0},
        "actuators": [{"input": "w", "position": {"distance_m": L}, "controller": "cancelled"}],
        "sensors": [{"output": "y_t", "position": {"distance_m": L}}],
    }
    m = build_rig(RigDescription.from_dict(doc))
    J = rhoA * L * L**2 / 3
    np.testing.assert_allclose(m.natural_frequencies_rad_s[0], np.sqrt(k_r / J), rtol=1e-5)
    # the base moves now: node 1 is a free DOF pair
    assert m.kept_dofs.size == 18


def test_rayleigh_damping_ratios_in_the_built_model() -> None:
    L, b, h, E, rho = 0.5, 0.01, 0.02, 2.0e11, 7800.0
    alpha, beta = 4.0, 2e-6
    doc = {
        "materials": {"m": {"E_Pa": E, "density_kg_per_m3": rho}},
        "segments": [{"length_m": L, "elements": 10, "material": "m",
                      "section": {"b_m": b, "h_m": h, "bending_side": "b"}}],
        "damping": {"type": "rayleigh", "alpha_per_s": alpha, "beta_s": beta},
        "actuators": [{"input": "w", "position": {"distance_m": L}, "controller": "cancelled"}],
        "sensors": [{"output": "y_t", "position": {"distance_m": L}}],
    }
    m = build_rig(RigDescription.from_dict(doc))
    # undamped frequencies from an independent dense generalized eigen-solve of (K, M)
    import scipy.linalg

    w = np.sqrt(scipy.linalg.eigh(m.K, m.M, eigvals_only=True))[:3]
    expected = alpha / (2 * w) + beta * w / 2
    np.testing.assert_allclose(m.damping_ratios[:3], expected, rtol=1e-6)
    # the damped pole of each mode: omega_n equals the undamped frequency for proportional damping
    np.testing.assert_allclose(m.natural_frequencies_rad_s[:3], w, rtol=1e-8)
