"""The identification pages of a run's report: predictions, correlation tests, tables.

Per model the validation figures (one-step, k-step, free run) and the correlation tests;
the identification table (sample time, structure, weights, NRMSE per record, the verdicts
with their N, noise-free and on the noisy test record), the table of every test, and the
page saying which model the NNMPC predicts with, why, and what each verdict means for
control (docs/design.md sections 5 and 8).
"""

from __future__ import annotations

import collections
import functools
import textwrap
import types

import numpy as np

from cstrctl._validate import int_seed
from cstrctl.narx._embedding import block_lengths
from cstrctl.reports._pages import PAGE_SIZE, table_figure, text_figure

__all__ = ["correlation_n_samples", "correlation_verdict", "identification_pages",
           "identification_tables", "steady_state_cell", "structure_cell", "structure_text"]


def structure_text(name, model):
    """One line describing a NARX model's structure.

    Parameters
    ----------
    name : str
        The model's name in the run (``'paper'``, ...).
    model : NARXModel
        A fitted model.

    Returns
    -------
    str
        E.g. ``'paper: 4-7-1 NARX (na=2, nb=2, nk=0, dt=0.2 s), one_step loss'``.
    """
    memory = "".join(f", {part}" for part in _input_memory(model))
    return (f"{name}: {model.n_network_inputs}-{model.hidden_layer_size}-1 NARX "
            f"(na={model.n_output_lags}, nb={model.n_input_lags}, nk={model.input_delay}"
            f"{memory}, dt={model.dt_:g} s), {model.loss} loss")


_KINDS = (("one_step", "one-step-ahead (figures 4-5)"), ("k_step", "k-step-ahead"),
          ("free_run", "free-run simulation"))


def _validation_figure(val, kind, text, title):
    fig = val.plot(kind)
    fig.set_size_inches(*PAGE_SIZE)
    fig.suptitle(f"{text}\n{title} prediction on training, validation and test data")
    return fig


def _correlation_figure(val, text):
    fig = val.plot_correlations("test")
    fig.set_size_inches(*PAGE_SIZE)
    fig.suptitle(f"{text}\nBillings-Voon (and Billings-Zhu) correlation tests of the "
                 f"one-step residuals, test data (N = {val.correlation['test'].n_samples})")
    return fig


def identification_pages(report, result):
    """Add the validation and correlation figures of every model to `report`."""
    for name, val in result.identification.items():
        text = structure_text(name, result.models[name])
        for kind, title in _KINDS:
            if kind == "k_step":
                title = f"{val.k}-step-ahead ({val.k * val.dt:g} s)"
            report.add(f"validation-{name}-{kind.replace('_', '-')}",
                       functools.partial(_validation_figure, val, kind, text, title))
        report.add(f"correlation-{name}", functools.partial(_correlation_figure, val, text))


def correlation_verdict(test):
    """The verdict of one correlation test: ``'passed'``, ``'failed'`` or ``'insufficient data'``.

    Parameters
    ----------
    test : CorrelationTest
        A test of :func:`cstrctl.validation.correlation_tests`; its ``verdict`` when it has
        one, else ``'passed'`` or ``'failed'`` from ``passed``.

    Returns
    -------
    str
    """
    verdict = getattr(test, "verdict", None)
    if verdict is None:
        verdict = "passed" if test.passed else "failed"
    return str(verdict)


def correlation_n_samples(test, tests):
    """The number of samples ``N`` a correlation test's verdict rests on.

    Parameters
    ----------
    test : CorrelationTest
        The test; its ``n_samples`` when it has one.
    tests : CorrelationTestResult
        The tests of the record, whose ``n_samples`` (the residual record's length) is
        used otherwise.

    Returns
    -------
    int
    """
    n = getattr(test, "n_samples", None)
    return int(tests.n_samples if n is None else n)


_VERDICTS = (("passed", "pass"), ("failed", "FAIL"), ("insufficient data", "insufficient data"))


def _tests_cell(tests):
    """'7 pass; N 9975', '5 pass, 2 FAIL; N 9975': the verdicts of one record's tests."""
    counts = collections.Counter(correlation_verdict(t) for t in tests)
    parts = [f"{counts.pop(v)} {text}" for v, text in _VERDICTS if v in counts]
    parts += [f"{n} {v}" for v, n in counts.items()]  # a verdict this report does not know
    n = sorted({correlation_n_samples(t, tests) for t in tests})
    return ", ".join(parts) + f" of {len(tests)}; N {n[0]}" + (f"-{n[-1]}" if len(n) > 1
                                                                else "")


