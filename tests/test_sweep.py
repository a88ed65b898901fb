"""Tests of running a sweep (cstrctl.sweep.run): rows against direct closed loops, the same
table on every engine, faults recorded, resume, the model cache, the store and the report."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest

pd = pytest.importorskip("pandas")
pytest.importorskip("pyarrow")
pytest.importorskip("joblib")

from cstrctl import cli  # noqa: E402
from cstrctl.plant import CSTR  # noqa: E402
from cstrctl.simulation import run_closed_loop  # noqa: E402
from cstrctl.sweep import (  # noqa: E402
    TIMING_COLUMNS,
    LokyEngine,
    ResultStore,
    SweepSpec,
    design,
    run,
    tasks,
)
from cstrctl.workflow import RunConfig, make_controllers, make_scenarios  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SHORT = {"scenarios": {"duration": 10.0}}
#: A small, quick control model (a few LM iterations on short records).
QUICK_MODEL = {"scenarios": {"duration": 10.0}, "data": {"n_samples": 2000},
               "control_data": {"n_samples": 6000}, "test_data": {"n_samples": 2000},
               "validation": {"max_lag": 5},
               "models": {"control": {"max_nfev": 5, "input_tanks": [[50.0, 0.1]],
                                      "tank_length": 200}}}
CHEAP = {"controller": ["pi", "open-loop"], "scenario": ["steps", "disturbance"],
         "seed": [0, 1], "noise_std": [0.0, 0.02], "mismatch": [{}, {"k1": 1.1, "w2": 0.9}]}


def spec_of(grid, base=None, lhs=None, name="test"):
    mapping = {"sweep": {"name": name}, "base": SHORT if base is None else base,
               "grid": grid}
    if lhs is not None:
        mapping["lhs"] = lhs
    return SweepSpec.from_dict(mapping)


def behaviour(table):
    """The table without the columns that measure time."""
    return table.drop(columns=list(TIMING_COLUMNS))


def write_spec(path, grid, base=SHORT, name="test"):
    """A spec file (TOML written by hand: values are lists of numbers and strings)."""
    def toml(value):
        if isinstance(value, dict):
            return "{" + ", ".join(f"{k} = {toml(v)}" for k, v in value.items()) + "}"
        if isinstance(value, list):
            return "[" + ", ".join(toml(v) for v in value) + "]"
        return json.dumps(value)

    lines = ["[sweep]", f"name = {json.dumps(name)}", ""]
    for section, table in base.items():
        lines.append(f"[base.{section}]")
        lines += [f"{k} = {toml(v)}" for k, v in table.items()]
    lines.append("[grid]")
    lines += [f'"{k}" = {toml(v)}' for k, v in grid.items()]
    path.write_text("\n".join(lines) + "\n")
    return path


# ------------------------------------------------------------------ rows vs truth
@pytest.mark.parametrize(("controller", "name", "factors", "noise", "seed"), [
    ("pi", "steps", {"k1": 1.1}, 0.0, 0),
    ("open-loop", "disturbance", {"Cb1": 0.97, "w2": 1.1}, 0.02, 3),
    ("pi", "disturbance", {"k2": 0.9, "Cb2": 1.2}, 0.01, 1),
    ("lmpc", "near-peak", {}, 0.0, 0),
])
def test_a_row_is_the_closed_loop_of_the_true_plant_under_nominal_control(
        tmp_path, controller, name, factors, noise, seed):
    grid = {"controller": [controller], "scenario": [name], "seed": [seed],
            "noise_std": [noise], "mismatch": [factors]}
    result = run(spec_of(grid), tmp_path / "out", engine=LokyEngine(1), report=False,
                 progress=False)
    row = result.table.iloc[0]
    assert row["status"] == "ok", row["error"]
    # the same loop by hand: controller and scenario from the nominal configuration
    config = RunConfig.from_dict(SHORT)
    nominal = CSTR(config.plant)
    true = CSTR(config.plant.replace(**{p: getattr(config.plant, p) * f
                                        for p, f in factors.items()}))
    sc = make_scenarios(config, nominal)[name].with_changes(seed=seed, noise_std=noise)
    if factors:
        sc = sc.with_changes(
            x0=tuple(true.steady_states(sc.u_prev)[0].x),
            cb1_steps=tuple((t, v * factors.get("Cb1", 1.0)) for t, v in sc.cb1_steps),
            w2_steps=tuple((t, v * factors.get("w2", 1.0)) for t, v in sc.w2_steps))
    ref = run_closed_loop(true, make_controllers(config, nominal, {})[controller](), sc)
    m = ref.metrics()
    for column in ("iae", "ise", "tv_u", "max_abs_offset", "time_on_bound", "u_max"):
        assert row[column] == pytest.approx(getattr(m, column), rel=1e-12, abs=1e-12), column
    assert row["n_failed"] == m.n_failed and row["n_samples"] == sc.n_samples
    assert row["h_max"] == pytest.approx(ref.h.max(), rel=1e-12)
    assert row["peak_cb"] == pytest.approx(true.peak().Cb, rel=1e-12)
    # reachability from the TRUE plant's steady-state map, as every closed loop judges it
    reachable = [s for s in m.segments if true.inputs_for_concentration(s.setpoint)]
    assert row["n_unreachable"] == m.n_unreachable == len(m.segments) - len(reachable)
    assert row["n_unsettled_reachable"] == m.n_unsettled_reachable
    assert row["max_settling_time_reachable"] == pytest.approx(
        m.max_settling_time_reachable, rel=1e-12, nan_ok=True)
    scored = [abs(s.offset) for s in reachable if s.scored]
    if scored:
        assert row["max_abs_offset_reachable"] == pytest.approx(max(scored), rel=1e-12)


def test_mismatch_moves_the_peak_and_makes_setpoints_unreachable(tmp_path):
    grid = {"controller": ["open-loop"], "scenario": ["steps"],
            "mismatch": [{}, {"Cb1": 0.95}, {"k1": 1.2}]}
    table = run(spec_of(grid), tmp_path / "o", engine=LokyEngine(1), report=False,
                progress=False).table
    nominal, low_feed, fast = table["peak_cb"]
    assert low_feed < nominal and fast < nominal  # both lower the peak of Cb_ss(w1)
    assert table["n_unreachable"].iloc[0] == 0  # 21.4764 is the nominal steady state
    assert table["n_unreachable"].iloc[1] == 1  # above the lowered peak
    assert table["iae"].iloc[0] < 1e-3 < table["iae"].iloc[1]  # at rest at 21.4764, nominal


# ------------------------------------------------------------------ determinism
def test_one_and_two_loky_workers_give_the_same_table(tmp_path):
    spec = spec_of(CHEAP, lhs=None)
    one = run(spec, tmp_path / "one", engine=LokyEngine(1), report=False, progress=False)
    two = run(spec, tmp_path / "two", engine=LokyEngine(2), report=False, progress=False)
    assert len(one.table) == design(spec).n_cases == 32
    assert (one.table["status"] == "ok").all()
    pd.testing.assert_frame_equal(behaviour(one.table), behaviour(two.table),
                                  check_exact=True)
    assert list(one.table["case"]) == list(range(32))
    stored = pd.read_parquet(tmp_path / "two" / "results.parquet")
    pd.testing.assert_frame_equal(behaviour(stored), behaviour(two.table), check_exact=True)


# ------------------------------------------------------------------ faults
def test_a_case_that_raises_is_recorded_and_the_sweep_goes_on(tmp_path):
    base = {**SHORT, "lmpc": {"strict": True}}
    grid = {"controller": ["lmpc", "pi"], "scenario": ["steps"],
            "lmpc.max_iter": [1, 10000]}
    table = run(spec_of(grid, base=base), tmp_path / "o", engine=LokyEngine(2),
                report=True, progress=False).table
    failed = table[table["status"] == "error"]
    assert list(failed["lmpc.max_iter"]) == [1]
    assert failed["error"].iloc[0].startswith("ControllerError: LinearMPC step failed")
    assert np.isnan(failed["iae"].iloc[0])
    ok = table[table["status"] == "ok"]
    assert len(ok) == 2 and set(ok["controller"]) == {"lmpc", "pi"}
    assert (tmp_path / "o" / "sweep-errors.png").exists()


def test_a_model_that_cannot_be_fitted_fails_its_cases_only(tmp_path, monkeypatch):
    def broken(config_json):
        raise RuntimeError("no data")

    monkeypatch.setattr(tasks, "fit_task", broken)
    grid = {"controller": ["nnmpc", "pi"], "scenario": ["steps"]}
    table = run(spec_of(grid, base=QUICK_MODEL), tmp_path / "o", engine=LokyEngine(1),
                report=False, progress=False).table
    row = table.set_index("controller").loc["nnmpc"]
    assert row["status"] == "error"
    assert row["error"] == "fitting the NNMPC's model failed: RuntimeError: no data"
    assert table.set_index("controller").loc["pi", "status"] == "ok"


# ------------------------------------------------------------------ resume and folders
def test_limit_then_resume_gives_the_whole_table(tmp_path):
    spec = spec_of(CHEAP)
    whole = run(spec, tmp_path / "whole", engine=LokyEngine(1), report=False,
                progress=False)
    part = run(spec, tmp_path / "part", engine=LokyEngine(1), limit=7, report=False,
               progress=False)
    assert list(part.table["case"]) == list(range(7)) and part.n_run == 7
    rest = run(spec, tmp_path / "part", engine=LokyEngine(2), resume=True, report=False,
               progress=False)
    assert rest.n_run == 32 - 7
    pd.testing.assert_frame_equal(behaviour(rest.table), behaviour(whole.table),
                                  check_exact=True)
    again = run(spec, tmp_path / "part", engine=LokyEngine(1), resume=True, report=False,
                progress=False)
    assert again.n_run == 0 and len(again.table) == 32
    runs = json.loads((tmp_path / "part" / "sweep.json").read_text())["runs"]
    assert [r["n_run"] for r in runs] == [7, 25, 0]


def test_a_folder_holding_a_sweep_is_refused(tmp_path):
    spec = spec_of({"controller": ["open-loop"], "scenario": ["steps"]})
    run(spec, tmp_path / "o", engine=LokyEngine(1), report=False, progress=False)
    with pytest.raises(ValueError, match=r"holds this sweep already: pass resume=True"):
        run(spec, tmp_path / "o", engine=LokyEngine(1), progress=False)
    other = spec_of({"controller": ["pi"], "scenario": ["steps"]})
    with pytest.raises(ValueError, match=r"holds another sweep"):
        run(other, tmp_path / "o", engine=LokyEngine(1), resume=True, progress=False)
    with pytest.raises(ValueError, match=r"`limit` must be an integer >= 1"):
        run(spec, tmp_path / "p", limit=0)


@pytest.mark.slow
def test_resume_after_the_process_is_killed(tmp_path):
    grid = {"controller": ["pi", "open-loop"], "scenario": ["steps"], "seed": [0, 1, 2],
            "noise_std": [0.0, 0.01, 0.02, 0.03, 0.04]}
    base = {"scenarios": {"duration": 120.0}}
    path = write_spec(tmp_path / "spec.toml", grid, base=base)
    out = tmp_path / "killed"
    env = {**os.environ, "PYTHONPATH": ROOT}
    proc = subprocess.Popen([sys.executable, "-m", "cstrctl.cli", "sweep", str(path),
                             "--out", str(out), "--workers", "1", "--no-report"], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if len(list((out / "chunks").glob("chunk-*.parquet"))) >= 3:
                break
            time.sleep(0.05)
        proc.kill()  # SIGKILL: no clean-up runs
    finally:
        proc.wait(timeout=60)
    store = ResultStore(out, {})
    n_before = len(pd.concat([pd.read_parquet(f) for f in store._chunk_files()]))
    assert 0 < n_before < 30
    done = run(path, out, engine=LokyEngine(2), resume=True, report=False, progress=False)
    assert done.n_run == 30 - n_before
    whole = run(path, tmp_path / "whole", engine=LokyEngine(2), report=False,
                progress=False)
    pd.testing.assert_frame_equal(behaviour(done.table), behaviour(whole.table),
                                  check_exact=True)


# ------------------------------------------------------------------ store
def test_store_keeps_one_row_per_case_and_ignores_interrupted_writes(tmp_path):
    spec = spec_of({"controller": ["pi", "open-loop"], "scenario": ["steps"]})
    d = design(spec)
    dtypes = {**d.dtypes, **tasks.METRIC_DTYPES}
    store = ResultStore(tmp_path, dtypes)
    first, second = d.cases
    store.add(tasks.failed_row(first, "lost", "KilledWorker"))
    store.flush()
    store.add({**tasks.failed_row(second, "error", "boom")})
    store.flush()
    (tmp_path / "chunks" / ".chunk-00000009.parquet.1.tmp").write_bytes(b"half a file")
    assert store.done() == {second["case_id"]}  # a lost case is not done
    store = ResultStore(tmp_path, dtypes)  # a new process: the stale temporary is gone
    assert not list((tmp_path / "chunks").glob(".*.tmp"))
    row = tasks.run_case(first, d.base_json, d.case_changes[0])
    store.add(row)
    table = store.compact()
    assert list(table["case"]) == [0, 1] and list(table["status"]) == ["ok", "error"]
    assert not list((tmp_path / "chunks").glob("chunk-*"))
    assert dict(table.dtypes.astype(str)) == {k: str(pd.Series(dtype=v).dtype)
                                              for k, v in dtypes.items()}
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "results.parquet"), table)


def test_a_failing_store_write_leaves_the_old_table_and_no_file_behind(tmp_path,
                                                                      monkeypatch):
    import pyarrow.parquet as pq

    spec = spec_of({"controller": ["pi", "open-loop"], "scenario": ["steps"]})
    d = design(spec)
    store = ResultStore(tmp_path, {**d.dtypes, **tasks.METRIC_DTYPES})
    first, second = d.cases
    store.add(tasks.failed_row(first, "error", "boom"))
    before = store.compact()
    old = (tmp_path / "results.parquet").read_bytes()
    real_write = pq.write_table
    failing = ["chunk"]  # the writes that fail: the chunks, then the merged table

    def half_then_fail(table, fh, **options):
        real_write(table, fh, **options)  # the whole file, under its temporary name
        if failing[-1] == ("chunk" if options else "results"):  # chunks are written plain
            raise OSError("disk full")

    monkeypatch.setattr(pq, "write_table", half_then_fail)
    monkeypatch.setattr(time, "monotonic", lambda: 1e9)  # every row is written at once
    with pytest.raises(OSError, match="disk full"):
        store.add(tasks.failed_row(second, "error", "boom"))
    assert sorted(os.listdir(tmp_path / "chunks")) == []
    failing.append("results")
    with pytest.raises(OSError, match="disk full"):
        store.compact()  # its chunk is written, the merged table is not
    assert [f[:6] for f in os.listdir(tmp_path / "chunks")] == ["chunk-"]
    assert (tmp_path / "results.parquet").read_bytes() == old
    pd.testing.assert_frame_equal(ResultStore(tmp_path, store.dtypes).read(),
                                  store.frame([tasks.failed_row(c, "error", "boom")
                                               for c in (first, second)]))
    os.unlink(tmp_path / "chunks" / os.listdir(tmp_path / "chunks")[0])
    monkeypatch.undo()
    files = sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*"))
    assert files == ["chunks", "results.parquet"]
    assert (tmp_path / "results.parquet").read_bytes() == old
    pd.testing.assert_frame_equal(ResultStore(tmp_path, store.dtypes).read(), before)


def test_an_unreadable_chunk_is_ignored_and_its_cases_run_again(tmp_path, caplog):
    spec = spec_of({"controller": ["pi", "open-loop"], "scenario": ["steps"]})
    out = tmp_path / "o"
    run(spec, out, engine=LokyEngine(1), report=False, progress=False, limit=1)
    (out / "chunks" / "chunk-00000099.parquet").write_bytes(b"PAR1 torn by a crash")
    with caplog.at_level("WARNING", logger="cstrctl.sweep"):
        result = run(spec, out, engine=LokyEngine(1), resume=True, report=False,
                     progress=False)
    assert "ignoring the unreadable chunk" in caplog.text
    assert result.n_run == 1 and list(result.table["status"]) == ["ok", "ok"]


# ------------------------------------------------------------------ models
def test_models_are_fitted_once_per_setting_and_cached(tmp_path, monkeypatch):
    calls = []
    fit = tasks.fit_task

    def counting(config_json):
        calls.append(json.loads(config_json)["models"]["control"]["hidden_layer_size"])
        return fit(config_json)

    monkeypatch.setattr(tasks, "fit_task", counting)
    grid = {"controller": ["nnmpc"], "scenario": ["steps"],
            "models.control.hidden_layer_size": [3, 4],
            "nnmpc.bias_correction": ["none", "one-step"]}
    spec = spec_of(grid, base=QUICK_MODEL)
    out = tmp_path / "o"
    result = run(spec, out, engine=LokyEngine(1), limit=2, report=False, progress=False)
    assert calls == [3] and (result.table["status"] == "ok").all()
    files = sorted(p.name for p in (out / "models").glob("*.npz"))
    assert files == [f"{result.table['model'].iloc[0]}.npz"]
    result = run(spec, out, engine=LokyEngine(1), resume=True, report=False,
                 progress=False)
    assert calls == [3, 4] and len(list((out / "models").glob("*.npz"))) == 2
    table = result.table
    assert (table["status"] == "ok").all()
    assert table.groupby("models.control.hidden_layer_size")["model"].nunique().eq(1).all()
    assert table["model"].nunique() == 2
    # another sweep that reuses the folder's models fits nothing
    shutil.copytree(out / "models", tmp_path / "p" / "models")
    again = run(spec, tmp_path / "p", engine=LokyEngine(1), report=False, progress=False)
    assert calls == [3, 4]
    pd.testing.assert_frame_equal(behaviour(again.table), behaviour(table), check_exact=True)


# ------------------------------------------------------------------ report and CLI
def test_cli_writes_the_table_and_the_report(tmp_path, capsys):
    path = write_spec(tmp_path / "spec.toml",
                      {"controller": ["pi", "open-loop"], "scenario": ["steps"],
                       "seed": [0, 1], "mismatch.k1": [0.9, 1.1]})
    out = tmp_path / "out"
    assert cli.main(["sweep", str(path), "--out", str(out), "--workers", "1"]) == 0
    printed = capsys.readouterr().out
    assert "8 of 8 cases done" in printed and "wrote" in printed
    table = pd.read_parquet(out / "results.parquet")
    assert len(table) == 8 and (table["status"] == "ok").all()
    for name in ("sweep.pdf", "sweep-summary.png", "sweep-spread.png", "sweep-tails.png",
                 "sweep-axes.png", "sweep-worst-cases.png", "sweep.json"):
        assert (out / name).stat().st_size > 0, name
    assert (out / "sweep.pdf").read_bytes().startswith(b"%PDF")
    assert cli.main(["sweep", str(path), "--out", str(out), "--workers", "1"]) == 2
    assert "holds this sweep already" in capsys.readouterr().err
