"""Rig description and build behaviours found unpinned by mutation testing (issue 18).

The physics references are closed forms computed here: the static deflection of a cantilever
under a tip force, P x^2 (3 L - x) / (6 EI) (cubic, so the Hermite elements are exact at
any point, and by reciprocity for a force anywhere), the analytic first cantilever mode
phi(x) = cosh bx - cos bx - sigma (sinh bx - sin bx) and its strain-energy distribution
int phi''^2, the closed-loop algebra of an unfiltered PD loop, and the modal damping ratios
requested. The parsing tests check the field path and the documented defaults.
Small rigs only (a few elements): fast.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg
import scipy.optimize

from app.engine.core.errors import InvalidParameterError
from app.engine.core.frequency import direct_response
from app.engine.structure.rig import (
    SI_UNITS,
    Actuator,
    Damping,
    Material,
    ModeCriterion,
    Position,
    RigDescription,
    RigDescriptionError,
    Section,
    Segment,
    Sensor,
    Support,
    build_rig,
    get_parameter,
    list_presets,
    load_preset,
    with_parameters,
)
from tests.helpers import small_rig_doc

L, B, H, E, RHO = 0.5, 0.01, 0.02, 2.0e11, 7800.0
EI = E * H * B**3 / 12


def cantilever(n_el: int = 10, sensors: list[dict] | None = None, actuators: list[dict] | None = None,
               **over: Any) -> dict[str, Any]:
    doc: dict[str, Any] = {
        "materials": {"m": {"E_Pa": E, "density_kg_per_m3": RHO}},
        "segments": [{"part": "root", "length_m": L / 2, "elements": n_el // 2, "material": "m",
                      "section": {"b_m": B, "h_m": H, "bending_side": "b"}},
                     {"part": "tip", "length_m": L / 2, "elements": n_el - n_el // 2, "material": "m",
                      "section": {"b_m": B, "h_m": H, "bending_side": "b"}}],
        "damping": {"type": "modal", "other_zeta": 1e-3},
        "actuators": actuators or [{"input": "w", "position": {"distance_m": L}, "controller": "cancelled"}],
        "sensors": sensors or [{"output": "y_t", "position": {"distance_m": L}}],
    }
    doc.update(over)
    return doc


def refused(doc: Any, field: str | None) -> RigDescriptionError:
    with pytest.raises(RigDescriptionError) as err:
        RigDescription.from_dict(doc)
    assert err.value.field == field, (err.value.field, str(err.value))
    return err.value


# ----------------------------------------------------------------------------- physics of the build


def test_static_deflection_along_a_cantilever_under_a_tip_force() -> None:
    xs = [0.05, 0.125, 0.25, 0.3333, L]
    sensors = [{"output": f"y{k}", "position": {"distance_m": x}} for k, x in enumerate(xs)]
    sensors.append({"output": "node3", "position": {"node": 3}})  # 2 elements of 0.05 m in
    sensors.append({"output": "v_tip", "position": {"node": 11}, "quantity": "velocity"})
    rig = build_rig(RigDescription.from_dict(cantilever(sensors=sensors)))
    g0 = direct_response(rig.model, 0.0).real[:, 0]
    expected = [x**2 * (3 * L - x) / (6 * EI) for x in xs + [0.1]]
    np.testing.assert_allclose(g0[:-1], expected, rtol=1e-9)
    assert abs(g0[-1]) < 1e-12 * g0[-3]  # a velocity has no static gain
    # the velocity output is s times the displacement
    for s in (30j, 500j, 4000j):
        g = direct_response(rig.model, s)[:, 0]
        np.testing.assert_allclose(g[-1], s * g[4], rtol=1e-9)


@pytest.mark.parametrize("coordinates", ["modal", "nodal"])
def test_a_force_between_nodes_by_reciprocity(coordinates: str) -> None:
    a = 0.17  # inside an element
    acts = [{"input": "f", "position": {"distance_m": a}, "controller": "cancelled"}]
    rig = build_rig(RigDescription.from_dict(cantilever(actuators=acts)), coordinates)
    np.testing.assert_allclose(direct_response(rig.model, 0.0).real[0, 0], a**2 * (3 * L - a) / (6 * EI),
                               rtol=1e-7)
    assert rig.model.inputs == ("f",) and rig.model.outputs == ("y_t",)
    assert dict(rig.model.units) == SI_UNITS


def test_unknown_coordinates_are_refused() -> None:
    with pytest.raises(InvalidParameterError) as err:
        build_rig(RigDescription.from_dict(cantilever()), coordinates="physical")
    assert err.value.field == "coordinates"


def test_unfiltered_pd_loop_equals_the_feedback_algebra() -> None:
    doc = small_rig_doc()
    doc["actuators"][0]["tau_D_s"] = 0.0
    doc["actuators"][1]["tau_D_s"] = 0.0
    desc = RigDescription.from_dict(doc)
    a = desc.actuators[0]
    bare = copy.deepcopy(doc)
    bare["actuators"][0].update({"ks_N_per_m": 0.0, "kp_N_per_m": 0.0, "kd_Ns_per_m": 0.0})
    P = build_rig(RigDescription.from_dict(bare)).model
    rig = build_rig(desc)
    assert rig.model.n_states == P.n_states == 40 and rig.n_controller_states == 0
    for s in [5j, 300j, 2000j, 1e4j, -3.0 + 700j]:
        g = direct_response(P, s)
        k = a.ks_N_per_m - a.kp_N_per_m - a.kd_Ns_per_m * s
        ya = g[0, :] / (1.0 - g[0, 0] * k)
        yt = g[1, :] + g[1, 0] * k * ya
        np.testing.assert_allclose(direct_response(rig.model, s), np.vstack([ya, yt, s * ya, s * yt]), rtol=1e-9)
    # A(K_D) = A0 + K_D A1 with A1 the velocity feedback
    A0, A1 = rig.kd_affine()
    np.testing.assert_array_equal(A0 + 30.0 * A1, rig.model.A)
    other = build_rig(with_parameters(desc, {"actuators[0].kd_Ns_per_m": 75.0}))
    np.testing.assert_allclose(rig.with_kd(75.0).A, other.model.A, atol=1e-12 * np.abs(A0).max())
    assert rig.kd_actuator == 0 and rig.kd_base_Ns_per_m == 30.0


def test_the_second_actuators_gain_stays_in_a0() -> None:
    # two PD loops: K_D of actuator 2 is part of A0, only actuator 1's is the parameter
    doc = small_rig_doc()
    doc["actuators"][1].update({"controller": "pd", "ks_N_per_m": 0.0, "kp_N_per_m": 1e3, "kd_Ns_per_m": 5.0})
    rig = build_rig(RigDescription.from_dict(doc))
    doc2 = copy.deepcopy(doc)
    doc2["actuators"][1]["kd_Ns_per_m"] = 0.0
    rig2 = build_rig(RigDescription.from_dict(doc2))
    A0, A1 = rig.kd_affine()
    np.testing.assert_array_equal(A1, rig2.A1)
    assert np.max(np.abs(A0 - rig2.A0)) > 0
    # both rigs' closed loops agree when actuator 2's K_D is put back by hand
    np.testing.assert_allclose(A0 + 30.0 * A1, rig.model.A, rtol=0, atol=0)


def test_a_cancelled_first_actuator_has_no_kd() -> None:
    rig = build_rig(RigDescription.from_dict(cantilever()))
    assert rig.kd_actuator is None and rig.kd_base_Ns_per_m is None
    assert not np.any(rig.A1) and rig.A1.shape == rig.model.A.shape
    np.testing.assert_array_equal(rig.A0, rig.model.A)
    with pytest.raises(InvalidParameterError) as err:
        rig.kd_affine()
    assert err.value.field == "actuators[0].controller"
    # a cancelled actuator with a filter keeps its (unobservable, inert) filter state
    acts = [{"input": "w", "position": {"distance_m": L}, "controller": "cancelled", "tau_D_s": 1e-3}]
    rig2 = build_rig(RigDescription.from_dict(cantilever(actuators=acts)))
    assert rig2.model.n_states == rig.model.n_states + 1 and rig2.n_controller_states == 1
    assert rig2.model.states[-1] == "x_pd_w"
    assert -1000.0 in np.round(rig2.real_poles, 6)
    np.testing.assert_allclose(direct_response(rig2.model, 300j), direct_response(rig.model, 300j), rtol=1e-10)


def analytic_first_mode() -> tuple[float, Any, Any, Any]:
    bl = scipy.optimize.brentq(lambda x: np.cos(x) * np.cosh(x) + 1.0, 1.5, 2.5)
    b = bl / L
    sig = (np.cosh(bl) + np.cos(bl)) / (np.sinh(bl) + np.sin(bl))

    def phi(x: Any) -> Any:
        return np.cosh(b * x) - np.cos(b * x) - sig * (np.sinh(b * x) - np.sin(b * x))

    def dphi(x: Any) -> Any:
        return b * (np.sinh(b * x) + np.sin(b * x) - sig * (np.cosh(b * x) - np.cos(b * x)))

    def d2phi(x: Any) -> Any:
        return b * b * (np.cosh(b * x) + np.cos(b * x) - sig * (np.sinh(b * x) + np.sin(b * x)))

    return b, phi, dphi, d2phi


def test_energy_shares_and_mode_names_against_the_analytic_mode() -> None:
    b, phi, dphi, d2phi = analytic_first_mode()
    root = scipy.integrate.quad(lambda x: d2phi(x) ** 2, 0, L / 2)[0]
    tip = scipy.integrate.quad(lambda x: d2phi(x) ** 2, L / 2, L)[0]
    share_root = root / (root + tip)
    assert 0.8 < share_root < 0.95
    crit = {"base_parts": ["root"], "tool_parts": ["tip"], "min_energy_share": 0.5}
    rig = build_rig(RigDescription.from_dict(cantilever(n_el=20, mode_criterion=crit)))
    m1 = rig.modes[0]
    np.testing.assert_allclose(m1.base_energy_share, share_root, rtol=1e-3)
    np.testing.assert_allclose(m1.tool_energy_share, 1 - share_root, rtol=1e-2)
    np.testing.assert_allclose(m1.base_energy_share + m1.tool_energy_share, 1.0, rtol=1e-12)
    assert m1.kind == "pitching" and rig.pitching_mode_index == 1
    # the tool mode is the lowest *other* mode with half its energy in the tip
    expected_tool = next(m.index for m in rig.modes[1:] if m.tool_energy_share >= 0.5)
    assert rig.tool_mode_index == expected_tool and rig.tool_mode is rig.modes[expected_tool - 1]
    assert [m.kind for m in rig.modes].count("tool_bending") == 1
    assert [m.kind for m in rig.modes].count("pitching") == 1
    assert all(m.kind == "other" for m in rig.modes if m.index not in (1, expected_tool))
    assert [m.index for m in rig.modes] == list(range(1, len(rig.modes) + 1))
    # a share above the root's: no mode is named pitching unless it has that much
    strict = dict(crit, min_energy_share=share_root + 0.02)
    rig2 = build_rig(RigDescription.from_dict(cantilever(n_el=20, mode_criterion=strict)))
    assert rig2.modes[0].kind != "pitching"
    assert all(m.base_energy_share >= share_root + 0.02 for m in rig2.modes if m.kind == "pitching")
    # the mode shape of Fig. 5.5: the analytic shape scaled to the tip
    shape = rig.mode_shapes(1)[0]
    x = shape.positions_m
    np.testing.assert_allclose(shape.deflection, phi(x) / phi(L), atol=1e-4)
    np.testing.assert_allclose(shape.slope_per_m, dphi(x) / phi(L), atol=1e-3 * abs(dphi(L) / phi(L)))
    assert shape.index == 1 and shape.omega_n_rad_s == rig.modes[0].omega_n_rad_s
    np.testing.assert_allclose(m1.omega_n_rad_s, b**2 * np.sqrt(EI / (RHO * B * H)), rtol=1e-4)
    assert shape.to_dict() == {"index": 1, "omega_n_rad_s": shape.omega_n_rad_s, "positions_m": x.tolist(),
                               "deflection": shape.deflection.tolist(), "slope_per_m": shape.slope_per_m.tolist()}


def test_mode_shapes_count() -> None:
    rig = build_rig(RigDescription.from_dict(cantilever(n_el=4)))
    assert [s.index for s in rig.mode_shapes(2)] == [1, 2]
    assert len(rig.mode_shapes(100)) == len(rig.modes) == 8
    with pytest.raises(InvalidParameterError) as err:
        rig.mode_shapes(0)
    assert err.value.field == "count"


def test_modal_damping_ratios_per_mode_and_rayleigh_in_nodal_coordinates() -> None:
    damping = {"type": "modal", "modes": [{"mode": 1, "zeta": 0.04}, {"mode": 3, "zeta": 0.02}],
               "other_zeta": 0.005}
    rig = build_rig(RigDescription.from_dict(cantilever(n_el=6, damping=damping)))
    np.testing.assert_allclose(rig.damping_ratios[:4], [0.04, 0.005, 0.02, 0.005], rtol=1e-8)
    np.testing.assert_allclose(rig.natural_frequencies_rad_s, rig.structural_omega_rad_s, rtol=1e-8)
    # undamped frequencies from (K, M) directly
    np.testing.assert_allclose(rig.structural_omega_rad_s, np.sqrt(scipy.linalg.eigh(rig.K, rig.M, eigvals_only=True)),
                               rtol=1e-9)
    bad = dict(damping, modes=[{"mode": 13, "zeta": 0.1}])
    with pytest.raises(InvalidParameterError) as err:
        build_rig(RigDescription.from_dict(cantilever(n_el=6, damping=bad)))
    assert err.value.field == "damping.modes"
    build_rig(RigDescription.from_dict(cantilever(n_el=6, damping=dict(damping, modes=[{"mode": 12, "zeta": 0.1}]))))
    ray = {"type": "rayleigh", "alpha_per_s": 3.0, "beta_s": 1e-6}
    rn = build_rig(RigDescription.from_dict(cantilever(n_el=6, damping=ray)), coordinates="nodal")
    w = rn.structural_omega_rad_s[:3]
    np.testing.assert_allclose(rn.damping_ratios[:3], 3.0 / (2 * w) + 1e-6 * w / 2, rtol=1e-6)
    assert rn.model.states[:2] == ("v_2", "theta_2") and rn.model.states[12:14] == ("dv_2", "dtheta_2")


def test_spring_support_adds_the_springs_to_the_base_dofs() -> None:
    sup = {"type": "springs", "k_translational_N_per_m": 3e5, "k_rotational_Nm_per_rad": 700.0}
    rig = build_rig(RigDescription.from_dict(cantilever(n_el=4, support=sup)))
    clamped = build_rig(RigDescription.from_dict(cantilever(n_el=4)))
    assert rig.kept_dofs.tolist() == list(range(10))
    np.testing.assert_allclose(rig.K[2:, 2:], clamped.K, rtol=1e-15)
    chain_K = RigDescription.from_dict(cantilever(n_el=4)).chain().assemble()[1].toarray()
    np.testing.assert_allclose(rig.K[0, 0], chain_K[0, 0] + 3e5, rtol=1e-15)
    np.testing.assert_allclose(rig.K[1, 1], chain_K[1, 1] + 700.0, rtol=1e-15)
    np.testing.assert_allclose(rig.K[0, 1], chain_K[0, 1], rtol=1e-15)
    # static tip compliance: the clamped beam's plus the springs' rigid-body parts
    g0 = direct_response(rig.model, 0.0).real[0, 0]
    np.testing.assert_allclose(g0, L**3 / (3 * EI) + 1 / 3e5 + L**2 / 700.0, rtol=1e-9)
    # on springs the base node may carry a sensor
    s = [{"output": "y_b", "position": {"node": 1}}]
    base = build_rig(RigDescription.from_dict(cantilever(n_el=4, support=sup, sensors=s)))
    np.testing.assert_allclose(direct_response(base.model, 0.0).real[0, 0], 1 / 3e5, rtol=1e-9)


def test_summary_and_mode_dicts() -> None:
    rig = build_rig(RigDescription.from_dict(small_rig_doc()))
    s = rig.summary()
    assert s["n_states"] == 42 and s["n_structural_states"] == 40 and s["n_controller_states"] == 2
    assert s["natural_frequencies_rad_s"] == [m.omega_n_rad_s for m in rig.modes]
    assert s["damping_ratios"] == [m.zeta for m in rig.modes]
    assert s["modes"] == [m.to_dict() for m in rig.modes]
    assert s["real_poles_per_s"] == rig.real_poles.tolist()
    assert (s["pitching_mode_index"], s["tool_mode_index"], s["kd_base_Ns_per_m"]) == (
        rig.pitching_mode_index, rig.tool_mode_index, 30.0)
    m = rig.modes[0]
    assert m.to_dict() == {"index": 1, "omega_n_rad_s": m.omega_n_rad_s, "zeta": m.zeta, "pole_real": m.pole.real,
                           "pole_imag": m.pole.imag, "kind": m.kind, "base_energy_share": m.base_energy_share,
                           "tool_energy_share": m.tool_energy_share}
    # modes from the eigenvalues of A directly: pairs with Im > 0 by |lambda|, zeta = -Re / |lambda|
    lam = np.linalg.eigvals(rig.model.A)
    osc = lam[lam.imag > 1e-9 * np.abs(lam).max()]
    osc = osc[np.argsort(np.abs(osc))]
    np.testing.assert_allclose([md.pole for md in rig.modes], osc, rtol=1e-9)
    np.testing.assert_allclose(rig.damping_ratios, -osc.real / np.abs(osc), rtol=1e-8)
    real = np.sort(lam[np.abs(lam.imag) <= 1e-9 * np.abs(lam).max()].real)
    np.testing.assert_allclose(rig.real_poles, real, rtol=1e-9)
    np.testing.assert_allclose(np.sort_complex(rig.eigenvalues), np.sort_complex(lam), rtol=1e-9)
    g = rig.frequency_response([100.0, 900.0], outputs=["y_t"], inputs=["w"])
    np.testing.assert_allclose(g[0, 0], [direct_response(rig.model, 1j * w)[1, 1] for w in (100.0, 900.0)],
                               rtol=1e-9)


# ----------------------------------------------------------------------------- the description


def test_defaults_of_a_minimal_document() -> None:
    desc = RigDescription.from_dict({
        "materials": {"m": {"E_Pa": 1.0, "density_kg_per_m3": 2.0}},
        "segments": [{"length_m": 1.0, "elements": 2.0, "material": "m", "section": {"area_m2": 1.0, "I_m4": 1.0}},
                     {"length_m": 1.0, "elements": 1, "material": "m", "section": {"area_m2": 1.0, "I_m4": 1.0}}],
        "actuators": [{"input": "u", "position": {"node": 2}, "ks_N_per_m": 0.0, "kp_N_per_m": 1.0,
                       "kd_Ns_per_m": 1.0}],
        "sensors": [{"output": "y", "position": {"node": 4}}],
    })
    assert (desc.name, desc.description, desc.assumptions) == ("rig", "", ())
    assert desc.support == Support("clamped", 0.0, 0.0)
    assert desc.damping == Damping("rayleigh", 0.0, 0.0, (), 0.0)
    assert [(s.part, s.symbol, s.elements) for s in desc.segments] == [("segment 0", "s0", 2), ("segment 1", "s1", 1)]
    assert isinstance(desc.segments[0].elements, int)
    a = desc.actuators[0]
    assert (a.name, a.controller, a.tau_D_s) == ("actuator 1", "pd", 0.0)
    assert desc.sensors[0].quantity == "displacement"
    assert desc.mode_criterion == ModeCriterion(("segment 0",), ("segment 1",), 0.5)
    assert desc.n_states() == 2 * 6
    doc = desc.to_dict()
    assert doc["units"] == SI_UNITS and doc["support"] == {"type": "clamped"}
    assert doc["damping"] == {"type": "rayleigh", "alpha_per_s": 0.0, "beta_s": 0.0}
    assert doc["mode_criterion"] == {"base_parts": ["segment 0"], "tool_parts": ["segment 1"], "min_energy_share": 0.5}
    assert RigDescription.from_dict(doc) == desc


def test_full_document_round_trip_and_chain_properties() -> None:
    doc = small_rig_doc(support={"type": "springs", "k_translational_N_per_m": 1e7, "k_rotational_Nm_per_rad": 1e4},
                        name="r2", description="d", assumptions=["a", "b"])
    desc = RigDescription.from_dict(doc)
    out = desc.to_dict()
    assert out["name"] == "r2" and out["description"] == "d" and out["assumptions"] == ["a", "b"]
    assert out["support"] == {"type": "springs", "k_translational_N_per_m": 1e7, "k_rotational_Nm_per_rad": 1e4}
    assert desc.support.type == "springs"
    assert out["damping"] == {"type": "modal", "modes": [{"mode": 1, "zeta": 0.02}], "other_zeta": 0.01}
    assert desc.damping.type == "modal"
    assert RigDescription.from_dict(doc_with("damping", {"alpha_per_s": 1.0})).damping.type == "rayleigh"
    assert out["materials"] == {"steel": {"E_Pa": 2.1e11, "density_kg_per_m3": 7850.0},
                                "al": {"E_Pa": 7.0e10, "density_kg_per_m3": 2700.0}}
    assert out["segments"][0] == {"part": "base", "symbol": "a", "length_m": 0.03, "elements": 3, "material": "al",
                                  "section": {"b_m": 0.003, "h_m": 0.03, "bending_side": "b"}}
    assert out["segments"][2]["section"] == {"area_m2": 4e-4, "I_m4": 2e-9}
    assert out["actuators"][1] == {"name": "a2", "input": "w", "position": {"node": 11}, "ks_N_per_m": 0.0,
                                   "controller": "cancelled", "kp_N_per_m": 0.0, "kd_Ns_per_m": 0.0, "tau_D_s": 2e-4}
    assert out["actuators"][0]["position"] == {"distance_m": 0.13}
    assert out["sensors"][2] == {"output": "dy_a", "position": {"distance_m": 0.13}, "quantity": "velocity"}
    assert RigDescription.from_dict(out) == desc
    assert desc.n_states() == 2 * 22 + 2
    chain = desc.chain()
    # EI and rho A per segment: the b side bends (I = h b^3 / 12), or I given
    np.testing.assert_allclose(chain.EI_Nm2[[0, 3, 7]], [7e10 * 0.03 * 0.003**3 / 12, 2.1e11 * 0.04**4 / 12,
                                                         2.1e11 * 2e-9], rtol=1e-14)
    np.testing.assert_allclose(chain.rhoA_kg_per_m[[0, 3, 7]], [2700 * 0.003 * 0.03, 7850 * 0.04**2, 7850 * 4e-4],
                               rtol=1e-14)
    assert desc.material("al").E_Pa == 7.0e10


def test_section_bending_side() -> None:
    b_side = Section.parse({"b_m": 0.002, "h_m": 0.03, "bending_side": "b"}, "s")
    h_side = Section.parse({"b_m": 0.002, "h_m": 0.03, "bending_side": "h"}, "s")
    assert b_side.area == h_side.area == pytest.approx(6e-5, rel=1e-15)
    assert b_side.second_moment == pytest.approx(0.03 * 0.002**3 / 12, rel=1e-15)
    assert h_side.second_moment == pytest.approx(0.002 * 0.03**3 / 12, rel=1e-15)
    assert Section.parse({"area_m2": 2.0, "I_m4": 3.0}, "s").area == 2.0
    with pytest.raises(RigDescriptionError) as err:
        Section.parse({"area_m2": 2.0}, "segments[0].section")
    assert err.value.field == "segments[0].section.I_m4"
    with pytest.raises(RigDescriptionError) as err:
        Section.parse({"area_m2": 2.0, "I_m4": 3.0, "b_m": 1.0}, "segments[0].section")
    assert err.value.field == "segments[0].section.b_m"


def test_materials_parse_with_a_note_and_refuse_other_fields() -> None:
    m = Material.parse("x", {"E_Pa": 5.0, "density_kg_per_m3": 6.0, "note": "n"})
    assert (m.name, m.E_Pa, m.density_kg_per_m3) == ("x", 5.0, 6.0)
    assert m.to_dict() == {"E_Pa": 5.0, "density_kg_per_m3": 6.0}
    with pytest.raises(RigDescriptionError) as err:
        Material.parse("x", {"E_Pa": 5.0, "density_kg_per_m3": 6.0, "nu": 0.3})
    assert err.value.field == "materials.x.nu"
    assert "allowed here" in str(err.value)
    with pytest.raises(RigDescriptionError) as err:
        Material.parse("x", [5.0])
    assert err.value.field == "materials.x"


def doc_with(path: str, value: Any) -> dict[str, Any]:
    doc = small_rig_doc()
    node: Any = doc
    toks = path.replace("]", "").replace("[", ".").split(".")
    for t in toks[:-1]:
        node = node[int(t)] if t.isdigit() else node[t]
    last = toks[-1]
    if value is DELETE:
        del node[int(last) if last.isdigit() else last]
    else:
        node[int(last) if last.isdigit() else last] = value
    return doc


DELETE = object()


@pytest.mark.parametrize("path, value, field", [
    ("materials.al.E_Pa", True, "materials.al.E_Pa"),
    ("materials.al.E_Pa", "7e10", "materials.al.E_Pa"),
    ("materials.al.E_Pa", float("nan"), "materials.al.E_Pa"),
    ("materials.al.E_Pa", float("inf"), "materials.al.E_Pa"),
    ("materials.al.E_Pa", 10**400, "materials.al.E_Pa"),
    ("materials.al.E_Pa", None, "materials.al.E_Pa"),
    ("materials.al.E_Pa", DELETE, "materials.al.E_Pa"),
    ("materials.al.density_kg_per_m3", 0, "materials.al.density_kg_per_m3"),
    ("materials", {}, "materials"),
    ("materials", [], "materials"),
    ("segments", {}, "segments"),
    ("segments.0.elements", True, "segments[0].elements"),
    ("segments.0.elements", "3", "segments[0].elements"),
    ("segments.0.elements", -2, "segments[0].elements"),
    ("segments.0.material", "", "segments[0].material"),
    ("segments.0.material", "   ", "segments[0].material"),
    ("segments.0.material", 3, "segments[0].material"),
    ("segments.0.part", "", "segments[0].part"),
    ("segments.0.section", 3, "segments[0].section"),
    ("segments.0", [], "segments[0]"),
    ("support", {"type": "springs", "k_translational_N_per_m": 1e7}, "support.k_rotational_Nm_per_rad"),
    ("support", {"type": "springs", "k_translational_N_per_m": 0.0, "k_rotational_Nm_per_rad": 1.0},
     "support.k_translational_N_per_m"),
    ("support", {"type": "pinned"}, "support.type"),
    ("support", {"type": "clamped", "k": 1}, "support.k"),
    ("support", "clamped", "support"),
    ("damping", {"type": "rayleigh", "alpha_per_s": -1.0}, "damping.alpha_per_s"),
    ("damping", {"type": "rayleigh", "beta_s": -1e-9}, "damping.beta_s"),
    ("damping", {"type": "rayleigh", "modes": []}, "damping.modes"),
    ("damping", {"type": "viscous"}, "damping.type"),
    ("damping", {"type": "modal", "modes": [{"mode": 0, "zeta": 0.1}]}, "damping.modes[0].mode"),
    ("damping", {"type": "modal", "modes": [{"mode": True, "zeta": 0.1}]}, "damping.modes[0].mode"),
    ("damping", {"type": "modal", "modes": [{"mode": 1.0, "zeta": 0.1}]}, "damping.modes[0].mode"),
    ("damping", {"type": "modal", "modes": [{"mode": 1, "zeta": 0.1}, {"mode": 2, "zeta": -0.1}]},
     "damping.modes[1].zeta"),
    ("damping", {"type": "modal", "modes": [{"mode": 1, "zeta": 0.1, "x": 1}]}, "damping.modes[0].x"),
    ("damping", {"type": "modal", "modes": [3]}, "damping.modes[0]"),
    ("damping", {"type": "modal", "modes": {"mode": 1}}, "damping.modes"),
    ("damping", {"type": "modal", "other_zeta": -0.01}, "damping.other_zeta"),
    ("damping", {"type": "modal", "alpha_per_s": 1.0}, "damping.alpha_per_s"),
    ("actuators", [], "actuators"),
    ("actuators", {}, "actuators"),
    ("actuators.0.controller", "pid", "actuators[0].controller"),
    ("actuators.0.input", DELETE, "actuators[0].input"),
    ("actuators.0.kp_N_per_m", DELETE, "actuators[0].kp_N_per_m"),
    ("actuators.0.kd_Ns_per_m", DELETE, "actuators[0].kd_Ns_per_m"),
    ("actuators.0.tau_D_s", -1e-4, "actuators[0].tau_D_s"),
    ("actuators.0.ks_N_per_m", -1.0, "actuators[0].ks_N_per_m"),
    ("actuators.0.gain", 1.0, "actuators[0].gain"),
    ("actuators.0.position", {"node": 2, "distance_m": 0.1}, "actuators[0].position"),
    ("actuators.0.position", {}, "actuators[0].position"),
    ("actuators.0.position", {"node": True}, "actuators[0].position.node"),
    ("actuators.0.position", {"node": 2.0}, "actuators[0].position.node"),
    ("actuators.0.position", {"node": 0}, "actuators[0].position.node"),
    ("actuators.0.position", {"node": 2, "x": 1}, "actuators[0].position.x"),
    ("actuators.0.position", {"distance_m": 0.28 * (1 + 1e-9)}, "actuators[0].position.distance_m"),
    ("actuators.0.position", {"distance_m": 0.0}, "actuators[0].position"),
    ("actuators.0.position", None, "actuators[0].position"),
    ("sensors", [], "sensors"),
    ("sensors", "y", "sensors"),
    ("sensors.0.quantity", "acceleration", "sensors[0].quantity"),
    ("sensors.0.output", DELETE, "sensors[0].output"),
    ("sensors.0.gain", 2.0, "sensors[0].gain"),
    ("sensors.3.output", "y_t", "sensors[3].output"),
    ("mode_criterion", {"base_parts": "base"}, "mode_criterion.base_parts"),
    ("mode_criterion", {"tool_parts": ["tool", 3]}, "mode_criterion.tool_parts"),
    ("mode_criterion", {"tool_parts": ["tool", "shank"]}, "mode_criterion.tool_parts[1]"),
    ("mode_criterion", {"base_parts": ["hub"]}, "mode_criterion.base_parts[0]"),
    ("mode_criterion", {"min_energy_share": 0.0}, "mode_criterion.min_energy_share"),
    ("mode_criterion", {"min_energy_share": 1.0000001}, "mode_criterion.min_energy_share"),
    ("mode_criterion", {"share": 0.5}, "mode_criterion.share"),
    ("mode_criterion", [], "mode_criterion"),
    ("units", {"length": "m", "force": "N"}, "units"),
    ("units", "SI", "units"),
    ("name", "", "name"),
    ("name", 3, "name"),
    ("description", 3, "description"),
    ("assumptions", "one", "assumptions"),
    ("assumptions", ["one", 2], "assumptions"),
    ("colour", "red", "colour"),
    ("damping", "modal", "damping"),
    ("actuators.0", 3, "actuators[0]"),
    ("actuators.0.name", "", "actuators[0].name"),
    ("actuators.0.kp_N_per_m", -1.0, "actuators[0].kp_N_per_m"),
    ("actuators.0.kd_Ns_per_m", -1e-9, "actuators[0].kd_Ns_per_m"),
    ("actuators.0.position", {"distance_m": "0.1"}, "actuators[0].position.distance_m"),
    ("sensors.0", 3, "sensors[0]"),
    ("sensors.1.position", {"node": 99}, "sensors[1].position.node"),
    ("materials.al.E_Pa", 0.0, "materials.al.E_Pa"),
    ("segments.0.section", {"I_m4": 1e-9}, "segments[0].section.area_m2"),
    ("segments.0.section", {"area_m2": -1.0, "I_m4": 1e-9}, "segments[0].section.area_m2"),
    ("segments.0.section", {"area_m2": 1e-4, "I_m4": 0.0}, "segments[0].section.I_m4"),
    ("segments.0.section", {"b_m": 0.0, "h_m": 0.01, "bending_side": "b"}, "segments[0].section.b_m"),
    ("segments.0.section", {"b_m": 0.01, "h_m": -0.01, "bending_side": "b"}, "segments[0].section.h_m"),
    ("segments.0.section", {"b_m": 0.01, "h_m": 0.01, "bending_side": "b", "t": 1}, "segments[0].section.t"),
    ("segments.0.colour", "red", "segments[0].colour"),
    ("segments.1.length_m", 0.0, "segments[1].length_m"),
    ("segments.0.symbol", "", "segments[0].symbol"),
    ("support", {"type": "springs", "k_translational_N_per_m": 1.0, "k_rotational_Nm_per_rad": 0.0},
     "support.k_rotational_Nm_per_rad"),
])
def test_bad_documents_name_the_field(path: str, value: Any, field: str) -> None:
    err = refused(doc_with(path, value), field)
    assert err.code == "InvalidRigDescription" and isinstance(err, InvalidParameterError)
    assert str(err)  # a message for the user


def test_a_document_that_is_not_an_object() -> None:
    refused([1, 2], None)
    refused("rig", None)


@pytest.mark.parametrize("path, value", [
    ("units", {"length": "m", "force": "N", "time": "s"}),
    ("actuators.0.position", {"distance_m": 0.28}),
    ("actuators.0.position", {"node": 11}),
    ("mode_criterion", {"min_energy_share": 1.0}),
    ("mode_criterion", {"base_parts": ["base", "body"], "tool_parts": []}),
    ("damping", {"type": "rayleigh", "alpha_per_s": 0.0, "beta_s": 0.0}),
    ("damping", {"type": "modal", "other_zeta": 0.0, "modes": [{"mode": 1, "zeta": 0.0}]}),
    ("actuators.0.tau_D_s", 0),
    ("segments.0.note", "x"),
    ("actuators.0.note", "x"),
    ("sensors.0.note", "x"),
    ("materials.al.E_Pa", 7 * 10**10),
    ("segments.0.elements", 3.0),
    ("damping", {"alpha_per_s": 1.0}),
])
def test_boundary_documents_are_accepted(path: str, value: Any) -> None:
    desc = RigDescription.from_dict(doc_with(path, value))
    assert RigDescription.from_dict(desc.to_dict()) == desc


def test_messages_say_what_is_wrong() -> None:
    assert "needs at least 1 entry" in str(refused(doc_with("sensors", []), "sensors"))
    assert "is required" in str(refused(doc_with("materials.al.E_Pa", DELETE), "materials.al.E_Pa"))
    assert "must be positive, got 0" in str(refused(doc_with("materials.al.density_kg_per_m3", 0),
                                                    "materials.al.density_kg_per_m3"))
    assert "must be >= 0, got -1" in str(refused(doc_with("actuators.0.ks_N_per_m", -1.0),
                                                 "actuators[0].ks_N_per_m"))
    assert "must be finite" in str(refused(doc_with("materials.al.E_Pa", 10**400), "materials.al.E_Pa"))
    assert "'u' is used by two actuators" in str(refused(doc_with("actuators.1.input", "u"), "actuators[1].input"))
    assert "'y_t' is used by two sensors" in str(refused(doc_with("sensors.3.output", "y_t"), "sensors[3].output"))
    assert "outside the structure (nodes 1 to 11)" in str(
        refused(doc_with("actuators.0.position", {"node": 12}), "actuators[0].position.node"))
    assert "clamped base" in str(refused(doc_with("actuators.0.position", {"node": 1}), "actuators[0].position"))
    assert "exactly one of node or distance_m" in str(refused(doc_with("actuators.0.position", {}),
                                                              "actuators[0].position"))
    assert "SI units" in str(refused(doc_with("units", {"length": "mm"}), "units"))
    assert "is outside the structure (0 to 0.28 m)" in str(
        refused(doc_with("actuators.0.position", {"distance_m": -0.01}), "actuators[0].position.distance_m"))


def test_list_field_with_more_than_one_required() -> None:
    from app.engine.structure.rig import _list

    with pytest.raises(RigDescriptionError) as err:
        _list({"x": [1]}, "x", "p", min_len=2)
    assert err.value.field == "p.x" and "needs at least 2 entries" in str(err.value)
    assert _list({}, "x", "") == []


def test_parts_parse_on_their_own() -> None:
    def pos(raw: object, path: str) -> Position:
        return Position.parse(raw, path, 11, 0.28, True)

    a = Actuator.parse({"input": "w", "position": {"node": 2}, "controller": "cancelled"}, 4, pos)
    assert (a.name, a.ks_N_per_m, a.kp_N_per_m, a.kd_Ns_per_m, a.tau_D_s) == ("actuator 5", 0.0, 0.0, 0.0, 0.0)
    s = Sensor.parse({"output": "v", "position": {"distance_m": 0.1}, "quantity": "velocity"}, 0, pos)
    assert s.to_dict() == {"output": "v", "position": {"distance_m": 0.1}, "quantity": "velocity"}
    assert Position.parse({"node": 1}, "p", 5, 1.0, clamped=False).node == 1
    assert Position.parse({"distance_m": 0.0}, "p", 5, 1.0, clamped=False).distance_m == 0.0
    assert Position.parse({"distance_m": 1.0 + 5e-13}, "p", 5, 1.0, clamped=True).distance_m == 1.0 + 5e-13
    with pytest.raises(RigDescriptionError):
        Position.parse({"distance_m": 1.0 + 5e-12}, "p", 5, 1.0, clamped=True)
    with pytest.raises(RigDescriptionError) as err:
        Position.parse({"distance_m": -1e-300}, "p", 5, 1.0, clamped=False)
    assert err.value.field == "p.distance_m"
    seg = Segment.parse({"length_m": 1.0, "elements": 2, "material": "m", "section": {"area_m2": 1.0, "I_m4": 1.0}},
                        7, ["m"])
    assert (seg.part, seg.symbol) == ("segment 7", "s7")
    with pytest.raises(RigDescriptionError) as err:
        Segment.parse({"length_m": 1.0, "elements": 2, "material": "q", "section": {}}, 7, ["m"])
    assert err.value.field == "segments[7].material" and "'q' is not among the materials ['m']" in str(err.value)
    with pytest.raises(RigDescriptionError) as err:
        Segment.parse({"length_m": 1.0, "elements": 2.5, "material": "m", "section": {}}, 7, ["m"])
    assert "must be a positive whole number, got 2.5" in str(err.value)
    crit = ModeCriterion.parse({}, ["a", "b", "c"])
    assert crit == ModeCriterion(("a",), ("c",), 0.5)
    assert ModeCriterion.parse({"base_parts": ("a", "b")}, ["a", "b"]).base_parts == ("a", "b")
    assert Damping.parse({"type": "modal"}).to_dict() == {"type": "modal", "modes": [], "other_zeta": 0.0}
    assert Support.parse({}).to_dict() == {"type": "clamped"}


# ----------------------------------------------------------------------------- parameter paths, presets


def test_parameter_paths() -> None:
    desc = RigDescription.from_dict(small_rig_doc())
    assert get_parameter(desc, "segments[2].section.I_m4") == 2e-9
    assert get_parameter(desc, "actuators[1].position.node") == 11
    assert get_parameter(desc, "sensors[0]")["output"] == "y_a"
    for path in ["", "segments[9].length_m", "segments.x", "actuators[0].kd_Ns_per_m.x", "nope", "a b",
                 "segments[0]x", "[0]"]:
        with pytest.raises(InvalidParameterError) as err:
            get_parameter(desc, path)
        assert err.value.field == (path or "parameters")
    with pytest.raises(InvalidParameterError) as err:
        get_parameter(desc, None)  # type: ignore[arg-type]
    assert err.value.field == "parameters"
    new = with_parameters(desc, {"actuators[0].kd_Ns_per_m": np.float64(44.0), "segments[1].elements": np.int64(5)})
    assert new.actuators[0].kd_Ns_per_m == 44.0 and new.segments[1].elements == 5
    assert type(get_parameter(new, "actuators[0].kd_Ns_per_m")) is float
    same = with_parameters(desc, {})
    assert same == desc and same is not desc
    for path in ["segments[3]", "segments[0].section.b_m.x", "segments.length_m", "segments[0][1]",
                 "actuators[0].gain", "materials.steel[0]", "damping.modes[1]", "x.y"]:
        with pytest.raises(InvalidParameterError) as err:
            with_parameters(desc, {path: 1.0})
        assert err.value.field == path, path
    two = with_parameters(desc, {"damping.modes[0]": {"mode": 2, "zeta": 0.03}})
    assert two.damping.modes == ((2, 0.03),)


def test_presets() -> None:
    presets = list_presets()
    seed = next(p for p in presets if p["name"] == "seed-rig")
    assert seed["description"].startswith("Seed rig of Table 5.1")
    assert all(set(p) == {"name", "description"} for p in presets)
    assert [p["name"] for p in presets] == sorted(p["name"] for p in presets)
    desc = load_preset("seed-rig")
    assert desc.name == "seed-rig" and len(desc.segments) > 3
    with pytest.raises(InvalidParameterError) as err:
        load_preset("seed-rig.json")
    assert err.value.field == "preset" and "seed-rig" in str(err.value)


@pytest.mark.parametrize("pd_first", [True, False])
def test_filtered_pd_loop_equals_the_feedback_algebra_in_either_actuator_order(pd_first: bool) -> None:
    # eq. (5.7): U = -(K_P + K_D s / (tau s + 1)) Y, with both actuators filtered; the PD
    # actuator first or second (its filter state is then the second one)
    doc = small_rig_doc()
    if not pd_first:
        doc["actuators"] = doc["actuators"][::-1]
    desc = RigDescription.from_dict(doc)
    ipd = 0 if pd_first else 1
    a = desc.actuators[ipd]
    bare = copy.deepcopy(doc)
    bare["actuators"][ipd].update({"ks_N_per_m": 0.0, "kp_N_per_m": 0.0, "kd_Ns_per_m": 0.0, "tau_D_s": 0.0})
    bare["actuators"][1 - ipd]["tau_D_s"] = 0.0
    P = build_rig(RigDescription.from_dict(bare)).model
    rig = build_rig(desc)
    assert rig.model.n_states == P.n_states + 2
    assert rig.model.states[-2:] == tuple(f"x_pd_{x.input}" for x in desc.actuators)
    for s in [5j, 300j, 2000j, 1e4j, -3.0 + 700j]:
        g = direct_response(P, s)  # rows y_a, y_t, dy_a, dy_t; columns in actuator order
        k = a.ks_N_per_m - a.kp_N_per_m - a.kd_Ns_per_m * s / (a.tau_D_s * s + 1.0)
        ya = g[0, :] / (1.0 - g[0, ipd] * k)
        yt = g[1, :] + g[1, ipd] * k * ya
        np.testing.assert_allclose(direct_response(rig.model, s), np.vstack([ya, yt, s * ya, s * yt]), rtol=1e-9)
    if pd_first:
        A0, A1 = rig.kd_affine()
        np.testing.assert_array_equal(A0 + a.kd_Ns_per_m * A1, rig.model.A)


def test_with_kd_keeps_the_channels_and_states() -> None:
    rig = build_rig(RigDescription.from_dict(small_rig_doc()))
    m = rig.with_kd(75.0)
    assert (m.inputs, m.outputs, dict(m.units), m.states) == (rig.model.inputs, rig.model.outputs,
                                                              dict(rig.model.units), rig.model.states)
    np.testing.assert_array_equal(m.B, rig.model.B)
    np.testing.assert_array_equal(m.C, rig.model.C)
    assert rig.mode_shapes()[-1].index == 3 and len(rig.mode_shapes()) == 3


def test_pd_spring_energy_counts_with_the_base() -> None:
    # a PD actuator with K_P - k_s = 4e4 N/m and no K_D: a spring at 0.2 m. The pitching share
    # of mode 1 = (strain energy in the root + 1/2 (K_P - k_s) y^2) / (all strain energy + that),
    # computed here from the mode shape by the element stiffness matrices
    acts = [{"input": "u", "position": {"distance_m": 0.2}, "ks_N_per_m": 1e4, "kp_N_per_m": 5e4,
             "kd_Ns_per_m": 0.0}, {"input": "w", "position": {"distance_m": L}, "controller": "cancelled"}]
    crit = {"base_parts": ["root"], "tool_parts": ["tip"]}
    doc = cantilever(n_el=10, actuators=acts, mode_criterion=crit, damping={"type": "modal", "other_zeta": 1e-5})
    desc = RigDescription.from_dict(doc)
    rig = build_rig(desc)
    chain = desc.chain()
    for shape, mode in zip(rig.mode_shapes(3), rig.modes[:3], strict=True):
        xi = np.column_stack([shape.deflection, shape.slope_per_m]).ravel()
        e = chain.element_strain_energy(xi)
        spring = 0.5 * 4e4 * float(chain.shape_vector(0.2) @ xi) ** 2
        root = e[chain.segment_of_element == 0].sum()
        np.testing.assert_allclose(mode.base_energy_share, (root + spring) / (e.sum() + spring), rtol=1e-4)
        np.testing.assert_allclose(mode.tool_energy_share, e[chain.segment_of_element == 1].sum() /
                                   (e.sum() + spring), rtol=1e-4)


def test_a_path_must_start_with_a_name() -> None:
    # "]" cannot be part of a name: a path starting with it is malformed (a leading "." is
    # the only separator allowed before the first name)
    desc = RigDescription.from_dict(small_rig_doc())
    assert get_parameter(desc, ".materials.steel.E_Pa") == 2.1e11
    for path in ["]materials.steel.E_Pa", "]segments[0].length_m"]:
        with pytest.raises(InvalidParameterError) as err:
            get_parameter(desc, path)
        assert err.value.field == path


def test_modal_and_nodal_builds_name_and_share_the_same_modes() -> None:
    doc = small_rig_doc()
    doc["actuators"][0]["tau_D_s"] = 0.0  # an unfiltered derivative: the velocity rows enter A
    desc = RigDescription.from_dict(doc)
    m, n = build_rig(desc, "modal"), build_rig(desc, "nodal")
    assert m.model.states[:2] == ("omega_eta_1", "omega_eta_2") and m.model.states[20:22] == ("deta_1", "deta_2")
    assert m.model.states[-1] == "x_pd_w" and n.model.states[0] == "v_2"
    for s in (10j, 800j, 5e3j):
        np.testing.assert_allclose(direct_response(n.model, s), direct_response(m.model, s), rtol=1e-6)
    # the same modes, energy shares and kinds from either coordinate system
    np.testing.assert_allclose([x.base_energy_share for x in n.modes[:4]], [x.base_energy_share for x in m.modes[:4]],
                               rtol=1e-5)
    np.testing.assert_allclose([x.tool_energy_share for x in n.modes[:4]], [x.tool_energy_share for x in m.modes[:4]],
                               rtol=1e-5, atol=1e-9)
    assert [x.kind for x in n.modes] == [x.kind for x in m.modes]
    for a, b in zip(n.mode_shapes(3), m.mode_shapes(3), strict=True):
        np.testing.assert_allclose(a.deflection, b.deflection, atol=1e-6)


def test_a_share_of_exactly_the_minimum_counts() -> None:
    # one part that is both base and tool: every mode has shares of exactly 1
    doc = cantilever(n_el=4)
    doc["segments"] = [dict(doc["segments"][0], part="all", length_m=L, elements=4)]
    doc["mode_criterion"] = {"base_parts": ["all"], "tool_parts": ["all"], "min_energy_share": 1.0}
    rig = build_rig(RigDescription.from_dict(doc))
    assert [m.kind for m in rig.modes[:3]] == ["pitching", "tool_bending", "other"]
    assert rig.modes[0].base_energy_share == 1.0 and rig.modes[1].tool_energy_share == 1.0


def test_two_pd_loops_equal_the_matrix_feedback_algebra() -> None:
    # both actuators under filtered PD: f = u + K(s) y at the two actuators, y = G f, so
    # y = (I - G K)^-1 G u with K = diag(k_s - K_P - K_D s / (tau s + 1)) (eqs. 5.5, 5.7)
    doc = small_rig_doc()
    doc["actuators"][1].update({"controller": "pd", "ks_N_per_m": 3e3, "kp_N_per_m": 1e4, "kd_Ns_per_m": 5.0})
    desc = RigDescription.from_dict(doc)
    bare = copy.deepcopy(doc)
    for a in bare["actuators"]:
        a.update({"ks_N_per_m": 0.0, "kp_N_per_m": 0.0, "kd_Ns_per_m": 0.0, "tau_D_s": 0.0})
    P = build_rig(RigDescription.from_dict(bare)).model
    rig = build_rig(desc)
    assert rig.description is desc
    for s in [5j, 300j, 2000j, 1e4j, -3.0 + 700j]:
        g = direct_response(P, s)[:2]  # y_a, y_t (at actuators 1 and 2) per u, w
        K = np.diag([a.ks_N_per_m - a.kp_N_per_m - a.kd_Ns_per_m * s / (a.tau_D_s * s + 1.0) for a in desc.actuators])
        y = np.linalg.solve(np.eye(2) - g @ K, g)
        np.testing.assert_allclose(direct_response(rig.model, s), np.vstack([y, s * y]), rtol=1e-9)


def test_no_mode_meets_a_strict_criterion() -> None:
    doc = cantilever(n_el=4, mode_criterion={"base_parts": ["tip"], "tool_parts": ["tip"], "min_energy_share": 0.999})
    rig = build_rig(RigDescription.from_dict(doc))
    assert rig.tool_mode_index is None and rig.tool_mode is None and rig.pitching_mode_index is None
    assert {m.kind for m in rig.modes} == {"other"}