def _test_cell(test, n_row):
    verdict = correlation_verdict(test)
    text = dict(_VERDICTS).get(verdict, verdict)
    cell = text if verdict == "insufficient data" else \
        f"{test.n_outside}/{test.n_counted} (<= {test.threshold}) {text}"
    n = correlation_n_samples(test, types.SimpleNamespace(n_samples=n_row))
    return cell + (f", N {n}" if n != n_row else "")


def structure_cell(model):
    """The structure of a NARX model in a table cell: network, lags, blocks, loss.

    Parameters
    ----------
    model : NARXModel
        A fitted model.

    Returns
    -------
    str
        E.g. ``'3-10-1, na=1 nb=1 nk=0 + 1 tank filter, one_step loss'``.
    """
    memory = "".join(f" + {part}" for part in _input_memory(model))
    return (f"{model.n_network_inputs}-{model.hidden_layer_size}-1, na={model.n_output_lags} "
            f"nb={model.n_input_lags} nk={model.input_delay}{memory}, {model.loss} loss")


def _input_memory(model):
    """The model's input memory besides its lags, e.g. ``['1 tank filter']``."""
    counts = ((len(block_lengths(model._blocks())), "block mean"),
              (len(model.input_filters or ()), "low-pass filter"),
              (len(model.input_tanks or ()), "tank filter"))
    return [f"{n} {what}{'s' if n > 1 else ''}" for n, what in counts if n]


def steady_state_cell(check):
    """'pass, 0.29', 'FAIL sign, 2.6', 'FAIL unstable 30/41': one model's steady states.

    Parameters
    ----------
    check : SteadyStateCheck
        The model's check (:func:`cstrctl.validation.check_steady_states`).

    Returns
    -------
    str
    """
    error = f"{check.max_error:.2g}" if np.isfinite(check.max_error) else ""
    if check.verdict == "passed":
        return f"pass, {error}"
    faults = (["sign"] if check.wrong_sign else []) + (
        [f"unstable {check.missing.size}/{check.u.size}"] if check.missing.size else [])
    return "FAIL " + " ".join(faults) + (f", {error}" if error else "")


def _noisy_tests(result, name):
    val = result.identification_noisy.get(name)
    return None if val is None else next(iter(val.correlation.values()))


