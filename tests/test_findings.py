"""Tests of cstrctl.reports.findings: the report's first page, from a run's summary alone.

Every test builds a summary the way ``summary.json`` holds it, changes its numbers or its
configuration, and checks that the findings follow: the model, the ranking, the margins
and the reasons are read from the numbers, never fixed in advance.
"""

from __future__ import annotations

import copy
import json
import re

import numpy as np
import pytest

from cstrctl.reports import CONTROLLER_NAMES, findings, findings_lines, run_report
from cstrctl.reports._findings import NO_FINDINGS, findings_page_lines
from cstrctl.workflow import RunConfig, RunResult

TESTS = ("ee", "ue", "e_eu", "u2_e", "u2_e2", "ye_e2", "ye_u2")


def _tests(n_samples, failed=(), insufficient=()):
    return {t: {"verdict": "failed" if t in failed else "insufficient data"
                if t in insufficient else "passed", "passed": t not in failed,
                "n_samples": n_samples, "n_outside": 0, "n_lags": 20} for t in TESTS}


def _model(*, n_inputs, n_hidden, na, nb, memory, loss, dt, one, k_err, free, n=4998,
           failed=()):
    return {"structure": {"n_output_lags": na, "n_input_lags": nb, "input_delay": 0,
                          "n_hidden": n_hidden, "loss": loss, "dt": dt, "n_inputs": n_inputs,
                          "input_memory": memory},
            "nrmse_one_step_test": one, "nrmse_k_step_test": k_err,
            "nrmse_free_run_test": free, "k_step": 7,
            "billings": _tests(n, failed=failed), "noise_std_noisy_test": 0.02,
            "billings_noisy_test": _tests(n, failed=failed[1:])}


def _loop(iae, *, tv=2.0, overshoot=0.5, offset=0.001, unsettled=0, unreachable=0,
          failed=0):
    return {"iae": iae, "tv_u": tv, "max_overshoot": overshoot,
            "max_abs_offset_reachable": offset, "n_unsettled_reachable": unsettled,
            "n_unreachable": unreachable, "failed_steps": failed}


def summary():
    """A summary like a default run's: the control model ahead, the NNMPC close to the
    ideal NMPC on `steps`, behind near the peak (overshoot) and under noise (TV(u))."""
    return {
        "config": {"models": {"nnmpc": "control"}, "nnmpc": {"N2": 7}},
        "identification": {
            "paper": _model(n_inputs=4, n_hidden=7, na=2, nb=2, memory=0.4, loss="one_step",
                            dt=0.2, one=0.004, k_err=0.05, free=0.57, failed=("ee", "ue")),
            "best": _model(n_inputs=42, n_hidden=7, na=2, nb=40, memory=200.0,
                           loss="one_step", dt=5.0, one=0.02, k_err=0.1, free=0.2, n=160),
            "control": _model(n_inputs=24, n_hidden=7, na=2, nb=2, memory=200.4,
                              loss="k_step", dt=0.2, one=0.003, k_err=0.02, free=0.3,
                              n=3998)},
        "closed_loop": {
            "steps": {"nnmpc": _loop(47.44), "lmpc": _loop(47.38), "pi": _loop(49.0),
                      "nmpc": _loop(47.29), "open-loop": _loop(90.0)},
            "near-peak": {"nnmpc": _loop(0.504, overshoot=13.5), "lmpc": _loop(0.345,
                                                                              overshoot=6.5),
                          "pi": _loop(0.6), "nmpc": _loop(0.360, overshoot=1.0),
                          "open-loop": _loop(1.0)},
            "disturbance": {"nnmpc": _loop(1.23, tv=110.0), "lmpc": _loop(0.91, tv=43.0),
                            "pi": _loop(1.5, tv=60.0), "nmpc": _loop(1.56, tv=20.0),
                            "open-loop": _loop(2.0, tv=0.0)}},
        "scenarios": {"steps": {"noise_std": 0.0, "plant_mismatch": {},
                                "setpoints": [21.4764, 19.5, 21.0]},
                      "near-peak": {"noise_std": 0.0, "plant_mismatch": {},
                                    "setpoints": [21.2, 21.6]},
                      "disturbance": {"noise_std": 0.02, "plant_mismatch": {},
                                      "setpoints": [21.0]}},
        "plant": {"peak_w1": 1.434, "peak_Cb": 21.666, "level_time_constant": 55.0},
        "warnings": []}


