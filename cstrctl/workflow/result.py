"""What a run produced, before it is written: :class:`RunResult`."""

from __future__ import annotations

from dataclasses import dataclass, field

from cstrctl import reports
from cstrctl.plant import SteadyStateMap
from cstrctl.workflow.config import RunConfig

__all__ = ["RunResult"]


@dataclass(kw_only=True, eq=False)
class RunResult:
    """Everything a run produced (before it is written to disk).

    Parameters
    ----------
    config : RunConfig
        The configuration of the run.
    metadata : dict
        Versions, git commit, host, timings.
    steady_state_map : SteadyStateMap
        Every steady state of the plant.
    data, train, validation, test : IODataset
        The identification record, its time-ordered split, and the test record.
    test_noisy : IODataset or None
        The test record with measurement noise (``config.validation.noise_std``).
    best_train, best_validation : IODataset
        The record of the best recipe, split in time order.
    control_train, control_validation : IODataset
        The control model's training records (joined) and its held-out record.
    models : dict
        ``{structure: NARXModel}``; ``"paper"`` is the 4-7-1 network, ``"best"`` the best
        recipe, ``"control"`` the NNMPC's model (``config.models``).
    identification : dict
        ``{structure: ValidationResult}`` (see :func:`cstrctl.validation.validate_model`).
    identification_noisy : dict
        ``{structure: ValidationResult}`` on the noisy test record (record
        ``"test_noisy"``); empty without one.
    steady_states : dict
        ``{structure: SteadyStateCheck}``: each model's steady states against the plant's
        on the inputs of the control region (:func:`cstrctl.validation.check_steady_states`,
        :func:`cstrctl.workflow.stages.operating_inputs`); empty when the plant rests
        below the lowest setpoint at every input.
    sweep : cstrctl.narx.SweepResult or None
        The hidden-size sweep.
    closed_loop : dict
        ``{scenario: {controller: ClosedLoopResult}}``.
    """

    config: RunConfig
    metadata: dict = field(default_factory=dict)
    steady_state_map: SteadyStateMap | None = None
    data: object = None
    train: object = None
    validation: object = None
    test: object = None
    test_noisy: object = None
    best_train: object = None
    best_validation: object = None
    control_train: object = None
    control_validation: object = None
    models: dict = field(default_factory=dict)
    identification: dict = field(default_factory=dict)
    identification_noisy: dict = field(default_factory=dict)
    steady_states: dict = field(default_factory=dict)
    sweep: object = None
    closed_loop: dict = field(default_factory=dict)

    def summary(self):
        """Tables of the identification errors and of the closed-loop metrics.

        Returns
        -------
        str
        """
        lines = []
        if self.identification:
            lines.append(f"{'structure':<10}{'record':<12}{'1-step':>9}{'k-step':>9}"
                         f"{'free run':>10}  Billings (test)")
            for name, val in self.identification.items():
                for record in val.datasets:
                    tests = val.correlation[record]
                    lines.append(
                        f"{name:<10}{record:<12}"
                        + "".join(f"{val.statistics(record, kind).nrmse:>9.4f}"
                                  for kind in ("one_step", "k_step"))
                        + f"{val.statistics(record, 'free_run').nrmse:>10.4f}  "
                        + (f"{tests.n_passed}/{len(tests)} passed, "
                           f"{len(tests.insufficient)} insufficient data (N = "
                           f"{tests.n_samples})" if record == "test" else "")
                        + (self._noisy_text(name) if record == "test" else ""))
            lines.append("")
        if self.closed_loop:
            lines.append(f"{'scenario':<13}{'controller':<11}{'IAE':>9}{'ISE':>9}{'TV(u)':>8}"
                         f"{'overshoot %':>12}{'failed':>7}{'ms/step':>9}")
            for scenario, runs in self.closed_loop.items():
                for name, res in runs.items():
                    m = res.metrics()
                    lines.append(f"{scenario:<13}{name:<11}{m.iae:>9.3f}{m.ise:>9.3f}"
                                 f"{m.tv_u:>8.2f}{m.max_overshoot:>12.2f}{m.n_failed:>7}"
                                 f"{m.solve_ms_median:>9.3f}")
        return "\n".join(lines)

    def _noisy_text(self, name):
        val = self.identification_noisy.get(name)
        if val is None:
            return ""
        tests = next(iter(val.correlation.values()))
        return (f"; {tests.n_passed}/{len(tests)} passed with noise "
                f"{self.config.validation.noise_std:g}")

    def plot(self, scenario, controllers=None):
        """Every controller (or the named ones) on one scenario: output, input, level.

        Delegates to :func:`cstrctl.reports.closed_loop_figure`.

        Parameters
        ----------
        scenario : str
            A scenario of the run.
        controllers : sequence of str, optional
            Controllers to draw, in order; all of the run's by default.

        Returns
        -------
        matplotlib.figure.Figure
        """
        runs = self.closed_loop[scenario]
        names = tuple(runs) if controllers is None else tuple(controllers)
        return reports.closed_loop_figure(
            scenario, runs, names, "every controller" if controllers is None else
            ", ".join(names), reports.controller_labels(self.config, self.models))
