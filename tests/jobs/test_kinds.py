"""Job kinds: validation of params before anything runs."""

from __future__ import annotations

import numpy as np
import pytest

from app.engine.core.errors import InvalidParameterError
from app.engine.stability.delay import single_mode
from app.engine.structure.rig import RigDescription, build_rig, load_preset
from app.jobs.kinds import milling_work, robust_work, sweep_work
from tests.helpers import small_rig_doc

MILLING = {"teeth": 2, "K_t_N_per_mm2": 600.0, "K_r": 0.3, "radial_immersion": 0.05, "mode": "down",
           "x_channel": {"output": "y_t", "input": "w"}}


def test_a_milling_chart_of_the_full_fe_model_is_refused_up_front():
    fe = build_rig(load_preset("seed-rig")).model  # 186 states, modes up to 1e8 rad/s: 512 steps
    slot = {**MILLING, "radial_immersion": 1.0, "y_channel": {"output": "y_a", "input": "u"}}
    with pytest.raises(InvalidParameterError) as e:  # 186 + 2 x 512 rows
        milling_work(fe, {"milling": slot, "spindle_speed_rpm": [3000, 9000], "points": 5})
    assert e.value.field == "params.model_id" and "reduce the model" in str(e.value)


@pytest.mark.parametrize("params,field", [
    ({"milling": {**MILLING, "x_channel": {"output": "nope", "input": "F"}}}, "params.milling.x_channel.output"),
    ({"milling": MILLING, "spindle_speed_rpm": [5000]}, "params.spindle_speed_rpm"),
    ({"milling": MILLING, "grid_depths": [-1.0]}, "params.grid_depths"),
])
def test_milling_params(params, field):
    sys = single_mode(0.04, 5800.0, 0.01, output="y_t", input="w")
    base = {"spindle_speed_rpm": [5000, 6000], "points": 3}
    with pytest.raises(InvalidParameterError) as e:
        milling_work(sys, {**base, **params})
    assert e.value.field == field


def test_rig_params():
    desc = RigDescription.from_dict(small_rig_doc())
    with pytest.raises(InvalidParameterError) as e:
        robust_work(desc, {"parameters": {"sensors[0].quantity": {"dist": "normal", "mean": 1, "std": 1}}})
    assert e.value.field == "params.parameters.sensors[0].quantity"  # not a number
    with pytest.raises(InvalidParameterError) as e:
        sweep_work(desc, {"axes": [{"path": "actuators[0].kd_Ns_per_m", "values": [1.0]},
                                   {"path": "actuators[0].kd_Ns_per_m", "values": [2.0]}]})
    assert e.value.field == "params.axes"
    w = sweep_work(desc, {"axes": [{"path": "actuators[0].kd_Ns_per_m", "min": 10, "max": 30, "points": 3}]})
    assert w.size == 3 and w.problem.axes[0] == pytest.approx((10.0, 20.0, 30.0))
    assert np.isfinite(w.run_chunk(0, 1)[0].b_max)