def _text(s):
    return "\n".join(findings_lines(s, width=10_000))


def _section(s, start):
    return next(paragraphs for heading, paragraphs in findings(s) if heading.startswith(start))


def test_the_sections_in_reading_order():
    assert [heading.split(" ")[0] for heading, _ in findings(summary())] == [
        "Which", "The", "Validation", "Who", "Where"]


# ------------------------------------------------------------------------ the models
def test_the_model_with_the_lowest_k_step_error_controls_because_of_it():
    text = " ".join(_section(summary(), "Which"))
    assert "'control' model (24-7-1 NARX" in text and "200 s of input history" in text
    assert "7-step NRMSE on the test record" in text and "0.02" in text
    assert "the lowest of the models at the controller's sample time 0.2 s (paper 0.05)" \
        in text
    assert "'best' model runs at 5 s" in text


@pytest.mark.parametrize("paper_k, expected", [
    (0.01, "The 'paper' model predicts better at the same sample time (paper 0.01)"),
    (0.019, "The 'paper' model predicts better"),
    (0.021, "the lowest of the models"),
])
def test_a_better_rival_is_named_and_the_configuration_is_the_reason(paper_k, expected):
    s = summary()
    s["identification"]["paper"]["nrmse_k_step_test"] = paper_k
    text = " ".join(_section(s, "Which"))
    assert expected in text
    assert ("configuration names it" in text) == (paper_k < 0.02)


def test_the_configured_model_is_the_one_described():
    s = summary()
    s["config"]["models"]["nnmpc"] = "paper"
    text = " ".join(_section(s, "Which"))
    assert text.startswith("The NNMPC predicts with the 'paper' model (4-7-1 NARX")
    assert "'control' controls" not in text and "(control 0.02)" in text


@pytest.mark.parametrize("one, free, expected", [
    (0.004, 0.57, "142 times its one-step error"),
    (0.004, 1.3, "no better than the record's mean"),
    (0.05, 0.08, "stays within 1.6 times the one-step error"),
])
def test_the_paper_network_in_free_run_follows_its_numbers(one, free, expected):
    s = summary()
    s["identification"]["paper"].update(nrmse_one_step_test=one, nrmse_free_run_test=free)
    text = " ".join(_section(s, "The paper"))
    assert expected in text
    assert f"{free:.4g} in free run" in text
    # why: its short input history against the level's time constant, only when it drifts
    assert ("0.4 s of input history cannot tell the level h, whose time constant is about "
            "55 s" in text) == (free / one >= 2)
    assert ("The 'best' model, with 200 s of input history, reaches 0.2" in text) == \
        (free / one >= 2)


def test_the_level_reason_follows_the_time_constant():
    s = summary()
    s["plant"]["level_time_constant"] = 0.3  # shorter than the network's 0.4 s
    assert "cannot tell the level" not in " ".join(_section(s, "The paper"))


# ------------------------------------------------------------------- the validation
def test_the_verdicts_come_with_their_n():
    lines = _section(summary(), "Validation")
    assert lines[0] == ("'paper', test record: 5 of 7 pass, 2 FAIL (ee, ue); N = 4998; with "
                        "measurement noise of sigma 0.02: 6 of 7 pass, 1 FAIL (ue); N = 4998.")
    assert "'best', test record: 7 of 7 pass; N = 160" in lines[1]
    assert "N = 3998" in lines[2]
    assert lines[-1].startswith("A failed test is structure a model misses")


def test_insufficient_data_and_clean_passes_are_said_so():
    s = summary()
    s["identification"]["paper"]["billings"] = _tests(60, insufficient=("u2_e2", "ye_u2"))
    lines = _section(s, "Validation")
    assert "5 of 7 pass, 2 insufficient data (u2_e2, ye_u2); N = 60" in lines[0]
    assert lines[-1].startswith("Where the data are insufficient")
    s["identification"]["paper"]["billings"] = _tests(60)
    assert _section(s, "Validation")[-1] == \
        "Every model's residuals are white to the tests' resolution."


