"""The NNMPC against the ideal NMPC on your own plant (slow: one control model per plant).

README's own-plant example (``[plant] Cb1 = 26.0, k1 = 1.2, w2 = 0.12`` with its MPC,
model and data settings) and three other parameter sets with the same settings: the run's
control model is fitted as ``cstrctl run`` fits it, and the NNMPC and the ideal NMPC run
the named scenarios the example runs (``steps``, ``near-peak``), placed inside each
plant's reachable range. Target (issue 12, item 5): the NNMPC within 2 % of the ideal's
IAE with no failed step. Where it is missed today the case is a strict xfail carrying the
measured numbers, so a fix shows up as an unexpected pass.
"""

import pathlib
import re
import tomllib

import pytest

from cstrctl.plant import CSTR
from cstrctl.simulation import run_closed_loop
from cstrctl.workflow import RunConfig, stages

pytestmark = pytest.mark.slow

ROOT = pathlib.Path(__file__).resolve().parent.parent
#: README's own-plant example, as the README writes it.
README_TABLE = next(tomllib.loads(block) for block in re.findall(
    r"```toml\n(.*?)```", (ROOT / "README.md").read_text(), re.S) if "Cb1 = 26.0" in block)
#: The plants: README's and three other parameter sets (every other setting README's).
PLANTS = {"readme": README_TABLE["plant"],
          "p2": {"Cb1": 24.0, "k1": 0.9, "w2": 0.09},
          "p3": {"Cb1": 25.5, "k2": 1.1, "Cb2": 0.2},
          "p4": {"Cb1": 25.4, "k1": 1.1, "w2": 0.11}}
#: Relative IAE allowed over the ideal NMPC.
TOLERANCE = 0.02


def _miss(text):
    return pytest.mark.xfail(strict=True, reason=f"measured: {text}")


#: Measured misses (NNMPC IAE / ideal NMPC IAE, failed NNMPC steps), 2026-12-16.
MISSES = {
    ("readme", "steps"): "47.89 / 46.81 = +2.3 %, 0 failed (the 21.90 segment, 0.17 below "
                         "the peak: 4.67 vs 3.97; every other segment within 1 %)",
    ("readme", "near-peak"): "1.448 / 0.448 (x3.2), 0 failed; README's settings on the "
                             "default plant give x5.4 too: the NNMPC near the peak",
    ("p2", "steps"): "46.77 / 45.81 = +2.1 %, 2 failed",
    ("p2", "near-peak"): "5.67 / 0.44 (x13), 41 failed (input dropped to 0 near the peak)",
    ("p3", "steps"): "148.5 / 60.0 (x2.5), 0 failed; lost on the steps down (to 19.28: "
                     "69.7 vs 24.4, to 20.84: 41.2 vs 9.2); the literal presets gave "
                     "41.5 / 39.2 with 1 failed",
    ("p3", "near-peak"): "49.2 / 0.51 (x97), 6 failed",
    ("p4", "near-peak"): "1.260 / 0.446 (x2.8), 0 failed",
}
CASES = [pytest.param(plant, name, id=f"{plant}-{name}",
                      marks=[_miss(MISSES[plant, name])] if (plant, name) in MISSES else [])
         for plant in PLANTS for name in README_TABLE["scenarios"]["names"]]


@pytest.fixture(scope="module")
def fitted():
    """``{plant: (config, plant, controllers)}``, each control model fitted once."""
    cache = {}

    def get(name):
        if name not in cache:
            config = RunConfig.from_dict({**README_TABLE, "plant": PLANTS[name]})
            plant = CSTR(config.plant)
            train, _ = stages.model_records(config, "control",
                                            stages.make_record(config, "data"))
            model = stages.fit_model(config, "control", train)
            cache[name] = (config, plant,
                           stages.make_controllers(config, plant, {"control": model}))
        return cache[name]

    return get


@pytest.mark.parametrize("plant_name, scenario_name", CASES)
def test_nnmpc_within_two_percent_of_the_ideal_nmpc(fitted, plant_name, scenario_name):
    config, plant, factories = fitted(plant_name)
    sc = stages.make_scenarios(config, plant)[scenario_name]
    assert sc.reachable(plant).all()
    nnmpc = run_closed_loop(plant, factories["nnmpc"](), sc).metrics()
    ideal = run_closed_loop(plant, factories["nmpc"](), sc).metrics()
    assert ideal.n_failed == 0
    assert nnmpc.n_failed == 0, f"{nnmpc.n_failed} failed NNMPC steps"
    assert nnmpc.iae <= (1 + TOLERANCE) * ideal.iae, (nnmpc.iae, ideal.iae)


def test_readme_plant_steps_no_longer_fail(fitted):
    """What the placed references fixed (not the target): before, `steps` kept 21.4764
    on a plant resting at 21.82 and the NNMPC failed 15 steps at IAE 48.2 vs 38.9."""
    config, plant, factories = fitted("readme")
    for name in README_TABLE["scenarios"]["names"]:
        sc = stages.make_scenarios(config, plant)[name]
        nnmpc = run_closed_loop(plant, factories["nnmpc"](), sc).metrics()
        ideal = run_closed_loop(plant, factories["nmpc"](), sc).metrics()
        assert nnmpc.n_failed == 0, name
        if name == "steps":
            assert nnmpc.iae <= 1.03 * ideal.iae, (nnmpc.iae, ideal.iae)
