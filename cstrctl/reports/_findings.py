"""The findings of a run, in sentences, from its summary's numbers (the report's first page).

:func:`findings` reads only the ``summary.json`` content of a run (a plain dict, see
:func:`cstrctl.workflow.summary_dict`), so it is a pure function testable without a run:
which model the NNMPC predicts with and why, what the paper's network does in free run and
why, the correlation-test verdicts with their N, which controller wins each scenario and by
how much, and where the NNMPC loses and what in the numbers says why. Nothing in the text
is fixed in advance: every number, every ranking and every reason is read from the
summary, and a sentence appears only when its numbers call for it.
"""

from __future__ import annotations

import math
import textwrap

__all__ = ["CONTROLLER_NAMES", "LOSS_MARGIN", "NO_FINDINGS", "findings", "findings_lines",
           "findings_page_lines"]

#: How each controller is named in the findings.
CONTROLLER_NAMES = {"nnmpc": "NNMPC", "lmpc": "linear MPC", "pi": "PI", "nmpc": "ideal NMPC",
                    "open-loop": "no controller"}
#: The NNMPC "loses" a scenario when its IAE exceeds another controller's by more than
#: this fraction (2 %, the margin of issue 14's target).
LOSS_MARGIN = 0.02
#: An overshoot this many percentage points above the winner's is a reason.
_OVERSHOOT_POINTS = 2.0
#: TV(u) this many times the linear MPC's (issue 14's noise target) is a reason.
_TV_RATIO = 1.2
#: Offsets at reachable setpoints above this (mol/l, issue 14's settling target) are a reason.
_OFFSET = 0.02
#: A setpoint within this of the peak concentration (mol/l) is "near the peak".
_NEAR_PEAK = 0.15
#: The findings page of a run with no identification or closed-loop results.
NO_FINDINGS = "This run has no identification or closed-loop results to draw findings from."
_VERDICT_TEXT = {"passed": "pass", "failed": "FAIL", "insufficient data": "insufficient data"}


def _name(controller):
    return CONTROLLER_NAMES.get(controller, controller)