# ------------------------------------------------------------------- the closed loops
def test_each_scenario_names_its_winner_and_the_margin():
    lines = _section(summary(), "Who")
    assert lines[0].startswith("steps: ideal NMPC has the lowest IAE, 47.29, 0.19 % ahead "
                               "of the linear MPC (47.38); NNMPC 47.44 (+0.32 % vs the ideal "
                               "NMPC, +0.13 % vs the linear MPC)")
    assert lines[1].startswith("near-peak: linear MPC has the lowest IAE, 0.345, 4.3 % ahead"
                               " of the ideal NMPC (0.36); NNMPC 0.504 (+40 % vs the ideal")
    assert lines[2].startswith("disturbance (noise sigma 0.02): linear MPC")


@pytest.mark.parametrize("iae, winner", [
    ({"nnmpc": 40.0}, "NNMPC"), ({"pi": 30.0}, "PI"), ({"lmpc": 47.0}, "linear MPC"),
    ({"nmpc": 47.3, "lmpc": 47.31}, "ideal NMPC")])
def test_changing_the_numbers_changes_the_winner(iae, winner):
    s = summary()
    for controller, value in iae.items():
        s["closed_loop"]["steps"][controller]["iae"] = value
    assert _section(s, "Who")[0].startswith(f"steps: {winner} has the lowest IAE")
    # the run without a controller never wins
    s["closed_loop"]["steps"]["open-loop"]["iae"] = 1.0
    assert not _section(s, "Who")[0].startswith("steps: no controller")


def test_mismatch_and_unreachable_setpoints_are_named():
    s = summary()
    s["scenarios"]["steps"]["plant_mismatch"] = {"k1": 1.1}
    for m in s["closed_loop"]["steps"].values():
        m["n_unreachable"] = 2
    line = _section(s, "Who")[0]
    assert line.startswith("steps (simulated plant k1 x1.1): ")
    assert "2 of 3 setpoints the simulated plant cannot hold" in line


@pytest.mark.parametrize("factors", [(0.5, 2.0, 3.0), (0.9, 1.2, 1.5)])
def test_with_unreachable_setpoints_the_iae_where_the_plant_can_hold_them_ranks(factors):
    # the NNMPC lowest at the setpoints the plant can hold, the linear MPC lowest overall
    # (riding a transient above the peak at the one it cannot)
    s = summary()
    runs = s["closed_loop"]["steps"]
    nn, lm, ideal = factors
    for name, m in runs.items():
        m["n_unreachable"] = 1
        m["iae_reachable"] = {"nnmpc": nn, "lmpc": lm, "nmpc": ideal}.get(name, 10.0)
    runs["lmpc"]["iae"] = min(m["iae"] for m in runs.values()) / 2
    line = _section(s, "Who")[0]
    assert line.startswith(f"steps: NNMPC has the lowest IAE at the setpoints it can hold, "
                           f"{nn:.4g}, {100 * (lm / nn - 1):.0f} % ahead of the linear MPC")
    assert not any(line.startswith("steps:") for line in _section(s, "Where"))
    # with every setpoint reachable, the IAE over the run ranks as before
    for m in runs.values():
        m["n_unreachable"] = 0
    assert _section(s, "Who")[0].startswith("steps: linear MPC has the lowest IAE, ")


def test_where_the_nnmpc_loses_and_the_reasons_in_its_numbers():
    lines = _section(summary(), "Where")
    assert [line.split(":")[0] for line in lines] == ["near-peak", "disturbance"]  # not steps
    assert lines[0].startswith("near-peak: IAE 0.504, 46 % behind the linear MPC (0.345)")
    assert "overshoot 13.5 % against the linear MPC's 6.5 %, with a setpoint (21.6) within " \
           "0.066 mol/l of the peak 21.67" in lines[0]
    assert "TV(u) 110 against the linear MPC's 43 (2.6x): under measurement noise of sigma " \
           "0.02" in lines[1]


@pytest.mark.parametrize("change, reason", [
    ({"failed_steps": 15}, "15 failed controller steps"),
    ({"max_abs_offset_reachable": 0.136}, "an offset of 0.136 mol/l at a reachable setpoint"),
    ({"n_unsettled_reachable": 2}, "2 reachable setpoint segments it never settles in"),
    ({"n_unreachable": 1}, "1 setpoint the simulated plant cannot hold"),
    ({"tv_u": 9.0}, "TV(u) 9 against the linear MPC's 2 (4.5x)"),
    ({"max_overshoot": 8.0}, "overshoot 8 % against the ideal NMPC's 0.5 %"),
])
def test_each_reason_appears_when_its_number_calls_for_it(change, reason):
    s = summary()
    s["closed_loop"]["steps"]["nnmpc"].update(iae=50.0, **change)
    line = next(x for x in _section(s, "Where") if x.startswith("steps:"))
    assert line.startswith("steps: IAE 50, 5.7 % behind the ideal NMPC (47.29): ")
    assert reason in line
    # noise is named only on a noisy scenario, the peak only for a setpoint near it
    assert "noise" not in line and "peak" not in line


