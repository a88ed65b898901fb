"""The stages that run their tasks on worker processes give the numbers of one process.

The identification and closed-loop stages run their independent fits and closed loops
on ``N_WORKERS`` loky processes, each task with one BLAS thread; with one worker the same
tasks run in this process. Both must give bit-identical models, sweep rows (but their
fit times) and closed loops, on small configurations of several seeds.
"""

from __future__ import annotations

import numpy as np
import pytest

from cstrctl import workflow
from cstrctl.workflow import RunConfig, stages


def _small(seed):
    fewer = {"init_max_iter": 30, "max_nfev": 8, "random_state": seed}
    return RunConfig().quick().replace(
        data={"n_samples": 1500, "seed": seed}, test_data={"n_samples": 800},
        best_data={"n_samples": 6000}, control_data={"n_samples": 3000},
        models={"paper": fewer, "best": {**fewer, "n_input_lags": 10, "sample_time_multiple": 5},
                "control": {**fewer, "input_tanks": ((50.0, 0.1),), "tank_length": 200}},
        sweep={"hidden_sizes": (2, 3), "model": {"init_max_iter": 30, "max_nfev": 8}},
        scenarios={"names": ("steps",), "duration": 6.0, "mismatch": ()})


def _stages(config, n_workers, monkeypatch):
    monkeypatch.setattr(stages, "N_WORKERS", n_workers)
    result = workflow.RunResult(config=config)
    for stage in ("stage_data", "stage_identification", "stage_closed_loop"):
        getattr(stages, stage)(result, stages._Progress(1, False))
    return result


@pytest.mark.parametrize("seed", [0, 3])
def test_workers_give_the_numbers_of_one_process(seed, monkeypatch):
    config = _small(seed)
    one = _stages(config, 1, monkeypatch)
    two = _stages(config, 2, monkeypatch)
    assert list(one.models) == list(two.models) == ["paper", "best", "control"]
    for name, model in one.models.items():
        np.testing.assert_array_equal(model.regressor_._theta(),
                                      two.models[name].regressor_._theta(), err_msg=name)
    for a, b in zip(one.sweep.rows, two.sweep.rows, strict=True):
        assert {k: v for k, v in a.items() if k != "fit_time"} == \
            {k: v for k, v in b.items() if k != "fit_time"}
    for record in ("best_train", "best_validation", "control_train", "control_validation"):
        np.testing.assert_array_equal(getattr(one, record).y, getattr(two, record).y)
    assert list(one.closed_loop) == list(two.closed_loop)
    for scenario, runs in one.closed_loop.items():
        assert list(runs) == list(two.closed_loop[scenario])
        for controller, run in runs.items():
            other = two.closed_loop[scenario][controller]
            np.testing.assert_array_equal(run.y, other.y, err_msg=controller)
            np.testing.assert_array_equal(run.u, other.u, err_msg=controller)


def test_one_worker_runs_the_tasks_in_this_process_in_order():
    calls = []
    out = stages._map([(calls.append, (i,)) for i in range(3)], 1, first=[2, 1, 0])
    assert out == [None] * 3 and calls == [0, 1, 2]


def test_workers_keep_the_order_of_the_tasks():
    tasks = [(pow, (2, i)) for i in range(6)]
    assert stages._map(tasks, 2, first=[5, 3, 1, 0, 2, 4]) == [2 ** i for i in range(6)]