def _g(value, digits=4):
    """A number to `digits` significant digits in fixed-point notation, trailing zeros
    dropped (0.004316, 2.5, 2741, never 2.74e+03); 'n/a' for None or NaN."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    if isinstance(value, int) or value == 0:
        return str(int(value))
    decimals = max(0, digits - 1 - math.floor(math.log10(abs(float(f"{value:.{digits}g}")))))
    text = f"{value:.{decimals}f}"
    return text.rstrip("0").rstrip(".") if "." in text else text


def _pct(a, b):
    """How much `a` exceeds `b`, in percent of `b` (signed), as text: '4.9 %', '955 %'."""
    value = 100.0 * (a - b) / b if b else math.inf
    if not math.isfinite(value):
        return "n/a %"
    return (f"{value:+.0f}" if abs(value) >= 100 else f"{value:+.2g}") + " %"


def _structure(entry):
    s = entry.get("structure", {})
    n_in = s.get("n_inputs")
    net = f"{n_in}-{s.get('n_hidden')}-1" if n_in is not None else f"{s.get('n_hidden')} hidden"
    memory = s.get("input_memory")
    return (f"{net} NARX, na={s.get('n_output_lags')}, nb={s.get('n_input_lags')}"
            + (f", {_g(memory, 3)} s of input history" if memory is not None else "")
            + f", {s.get('loss')} loss, dt={_g(s.get('dt'))} s")


# ----------------------------------------------------------------------- the models
def _model_findings(summary):
    ident = summary.get("identification", {})
    config = summary.get("config", {})
    name = config.get("models", {}).get("nnmpc")
    if name not in ident:
        return []
    me = ident[name]
    k = me.get("k_step")
    dt = me["structure"].get("dt")
    n2 = config.get("nnmpc", {}).get("N2")
    text = (f"The NNMPC predicts with the '{name}' model ({_structure(me)}). Its {k}-step "
            f"NRMSE on the test record, the error it makes over its horizon N2 = {n2}, is "
            f"{_g(me.get('nrmse_k_step_test'))} (one step {_g(me.get('nrmse_one_step_test'))},"
            f" free run {_g(me.get('nrmse_free_run_test'))}).")
    same = {m: e for m, e in ident.items() if m != name and e["structure"].get("dt") == dt}
    other = {m: e for m, e in ident.items() if m != name and m not in same}
    if same:
        ranked = sorted(same.items(), key=lambda kv: kv[1].get("nrmse_k_step_test", math.inf))
        rivals = ", ".join(f"{m} {_g(e.get('nrmse_k_step_test'))}" for m, e in ranked)
        mine = me.get("nrmse_k_step_test", math.inf)
        best_other = ranked[0][1].get("nrmse_k_step_test", math.inf)
        if mine <= best_other:
            text += (f" That is the lowest of the models at the controller's sample time "
                     f"{_g(dt)} s ({rivals}): the reason it controls.")
        else:
            text += (f" The '{ranked[0][0]}' model predicts better at the same sample time "
                     f"({rivals}); '{name}' controls because the configuration names it "
                     "([models] nnmpc).")
    for m, e in other.items():
        text += (f" The '{m}' model runs at {_g(e['structure'].get('dt'))} s, so it cannot "
                 f"predict at the controller's {_g(dt)} s samples.")
    return [text]


def _paper_findings(summary):
    paper = summary.get("identification", {}).get("paper")
    if paper is None:
        return []
    one, k_err, free = (paper.get(f"nrmse_{kind}_test") for kind in
                        ("one_step", "k_step", "free_run"))
    k = paper.get("k_step")
    text = (f"The paper's network ({_structure(paper)}) has a test NRMSE of {_g(one)} one "
            f"step ahead, {_g(k_err)} {k} steps ahead and {_g(free)} in free run")
    if one is None or free is None:
        return [text + "."]
    ratio = free / one if one else math.inf
    if free >= 1.0:
        text += (f": in free run it is no better than the record's mean (NRMSE >= 1), "
                 f"{_g(ratio, 3)} times its one-step error.")
    elif ratio >= 2.0:
        text += f": its free-run error is {_g(ratio, 3)} times its one-step error."
    else:
        text += f": its free-run error stays within {_g(ratio, 3)} times the one-step error."
    if ratio >= 2.0:
        memory = paper["structure"].get("input_memory")
        tau = summary.get("plant", {}).get("level_time_constant")
        text += (" One step ahead it only extrapolates Cb from the measured samples; in free "
                 "run it feeds back its own predictions, and errors accumulate")
        if memory is not None and tau is not None and memory < tau:
            text += (f" because its {_g(memory, 3)} s of input history cannot tell the level h, "
                     f"whose time constant is about {_g(tau, 3)} s and which sets the "
                     "plant's gain (docs/design.md sections 1 and 8)")
        text += "."
        # the models with a longer input history that do better in free run
        longer = [(m, e) for m, e in summary["identification"].items()
                  if m != "paper" and e["structure"].get("input_memory") is not None
                  and memory is not None and e["structure"]["input_memory"] > memory
                  and e.get("nrmse_free_run_test") is not None
                  and e["nrmse_free_run_test"] < free]
        for m, e in longer:
            text += (f" The '{m}' model, with {_g(e['structure']['input_memory'], 3)} s of "
                     f"input history, reaches {_g(e['nrmse_free_run_test'])} in free run.")
    return [text]


def _verdicts(tests):
    """'0 of 7 pass, 7 FAIL (ee, ue, ...), N = 4998' for one record's tests."""
    if not tests:
        return "no tests"
    counts = {}
    for test in tests.values():
        counts.setdefault(test.get("verdict", "passed" if test.get("passed") else "failed"),
                          []).append(test)
    parts = [f"{sum(len(v) for k, v in counts.items() if k == 'passed')} of {len(tests)} pass"]
    failed = [t for t, v in tests.items() if v.get("verdict") == "failed"
              or (v.get("verdict") is None and not v.get("passed"))]
    if failed:
        parts.append(f"{len(failed)} FAIL ({', '.join(failed)})")
    short = [t for t, v in tests.items() if v.get("verdict") == "insufficient data"]
    if short:
        parts.append(f"{len(short)} insufficient data ({', '.join(short)})")
    n = sorted({int(v["n_samples"]) for v in tests.values() if v.get("n_samples") is not None})
    return ", ".join(parts) + (f"; N = {n[0]}" + (f"-{n[-1]}" if len(n) > 1 else "")
                               if n else "")