def test_a_loss_without_a_reason_in_the_numbers_says_so():
    s = summary()
    s["closed_loop"]["steps"]["nnmpc"]["iae"] = 49.0
    line = next(x for x in _section(s, "Where") if x.startswith("steps:"))
    assert line.endswith("the difference is in the transients (see the scenario's pages).")


def test_no_loss_anywhere_is_said():
    s = summary()
    for runs in s["closed_loop"].values():
        runs["nnmpc"]["iae"] = 0.5 * min(m["iae"] for m in runs.values())
    assert _section(s, "Where") == ["Nowhere: on every scenario the NNMPC's IAE is within "
                                    "2 % of the best controller's."]


@pytest.mark.parametrize("wrong, missing, error", [
    ([], 0, 0.29), ([[0.32, 0.87]], 0, 6.6), ([], 3, 1.2), ([[3.2, 4.0]], 29, None)])
def test_the_steady_state_checks_are_stated_with_the_verdicts(wrong, missing, error):
    s = summary()
    for name in ("paper", "control"):
        s["identification"][name]["steady_state"] = {
            "u_min": 0.3212, "u_max": 4.0, "n_inputs": 41, "max_abs_error": error,
            "n_missing": missing, "wrong_sign": wrong,
            "verdict": "failed" if wrong or missing else "passed"}
    lines = _section(s, "Validation")
    control = next(x for x in lines if x.startswith("'control'"))
    assert "steady states on w1 0.32-4.00 l/s: " in control
    if not wrong and not missing:
        assert "steady states on w1 0.32-4.00 l/s: pass, max |e| 0.29 mol/l." in control
    for a, b in wrong:
        assert f"gain sign wrong on {a:.2f}-{b:.2f}" in control
    assert (f"none stable at {missing} of 41 inputs" in control) == bool(missing)
    assert ("max |e|" in control) == (error is not None)
    # a model without the check (an older summary.json) says nothing about it
    best = next(x for x in lines if x.startswith("'best'"))
    assert "steady states" not in best


def test_warnings_not_stated_above_are_listed():
    s = summary()
    s["warnings"] = ["model paper: correlation tests failed on the test record (ee; N = 9)",
                     "scenario steps: 1 of 3 setpoints cannot be held by the run's plant",
                     "closed loop steps/nnmpc: 15 failed controller steps",
                     "data.seed = 3 was not tested; the README's figures are for data.seed = 0"]
    assert _section(s, "What else") == s["warnings"][2:]
    assert "What else" not in _text(summary())


def test_a_partial_summary_gives_the_sections_it_can():
    s = summary()
    del s["closed_loop"], s["scenarios"], s["plant"]
    assert [h.split(" ")[0] for h, _ in findings(s)] == ["Which", "The", "Validation"]
    assert findings({}) == []
    s = copy.deepcopy(summary())
    del s["identification"]
    assert [h.split(" ")[0] for h, _ in findings(s)] == ["Who", "Where"]


def test_every_number_on_the_page_comes_from_the_summary():
    """Scale every IAE by 3: each quoted IAE follows, each ratio stays."""
    base, scaled = summary(), summary()
    for runs in scaled["closed_loop"].values():
        for m in runs.values():
            m["iae"] *= 3
    a, b = " ".join(_section(base, "Who")), " ".join(_section(scaled, "Who"))
    assert re.findall(r"[+-]?\d+\.?\d* %", a) == re.findall(r"[+-]?\d+\.?\d* %", b)
    assert "IAE, 141.9" in b and "IAE, 47.29" in a


def test_lines_are_wrapped_to_the_width():
    lines = findings_lines(summary(), width=60)
    assert max(len(line) for line in lines) <= 60
    assert lines[0] == "Which model controls, and why"


def _unwrapped(lines):
    """Wrapped findings lines joined back, a paragraph's continuations onto its dash,
    without white space (textwrap also breaks after hyphens)."""
    out = []
    for line in lines:
        if line.startswith("  "):
            out[-1] += line
        else:
            out.append(line)
    return [re.sub(r"\s+", "", line) for line in out]


