"""Each rig part parses itself; the description counts its closed-loop states without building."""

from __future__ import annotations

import pytest

from app.engine.structure.rig import (
    Actuator,
    Damping,
    Position,
    RigDescription,
    RigDescriptionError,
    Section,
    Support,
    build_rig,
    load_preset,
)
from tests.helpers import small_rig_doc

SPRINGS = {"type": "springs", "k_translational_N_per_m": 1e7, "k_rotational_Nm_per_rad": 1e4}


@pytest.mark.parametrize("over", [
    {},
    {"support": SPRINGS},
    {"actuators": [dict(small_rig_doc()["actuators"][0], tau_D_s=0.0), small_rig_doc()["actuators"][1]]},
], ids=["clamped, two filters", "base springs", "one unfiltered derivative"])
def test_the_counted_states_are_the_built_states(over: dict) -> None:
    desc = RigDescription.from_dict(small_rig_doc(**over))
    # 10 elements: 11 nodes x 2 dofs, less 2 when clamped; x 2 for velocities; + 1 per filter
    nodes, filters = 11, sum(1 for a in desc.actuators if a.tau_D_s > 0)
    dofs = 2 * nodes - (2 if desc.support.type == "clamped" else 0)
    assert desc.n_states() == 2 * dofs + filters == build_rig(desc).model.n_states


def test_the_seed_rig_counts_186_states() -> None:
    # the source's 186 states (section 5.2)
    assert load_preset("seed-rig").n_states() == 186


def test_parts_parse_themselves_and_name_the_field() -> None:
    assert Section.parse({"area_m2": 1e-4, "I_m4": 2e-9}, "s").second_moment == 2e-9
    assert Support.parse(SPRINGS).k_rotational_Nm_per_rad == 1e4
    assert Damping.parse({"type": "modal", "modes": [{"mode": 2, "zeta": 0.05}]}).modes == ((2, 0.05),)
    assert Position.parse({"node": 3}, "p", n_nodes=5, total_length_m=1.0, clamped=True).node == 3
    with pytest.raises(RigDescriptionError) as exc:
        Position.parse({"distance_m": 0.0}, "actuators[0].position", n_nodes=5, total_length_m=1.0, clamped=True)
    assert exc.value.field == "actuators[0].position"
    with pytest.raises(RigDescriptionError) as exc:
        Section.parse({"b_m": 0.01, "h_m": 0.02, "bending_side": "x"}, "segments[1].section")
    assert exc.value.field == "segments[1].section.bending_side"

    def pos(raw: object, path: str) -> Position:
        return Position.parse(raw, path, 11, 0.28, True)

    with pytest.raises(RigDescriptionError) as exc:
        Actuator.parse({"input": "u", "position": {"node": 2}}, 0, pos)
    assert exc.value.field == "actuators[0].ks_N_per_m"  # a PD actuator needs its gains