def _steady_state(check):
    """'steady states on w1 0.32-4.00 l/s: pass, max |e| 0.29 mol/l' (or what failed)."""
    text = f"steady states on w1 {check['u_min']:.2f}-{check['u_max']:.2f} l/s: "
    faults = [f"gain sign wrong on {a:.2f}-{b:.2f}" for a, b in check.get("wrong_sign", ())]
    if check.get("n_missing"):
        faults.append(f"none stable at {check['n_missing']} of {check['n_inputs']} inputs")
    text += "FAIL (" + ", ".join(faults) + ")" if faults else "pass"
    error = check.get("max_abs_error")
    return text + (f", max |e| {_g(error)} mol/l" if error is not None else "")


def _validation_findings(summary):
    out = []
    verdicts = []
    for name, entry in summary.get("identification", {}).items():
        tests = entry.get("billings") or {}
        verdicts += [v.get("verdict") for v in tests.values()]
        text = f"'{name}', test record: {_verdicts(tests)}"
        noisy = entry.get("billings_noisy_test")
        if noisy:
            text += (f"; with measurement noise of sigma {_g(entry.get('noise_std_noisy_test'))}"
                     f": {_verdicts(noisy)}")
        steady = entry.get("steady_state")
        if steady:
            text += f"; {_steady_state(steady)}"
        out.append(text + ".")
    if "failed" in verdicts:
        out.append("A failed test is structure a model misses, however small; the page "
                   "'Which model controls' says what each verdict means for control.")
    elif "insufficient data" in verdicts:
        out.append("Where the data are insufficient the tests have no power and say nothing "
                   "either way.")
    elif verdicts:
        out.append("Every model's residuals are white to the tests' resolution.")
    return out


#: Warnings that the sections above already state (their text starts so).
_STATED = ("model ", "scenario ")


def _warning_findings(summary):
    """The run's warnings that no section above states (failed steps, seeds, settings)."""
    return [w for w in summary.get("warnings") or [] if not w.startswith(_STATED)]


# ----------------------------------------------------------------- the closed loops
def _scored(runs):
    """The controllers that compete: every one but the run without a controller."""
    return {c: m for c, m in runs.items() if c != "open-loop" and m.get("iae") is not None}


def _score(runs):
    """The IAE that ranks a scenario's controllers, and how the findings name it: at the
    setpoints the simulated plant can hold when it cannot hold some (there the error is the
    plant's, and riding a transient above the peak scores better than holding it)."""
    if any(m.get("n_unreachable") for m in runs.values()) and all(
            m.get("iae_reachable") is not None for m in _scored(runs).values()):
        return "iae_reachable", "IAE at the setpoints it can hold"
    return "iae", "IAE"


def _scenario_tag(info):
    mismatch = info.get("plant_mismatch") or {}
    noise = info.get("noise_std") or 0.0
    tags = []
    if mismatch:
        tags.append("simulated plant " + ", ".join(f"{p} x{_g(f, 3)}"
                                                   for p, f in sorted(mismatch.items())))
    if noise:
        tags.append(f"noise sigma {_g(noise)}")
    return f" ({'; '.join(tags)})" if tags else ""