@pytest.mark.parametrize("width", [40, 61, 110, 10_000])
@pytest.mark.parametrize("change", ["as built", "no closed loops", "nothing"])
def test_the_text_lines_are_the_page_lines_wrapped(width, change):
    s = summary()
    if change == "no closed loops":
        s["closed_loop"] = {}
    elif change == "nothing":
        s = {}
    page = findings_page_lines(s)
    headings = [text for text, bold in page if bold]
    lines = findings_lines(s, width=width)
    assert _unwrapped(lines) == _unwrapped(text for text, _ in page)
    assert all(len(line) <= width for line in lines if line not in headings)
    assert headings == [heading for heading, _ in findings(s)]
    assert [text for text, _ in page if text.startswith("- ")] == \
        [f"- {p}" for _, paragraphs in findings(s) for p in paragraphs]
    assert (page == []) == (change == "nothing")


@pytest.mark.parametrize("change", ["as built", "nothing"])
def test_the_report_page_draws_the_page_lines(change):
    import matplotlib.pyplot as plt

    s = summary() if change == "as built" else {}
    report = run_report(RunResult(config=RunConfig()), summary=s)
    assert report.names[0] == "findings"
    fig = report._pages[0][1]()
    drawn = [(t.get_text(), t.get_weight() == "bold") for t in fig.texts[1:]]
    plt.close(fig)
    lines = findings_page_lines(s) or [(NO_FINDINGS, False)]
    assert [text for text, bold in drawn if bold] == [t for t, bold in lines if bold]
    assert _unwrapped(text for text, _ in drawn) == \
        _unwrapped(text for text, _ in lines if text)


# ------------------------------------------------------------------ a real run
@pytest.mark.slow
def test_the_quick_run_opens_with_its_findings(quick_run):
    out, _ = quick_run
    s = json.loads((out / "summary.json").read_text())
    assert s["report"]["pages"][0] == "findings"
    assert set(s["scenarios"]) == set(s["closed_loop"])
    assert {"peak_Cb", "level_time_constant"} <= set(s["plant"])
    for entry in s["identification"].values():
        assert entry["structure"]["input_memory"] > 0
    sections = dict(findings(s))
    name = s["config"]["models"]["nnmpc"]
    assert sections["Which model controls, and why"][0].startswith(
        f"The NNMPC predicts with the '{name}' model")
    wins = sections["Who wins each scenario (IAE, lower is better)"]
    assert [line.split(":")[0].split(" (")[0] for line in wins] == list(s["closed_loop"])
    for line, runs in zip(wins, s["closed_loop"].values(), strict=True):
        # ranked on the setpoints the simulated plant can hold where it cannot hold some
        held = any(m["n_unreachable"] for m in runs.values())
        key, label = (("iae_reachable", "IAE at the setpoints it can hold") if held
                      else ("iae", "IAE"))
        best = min((c for c in runs if c != "open-loop"), key=lambda c: runs[c][key])
        assert f"{CONTROLLER_NAMES[best]} has the lowest {label}, {runs[best][key]:.4g}" \
            in line


def test_a_longer_history_is_cited_only_where_it_does_better_in_free_run():
    s = summary()
    s["identification"]["control"]["nrmse_free_run_test"] = 2.5  # worse than the paper's
    text = " ".join(_section(s, "The paper"))
    assert "The 'best' model, with 200 s of input history, reaches 0.2" in text
    assert "'control' model" not in text


@pytest.mark.parametrize("scale", [1e-6, 3.3e-4, 1.0, 2.7e3, 4.1e5])
def test_numbers_read_in_fixed_point_at_every_magnitude(scale):
    s = summary()
    s["identification"]["control"]["nrmse_one_step_test"] = 0.00731 * scale
    s["identification"]["paper"]["nrmse_free_run_test"] = 0.57 * scale
    s["closed_loop"]["steps"]["nnmpc"]["iae"] = 47.44 * scale * 10
    s["closed_loop"]["near-peak"]["lmpc"]["max_abs_offset_reachable"] = 0.0923 * scale
    text = _text(s)
    assert not re.search(r"\d[eE][+-]?\d", text), re.findall(r"\S*\d[eE][+-]?\d\S*", text)
    # four significant digits survive, in the notation numpy writes without exponent
    free = np.format_float_positional(0.57 * scale, precision=4, fractional=False, trim="-")
    assert f"{free} in free run" in text
