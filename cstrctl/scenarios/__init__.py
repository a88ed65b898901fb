"""Closed-loop experiments: the :class:`Scenario` record, the named presets and families.

- :class:`Scenario` (:mod:`cstrctl.scenarios._record`): initial state, setpoint,
  disturbance steps of ``Cb1`` and ``w2``, measurement noise, lost measurements and the
  simulated plant's mismatch, all seeded; :meth:`Scenario.from_dict` builds one from a
  table of setpoints and holds (a run's ``[[scenarios.custom]]``).
- :func:`scenario` (:mod:`cstrctl.scenarios._presets`): the presets of docs/design.md
  section 3 (``matlab-demo``, ``steps``, ``disturbance``, ``near-peak``,
  ``falling-branch``), placed inside the given plant's reachable range
  (:func:`map_setpoints`, :func:`reachable_range`), optionally with fields changed.
- The families of section 3 (:mod:`cstrctl.scenarios._families`): :func:`mismatch_family`
  and :func:`mismatch_scenario` (the simulated plant's ``k1, k2, Cb1, Cb2, w2`` off their
  nominal values), :func:`noise_scenarios` (measurement noise levels and seeds).
"""

from cstrctl._constants import MISMATCH_PARAMETERS
from cstrctl.scenarios._families import (
    MISMATCH_HOLD,
    MISMATCH_SETPOINTS,
    NOISE_LEVELS,
    mismatch_family,
    mismatch_label,
    mismatch_scenario,
    noise_scenarios,
)
from cstrctl.scenarios._presets import (
    BRANCHES,
    PRESETS,
    map_setpoints,
    reachable_range,
    scenario,
)
from cstrctl.scenarios._record import (
    BAD_VALUES,
    MAX_SAMPLES,
    MISMATCH_RANGE,
    SCENARIO_KEYS,
    Scenario,
)

__all__ = ["BAD_VALUES", "BRANCHES", "MAX_SAMPLES", "MISMATCH_HOLD", "MISMATCH_PARAMETERS",
           "MISMATCH_RANGE", "MISMATCH_SETPOINTS", "NOISE_LEVELS", "PRESETS", "SCENARIO_KEYS",
           "Scenario", "map_setpoints", "mismatch_family", "mismatch_label",
           "mismatch_scenario", "noise_scenarios", "reachable_range", "scenario"]