def identification_tables(report, result):
    """Add the identification table, the tests' table and the verdicts' page to `report`."""
    noisy = bool(result.identification_noisy)
    sigma = result.config.validation.noise_std
    k = next(iter(result.identification.values())).k
    header = ["model", "dt (s)", "structure", "weights", "record", "NRMSE\n1-step",
              f"NRMSE\n{k}-step", "NRMSE\nfree run", "correlation tests\nnoise-free"] + \
        ([f"correlation tests\nnoise sigma {sigma:g}"] if noisy else [])
    checks = result.steady_states
    if checks:
        header.append("steady states\nmax |e| (mol/l)")
    rows = []
    for name, val in result.identification.items():
        model = result.models[name]
        n_in = model.n_network_inputs
        for i, record in enumerate(val.datasets):
            row = [name, model.dt_, structure_cell(model),
                   model.hidden_layer_size * (n_in + 2) + 1] if i == 0 else [""] * 4
            row += [record] + [val.statistics(record, kind).nrmse for kind, _ in _KINDS]
            row.append(_tests_cell(val.correlation[record]))
            if noisy:
                tests = _noisy_tests(result, name)
                row.append(_tests_cell(tests) if record == "test" and tests else "")
            if checks:
                row.append(steady_state_cell(checks[name]) if i == 0 and name in checks
                           else "")
            rows.append(row)
    grid = next(iter(checks.values())).u if checks else None
    report.add("identification-statistics", functools.partial(
        table_figure, "Identification: structure, NRMSE = RMSE / std(y), correlation tests",
        header, rows,
        notes=f"Each model at its own sample time dt; weights = hidden (inputs + 2) + 1. NRMSE "
              f"of one-step, {k}-step-ahead ({k} samples at dt) and free-run predictions on "
              "the model's training block, its validation block (last 25 % of its record; "
              "for the control model a held-out long-hold record) and the common test "
              "record; 0 is perfect, 1 is no better than the mean. Correlation tests: the "
              "verdicts of the 5 Billings-Voon + 2 Billings-Zhu tests (pass, FAIL or "
              "insufficient data) and the residual samples N they rest on"
              + (f"; on the test record also with white measurement noise of sigma {sigma:g} "
                 "mol/l on Cb (the page 'Which model controls' says what each verdict means "
                 "for control)" if noisy else "")
              + (f". Steady states: each model's stable steady state on {grid.size} held "
                 f"inputs w1 from {grid[0]:.2f} to {grid[-1]:.2f} l/s (where the plant rests "
                 "at or above the lowest setpoint) against the plant's, the largest error; "
                 "FAIL where the slope of its map has the wrong sign (sign) or no steady "
                 "state is stable (unstable)." if checks else ".")), png=False)
    first = next(iter(result.identification.values())).correlation["test"]
    header = ["model", "record", "N"] + [t.text for t in first]
    rows = []
    for name, val in result.identification.items():
        records = [(record, val.correlation[record]) for record in ("training", "test")]
        if _noisy_tests(result, name) is not None:
            records.append((f"test, noise {sigma:g}", _noisy_tests(result, name)))
        for record, tests in records:
            rows.append([name, record, tests.n_samples]
                        + [_test_cell(t, tests.n_samples) for t in tests])
    report.add("billings-tests", functools.partial(
        table_figure, "Correlation tests: lags outside the 95 % band / lags counted (allowed)",
        header, rows,
        notes="Band +-1.96/sqrt(N), correlations with the mean removed. A test fails when "
              "one of three parts rejects, each at alpha/3 under a white residual's null: "
              "the count of lags outside (shown, with its allowed maximum), the largest "
              "correlation at the lags |tau| <= 3, or the largest at any lag; so a count "
              "within its bound can still FAIL (docs/design.md section 5). 'insufficient "
              "data': too few samples for the test to have power. N = residual samples of "
              "the record (a test's own N is given where it differs)."), png=False)
    report.add("which-model-controls", functools.partial(
        text_figure, "Which model controls, and what the verdicts mean for control",
        _verdict_lines(result), fontsize=10), png=False)


def _why(name, model, config):
    """Why the NNMPC predicts with `model`, from what it is (docs/design.md section 8)."""
    parts = [f"it runs at the controller's sample time ({model.dt_:g} s)"]
    if model.input_tanks is not None:
        parts.append("its tank filter of the input, the level's own mass balance, carries "
                     "the slow level h (a function of the input history alone)")
    elif model.input_blocks is not None or model.input_filters is not None:
        parts.append("its input memory (block means or low-pass filters) carries the slow "
                     "level h (a function of the input history alone)")
    if model.loss == "k_step":
        parts.append(f"it is trained on the 1..{model.horizon}-step prediction errors")
    elif model.loss == "free_run":
        parts.append(f"it is trained on {model.horizon}-step free-run errors")
    text = ", ".join(parts[:-1]) + (" and " if len(parts) > 1 else "") + parts[-1] + "."
    if name == "control":
        text += (" Its records are the run's training record and a long-hold record (input "
                 f"holds up to {config.control_data.hold_max:g} s) that reaches the control "
                 "region, where the paper's network, trained on holds of 5-20 s, mispredicts "
                 "the gain (docs/design.md section 8).")
    else:
        text = f"it is chosen in the configuration ([models] nnmpc = '{name}'); " + text
    return text[0].upper() + text[1:]


def _steady_state_text(check):
    """What the NNMPC's model does on held inputs, and what that means for control."""
    text = (f"On inputs held from {check.u[0]:.2f} to {check.u[-1]:.2f} l/s (where the plant "
            "rests at or above the lowest setpoint) ")
    parts = [f"the model comes to rest within {check.max_error:.2g} mol/l of the plant's "
             "steady state"] if np.isfinite(check.max_error) else []
    parts += [f"the model: {problem}" for problem in check.problems()]
    text += "; ".join(parts) + ". "
    return text + ("The NNMPC reads this map where it holds the plant at rest: its estimate "
                   "starts the model at rest on it and its peak guard limits the setpoint to "
                   "its maximum. Its predictions over the horizon rest on the model's "
                   "short-term response instead, so a static map that is off (in level, or "
                   "in the sign of its slope) shows at rest and near the peak rather than "
                   "in the transients.")


