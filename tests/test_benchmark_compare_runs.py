"""benchmarks/compare_runs.py finds every changed value of two summaries, timings apart."""

from __future__ import annotations

import importlib.util
import json
import pathlib

import matplotlib.pyplot as plt
import numpy as np

_PATH = pathlib.Path(__file__).parent.parent / "benchmarks" / "compare_runs.py"
_spec = importlib.util.spec_from_file_location("compare_runs", _PATH)
compare_runs = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(compare_runs)


def _summary(iae, fit_time, extra=None):
    return {"closed_loop": {"steps": {"nnmpc": {"iae": iae, "solve_ms_median": 0.3}}},
            "rows": [{"hidden": 3, "fit_time": fit_time, "nrmse": float("nan")}],
            "metadata": {"timings_s": {"report": 20.0}}, **(extra or {})}


def test_differences_name_each_changed_leaf():
    a = _summary(0.30, 1.0)
    b = _summary(0.31, 2.0, {"new": 1})
    b["metadata"]["timings_s"]["report"] = 18.0
    found = {path: (x, y) for path, x, y in compare_runs.differences(a, b)}
    assert found == {"/closed_loop/steps/nnmpc/iae": (0.30, 0.31), "/new": (None, 1),
                     "/rows[0]/fit_time": (1.0, 2.0),
                     "/metadata/timings_s/report": (20.0, 18.0)}  # NaN equals NaN
    assert [compare_runs.is_timing(p) for p in sorted(found)] == [False, True, False, True]


def test_main_fails_on_a_changed_number_only(tmp_path, capsys):
    for name, summary in (("a", _summary(0.3, 1.0)), ("b", _summary(0.3, 9.0)),
                          ("c", _summary(0.4, 1.0))):
        (tmp_path / name).mkdir()
        (tmp_path / name / "summary.json").write_text(json.dumps(summary))
        pixels = np.zeros((4, 5, 3))
        pixels[1, 2] = 1.0 if name == "c" else 0.0
        plt.imsave(tmp_path / name / "page.png", pixels)
    assert compare_runs.main([str(tmp_path / "a"), str(tmp_path / "b")]) == 0
    assert "1 of 1 identical" in capsys.readouterr().out
    assert compare_runs.main([str(tmp_path / "a"), str(tmp_path / "c")]) == 1
    assert "page.png: 1 pixels differ" in capsys.readouterr().out