def _win_findings(summary):
    out = []
    scenarios = summary.get("scenarios", {})
    for scenario, runs in summary.get("closed_loop", {}).items():
        scored = _scored(runs)
        if not scored:
            continue
        key, label = _score(runs)
        ranked = sorted(scored.items(), key=lambda kv: kv[1][key])
        (win, wm), rest = ranked[0], ranked[1:]
        text = f"{scenario}{_scenario_tag(scenarios.get(scenario, {}))}: {_name(win)} has " \
               f"the lowest {label}, {_g(wm[key])}"
        if rest:
            second, sm = rest[0]
            text += (f", {_pct(sm[key], wm[key]).lstrip('+')} ahead of the {_name(second)} "
                     f"({_g(sm[key])})")
        if "nnmpc" in scored and win != "nnmpc":
            nn = scored["nnmpc"][key]
            refs = [f"{_pct(nn, scored[c][key])} vs the {_name(c)}"
                    for c in ("nmpc", "lmpc") if c in scored]
            text += f"; NNMPC {_g(nn)}" + (f" ({', '.join(refs)})" if refs else "")
        unreachable = max(m.get("n_unreachable", 0) for m in runs.values())
        if unreachable:
            n_seg = len(scenarios.get(scenario, {}).get("setpoints") or []) or None
            text += (f"; {unreachable}{f' of {n_seg}' if n_seg else ''} setpoint"
                     f"{'s' if (n_seg or unreachable) > 1 else ''} the simulated plant cannot "
                     "hold (not scored in the offsets)")
        out.append(text + ".")
    return out


def _loss_reasons(scenario, runs, info, plant):
    """Why the NNMPC is behind on one scenario, from the numbers that say so."""
    nn = runs["nnmpc"]
    others = {c: m for c, m in _scored(runs).items() if c != "nnmpc"}
    key = _score(runs)[0]
    best = min(others, key=lambda c: others[c][key])
    reasons = []
    if nn.get("failed_steps"):
        reasons.append(f"{nn['failed_steps']} failed controller steps")
    ref_os = others[best].get("max_overshoot", 0.0) or 0.0
    os_nn = nn.get("max_overshoot", 0.0) or 0.0
    if os_nn > ref_os + _OVERSHOOT_POINTS:
        text = (f"overshoot {_g(os_nn, 3)} % against the {_name(best)}'s {_g(ref_os, 3)} %")
        peak = plant.get("peak_Cb")
        near = [r for r in info.get("setpoints") or [] if peak is not None
                and 0 <= peak - r <= _NEAR_PEAK]
        if near:
            text += (f", with a setpoint ({_g(max(near))}) within {_g(peak - max(near), 2)} "
                     f"mol/l of the peak {_g(peak)}, where the gain falls to zero and a "
                     "model's gain error is largest relative to the gain")
        reasons.append(text)
    lm = runs.get("lmpc")
    if lm and lm.get("tv_u") and nn.get("tv_u") is not None \
            and nn["tv_u"] > _TV_RATIO * lm["tv_u"]:
        text = (f"TV(u) {_g(nn['tv_u'], 3)} against the linear MPC's {_g(lm['tv_u'], 3)} "
                f"({_g(nn['tv_u'] / lm['tv_u'], 2)}x)")
        if info.get("noise_std"):
            text += (f": under measurement noise of sigma {_g(info['noise_std'])} the NNMPC "
                     "passes more of the noise to the input")
        reasons.append(text)
    offset = nn.get("max_abs_offset_reachable")
    ref_off = others[best].get("max_abs_offset_reachable")
    if offset is not None and offset > _OFFSET and (ref_off is None or offset > ref_off):
        reasons.append(f"an offset of {_g(offset, 3)} mol/l at a reachable setpoint "
                       f"(the {_name(best)}: {_g(ref_off, 3)})")
    unsettled = nn.get("n_unsettled_reachable", 0)
    if unsettled > others[best].get("n_unsettled_reachable", 0):
        reasons.append(f"{unsettled} reachable setpoint segment{'s' if unsettled > 1 else ''} "
                       "it never settles in "
                       f"(the {_name(best)}: {others[best].get('n_unsettled_reachable', 0)})")
    if nn.get("n_unreachable"):
        reasons.append(f"{nn['n_unreachable']} setpoint{'s' if nn['n_unreachable'] > 1 else ''}"
                       " the simulated plant cannot hold"
                       + (" (a plant unlike the one the model was trained on)"
                          if info.get("plant_mismatch") else ""))
    return best, others[best], reasons


