"""Issue 5's closed-loop targets for the NNMPC on its default model, against the ideal NMPC.

Slow (the control model takes about 10 CPU s to fit); CI runs it. Solve times are measured by
``cstrctl bench`` / ``benchmarks/bench_controllers.py``, not here.
"""


import numpy as np
import pytest

from cstrctl import CSTR
from cstrctl.controllers import NNMPC, IdealNMPC, NMPCConfig, NNMPCConfig
from cstrctl.simulation import run_closed_loop, scenario

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("name", ["steps", "matlab-demo"])
def test_nnmpc_is_close_to_the_ideal_nmpc(control_model, name):
    plant = CSTR()
    sc = scenario(name)
    nnmpc = run_closed_loop(plant, NNMPC(control_model, NNMPCConfig()), sc)
    ideal = run_closed_loop(plant, IdealNMPC(plant, NMPCConfig()), sc)
    m, best = nnmpc.metrics(), ideal.metrics()
    assert m.iae <= 1.02 * best.iae
    assert m.tv_u <= 1.15 * best.tv_u  # no chatter
    assert 0.0 <= nnmpc.u.min() and nnmpc.u.max() <= 4.0
    assert nnmpc.n_failed == 0
    peak = plant.peak().Cb
    for seg, seg_best in zip(m.segments, best.segments, strict=True):
        reachable = seg.setpoint <= peak and plant.inputs_for_concentration(seg.setpoint)
        # where the ideal controller settles, the NNMPC must too (offset below 0.01)
        if reachable and abs(seg_best.offset) < 0.01:
            assert abs(seg.offset) < 0.01, (seg.setpoint, seg.offset)
    assert np.isfinite(m.iae)