def _fits_text(model, config, check):
    """Which of the control model's fits the run kept (``[models] control_fits``)."""
    n_fits = config.models.control_fits
    first = int_seed(config.models.control.params.get("random_state"))
    kept = int_seed(model.random_state)
    if n_fits == 1 or first is None or kept is None:
        return ""
    made = (kept - first) // model.n_init + 1  # the fits' seeds step by n_init
    if check.verdict != "passed":
        return (f" None of its {n_fits} fits (from random_state {first} on) rests where the "
                "plant does on every held input; the run keeps the first.")
    if made == 1:
        return f" Its first fit (random_state {first}) passed, of at most {n_fits}."
    return (f" The run kept its fit {made} of at most {n_fits} (random_state {kept}; "
            "[models] control_fits), the first that rests where the plant does; the "
            "earlier fits do not.")


def _paragraph(text, width=112):
    return [*textwrap.wrap(text, width), ""]


def _verdict_lines(result):
    """The text page: the NNMPC's model and why, and the meaning of each verdict."""
    config = result.config
    name = config.models.nnmpc
    lines = ["The NNMPC's prediction model", ""]
    if name in result.models and name in result.identification:
        model, val = result.models[name], result.identification[name]
        k = val.k
        stats = {kind: val.statistics("test", kind).nrmse for kind, _ in _KINDS}
        lines += _paragraph(
            f"The NNMPC predicts with the {name} model, a "
            f"{structure_text(name, model).split(': ', 1)[1]}. "
            + _why(name, model, config)
            + f" On the test record its NRMSE is {stats['one_step']:.4g} "
            f"one step ahead, {stats['k_step']:.4g} {k} steps ({k * val.dt:g} s) ahead and "
            f"{stats['free_run']:.4g} in free run; correlation tests: "
            f"{_tests_cell(val.correlation['test'])}. The NNMPC restarts every prediction "
            f"from the measured outputs over its horizon N2 = {config.nnmpc.N2}, so the "
            f"{k}-step error is the one it sees; the free-run error says whether the model "
            "could also stand in for the plant in a simulation.")
        if name in result.steady_states:
            check = result.steady_states[name]
            lines += _paragraph(_steady_state_text(check)
                                + (_fits_text(model, config, check) if name == "control"
                                   else ""))
    sigma = config.validation.noise_std
    lines += ["What the correlation-test verdicts mean for control", ""]
    lines += _paragraph(
        "Noise-free test record: the model's one-step residuals on the exact plant output. "
        "A failed test is structure the model misses, however small: a peak of phi_ee at "
        "small lags is missing dynamics, the nonlinear tests a missed nonlinearity. A pass "
        "on a long record means the model explains the data to the resolution of the test; "
        "'insufficient data' means the record is too short for the test to have power, and "
        "says nothing either way.")
    if result.identification_noisy:
        lines += _paragraph(
            f"Noisy test record (white noise v of sigma {sigma:g} mol/l on Cb, read by the "
            "model as a controller reads its sensor): the tests of the residual against the "
            "input (phi_ue, phi_u2'e, phi_(ye)'u2'; v is independent of u) say whether the "
            "missed structure is still visible above measurement noise of that size, that is "
            "whether it matters at the sensor's resolution: a model that fails them "
            "noise-free and passes them here misses, one step ahead, only what the sensor "
            "cannot see (over the controller's horizon such errors add up: compare the "
            "k-step NRMSE). The other tests also see the noise itself: the model reads noisy "
            "outputs, so its residual holds v(t) - sum_i df/dy(t-i) v(t-i) besides its model "
            "error (for y(t+1) = a y(t) + b u(t): v(t+1) - a v(t), phi_ee(1) = -a/(1 + a^2)), "
            "coloured even for an exact model (phi_ee, phi_e(eu)), its variance following "
            "the operating point through df/dy (phi_u2'e2, phi_(ye)'e2'). Their failure alone "
            "says the one-step predictor has no noise model (NARMAX would add one) and the "
            "controller's predictions start from noisy measurements, not that the dynamics "
            "are wrong.")
    return lines