def _loss_findings(summary):
    out = []
    plant = summary.get("plant", {})
    for scenario, runs in summary.get("closed_loop", {}).items():
        scored = _scored(runs)
        if "nnmpc" not in scored or len(scored) < 2:
            continue
        key, label = _score(runs)
        nn = scored["nnmpc"][key]
        best, bm, reasons = _loss_reasons(scenario, runs,
                                          summary.get("scenarios", {}).get(scenario, {}), plant)
        if nn <= bm[key] * (1 + LOSS_MARGIN):
            continue
        text = (f"{scenario}: {label} {_g(nn)}, {_pct(nn, bm[key]).lstrip('+')} behind the "
                f"{_name(best)} ({_g(bm[key])})")
        text += (": " + "; ".join(reasons) + "." if reasons else
                 ": no overshoot, noise, offset or failure stands out; the difference is in "
                 "the transients (see the scenario's pages).")
        out.append(text)
    if not out and any("nnmpc" in _scored(r) for r in summary.get("closed_loop", {}).values()):
        out.append(f"Nowhere: on every scenario the NNMPC's IAE is within "
                   f"{_g(100 * LOSS_MARGIN)} % of the best controller's.")
    return out


def findings(summary):
    """The findings of a run, as headed paragraphs, from its summary alone.

    Parameters
    ----------
    summary : dict
        The ``summary.json`` content of a run (:func:`cstrctl.workflow.summary_dict`):
        ``identification``, ``closed_loop``, ``config``, and, when present, ``scenarios``
        (per scenario ``noise_std``, ``plant_mismatch`` and ``setpoints``), ``plant``
        (``peak_Cb``, ``level_time_constant``) and ``warnings``.

    Returns
    -------
    list of (str, list of str)
        ``(heading, paragraphs)`` in reading order; a section whose numbers are absent
        (a run without closed loops, say) is left out.
    """
    sections = [
        ("Which model controls, and why", _model_findings(summary)),
        ("The paper's network in free run", _paper_findings(summary)),
        ("Validation verdicts: correlation tests, steady states",
         _validation_findings(summary)),
        ("Who wins each scenario (IAE, lower is better)", _win_findings(summary)),
        ("Where the NNMPC loses, and why", _loss_findings(summary)),
        ("What else went wrong (the run's warnings)", _warning_findings(summary)),
    ]
    return [(heading, paragraphs) for heading, paragraphs in sections if paragraphs]


def findings_page_lines(summary):
    """:func:`findings` as the lines of a page: each heading, then its paragraphs.

    Parameters
    ----------
    summary : dict
        As for :func:`findings`.

    Returns
    -------
    list of (str, bool)
        ``(heading, True)``, then one ``("- paragraph", False)`` line per paragraph (not
        wrapped: the page wraps them), a blank line between two sections; empty when
        the run has no findings.
    """
    lines = []
    for heading, paragraphs in findings(summary):
        lines += [(heading, True), *((f"- {text}", False) for text in paragraphs),
                  ("", False)]
    return lines[:-1]


def findings_lines(summary, width=110):
    """:func:`findings_page_lines` as wrapped text (paragraphs indented under the dash).

    Parameters
    ----------
    summary : dict
        As for :func:`findings`.
    width : int, default=110
        Characters per paragraph line (headings are not wrapped).

    Returns
    -------
    list of str
    """
    lines = []
    for text, heading in findings_page_lines(summary):
        lines += [text] if heading or not text else \
            textwrap.wrap(text, width, subsequent_indent="  ")
    return lines
