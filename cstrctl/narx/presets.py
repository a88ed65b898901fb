"""The identified NARX models of a run: their structures, training data and fits.

- :data:`PAPER_PARAMS`, :func:`fit_paper_model`: the paper's 4-7-1 network, one-step LM
  at the data's 0.2 s.
- :data:`BEST_PARAMS`, :data:`BEST_DATA`, :func:`fit_best_model`: the best recipe found,
  a 5-s model with 200 s of input memory.
- :data:`CONTROL_PARAMS` (= :data:`TANK_PARAMS`), :data:`CONTROL_DATA`,
  :func:`fit_control_model`: the NNMPC's prediction model at the controller's 0.2 s,
  whose input memory is a tank filter, the level's own mass balance (see its comment).
- :data:`BLOCK_PARAMS`, :data:`FILTER_PARAMS`, :data:`FOCUS_PARAMS`: alternative control
  models at 0.2 s whose input memories are linear (block means of ``u``, banks of
  low-pass filters; not the default, see their comments).

What they give on the 2000-sample seed-1 test record is printed by
``python benchmarks/bench_narx.py``: the paper's structure predicts one step well but
drifts in free run, because the slow level ``h`` is only weakly visible in two
consecutive outputs; the best recipe gives the network 200 s of input history at a 5-s
sample time, from which ``h`` follows.
"""

from __future__ import annotations

from cstrctl.data import IdentificationConfig, concatenate_records, generate_identification_data
from cstrctl.narx._model import NARXModel

__all__ = ["BEST_DATA", "BEST_PARAMS", "BLOCK_PARAMS", "CONTROL_DATA", "CONTROL_PARAMS",
           "FILTER_PARAMS", "FOCUS_PARAMS", "PAPER_PARAMS", "TANK_PARAMS",
           "fit_best_model", "fit_control_model", "fit_paper_model"]


#: The paper's structure and training: 4-7-1, tanh, one-step LM (MATLAB's trainlm, 200
#: epochs) at the data's sample time.
PAPER_PARAMS = {"n_output_lags": 2, "n_input_lags": 2, "input_delay": 0,
                "hidden_layer_size": 7, "activation": "tanh", "loss": "one_step",
                "max_nfev": 200}

#: The best recipe found: a 5-s model (25 x 0.2 s) with 200 s of input memory
#: (40 input lags, 2 output lags), 42-7-1 tanh, one-step LM on the normal equations.
#: Why: the level h, invisible in Cb except through a badly conditioned inverse, is a
#: function of the input history alone (dh/dt = w1 + w2 - 0.2 sqrt(h), time constants
#: 5-200 s), so a long input window gives the network h directly; at 0.2 s that window
#: would need 1000 lags, at 5 s it needs 40 (block-averaging the input over 5 s costs
#: 0.75 % NRMSE on the test record with the exact plant).
BEST_PARAMS = {"n_output_lags": 2, "n_input_lags": 40, "input_delay": 0,
               "hidden_layer_size": 7, "activation": "tanh", "loss": "one_step",
               "sample_time_multiple": 25, "max_nfev": 600, "solver": "normal"}

#: Training data of the best recipe (passed to ``IdentificationConfig``): 100000 samples
#: of 0.2 s (20000 s, 4000 samples at the model's 5 s).
BEST_DATA = {"n_samples": 100_000, "seed": 2}


def fit_paper_model(train, *, random_state=0, **overrides):
    """The paper's 4-7-1 NARX trained by one-step LM on ``train`` (an IODataset).

    Parameters
    ----------
    train : IODataset
        Training record (the paper: 8000 samples).
    random_state : int, default=0
        Seed of the initial weights.
    **overrides
        Any :class:`NARXModel` parameter, replacing :data:`PAPER_PARAMS`.

    Returns
    -------
    NARXModel
        The fitted model, at the data's sample time.
    """
    return NARXModel(**{**PAPER_PARAMS, **overrides}, random_state=random_state).fit(train)


def fit_best_model(train=None, *, random_state=0, **overrides):
    """The best-found recipe: :data:`BEST_PARAMS` on :data:`BEST_DATA` by default.

    Parameters
    ----------
    train : IODataset, optional
        Training record at the plant's sample time; by default a fresh identification
        experiment of :data:`BEST_DATA` (MATLAB-style random steps) is simulated.
    random_state : int, default=0
        Seed of the initial weights.
    **overrides
        Any :class:`NARXModel` parameter, replacing :data:`BEST_PARAMS`.

    Returns
    -------
    NARXModel
        The fitted model. Its ``dt_`` is ``sample_time_multiple`` times the data's:
        resample records with :func:`cstrctl.data.decimate_io` before calling the
        prediction methods.
    """
    if train is None:
        train = generate_identification_data(IdentificationConfig(**BEST_DATA))
    return NARXModel(**{**BEST_PARAMS, **overrides}, random_state=random_state).fit(train)


#: Alternative control model, the default until the tank filter (:data:`TANK_PARAMS`)
#: replaced it: at the controller's 0.2 s, 2 output and 2 input lags plus 20 block means
#: of 50 samples (200 s of input memory, as the 5-s best model), 24-7-1 tanh, the network
#: predicting the increment y(t+1) - y(t); one-step LM, then LM on the stacked 1..25-step
#: errors of windows every 25 samples (5 s, the horizon over which the level's effect on
#: the gain shows). Why not the default: its free run and closed loop depend on the data
#: seed and on the machine's floating-point round-off (``benchmarks/bench_control_model.py
#: --recipes blocks control``, issue 10): on the seed-1 test record free runs of 0.07-4.1
#: NRMSE over data seeds 0-4 on one CPU (0.10-1.5 on another), the NNMPC +3 % to +214 %
#: of the ideal NMPC's IAE on ``steps``; the block means give the level a time constant
#: fixed in advance, so the model must read it from the output's slope.
BLOCK_PARAMS = {"n_output_lags": 2, "n_input_lags": 2, "input_delay": 0,
                "input_blocks": (20, 50), "hidden_layer_size": 7, "activation": "tanh",
                "predict_increment": True, "loss": "k_step", "horizon": 25,
                "window_stride": 25, "max_nfev": 100, "multistep_max_nfev": 60,
                "solver": "normal"}

#: Alternative control model, NOT the default (``NARXModel(**FILTER_PARAMS)``): 1 output
#: lag, 2 input lags and four first-order low-pass filters of ``u`` with time constants
#: 20, 50, 100 and 200 s (100-1000 samples of 0.2 s) over a 400-s kernel, 9-7-1 tanh predicting
#: the increment, one-step LM only, three initialisations kept by the free run of the
#: training record. Why: the filters carry the slow level ``h`` in four regressors, so
#: with one output lag the model simulates ``h`` from the inputs instead of reading it
#: from the output's slope. Measured (``benchmarks/bench_control_model.py``, issue 10):
#: free runs of 0.06-0.12 NRMSE on the seed-1 test record for some data seeds and
#: initial weights, 0.2-1.8 for others, and a closed loop that is worse than
#: :data:`BLOCK_PARAMS`' where the NNMPC holds ``u`` still (the filters then sit on
#: their diagonal, all equal to ``u``, which the training records with holds <= 100 s
#: rarely visit: the model's steady-state map is wrong there).
FILTER_PARAMS = {"n_output_lags": 1, "n_input_lags": 2, "input_delay": 0,
                 "input_filters": (100.0, 250.0, 500.0, 1000.0), "filter_length": 2000,
                 "hidden_layer_size": 7, "activation": "tanh", "predict_increment": True,
                 "loss": "one_step", "max_nfev": 100, "solver": "normal", "n_init": 3}

#: Alternative control model that simulates, NOT the default (issue 10): 1 output lag, 2
#: input lags and six low-pass filters of ``u`` (10, 20, 50, 100, 200 and 400 s; 50-2000
#: samples of 0.2 s) over a 400-s kernel, 9-10-1 tanh predicting the increment, one-step
#: LM (200 evaluations) weighted 100:1 to the rows with ``u >= 0.4`` and ``Cb >= 18.5``
#: (``focus_region``). Why: the increments of the training records are dominated by the
#: fast dynamics near an empty tank (long holds at small ``u``, ``1/h`` up to 1000 times
#: the control region's), so an unweighted fit spends its accuracy there, while the
#: free run's steady state sits where the control region's increments, 150 times smaller
#: than the distance to equilibrium they imply (``Cb``'s time constant ~30 s at 0.2 s),
#: cross zero. Measured (``benchmarks/bench_control_model.py --recipes focus``, issue 10;
#: data seeds 0-4): free runs of 0.03-0.08 NRMSE on the seed-1 test record and 7-step
#: errors below persistence's / 20 for four of five seeds in the default setting (seed
#: 1: 0.49), NNMPC within 1.1 % of the ideal NMPC on ``steps`` and ``matlab-demo`` for
#: seeds 2-4 but +27 % on ``steps`` at seed 0: after a hold at small ``u`` the filters
#: misjudge the fast-changing level and the model predicts the rise after a step up 2-5
#: times too fast, an error the Kalman bias estimate amplifies (the 2-output-lag
#: :data:`BLOCK_PARAMS` reads the level from the measured slope). Not the default:
#: it misses issue 10 item 1 at the default seed and item 2 on half the rows.
FOCUS_PARAMS = {"n_output_lags": 1, "n_input_lags": 2, "input_delay": 0,
                "input_filters": (50.0, 100.0, 250.0, 500.0, 1000.0, 2000.0),
                "filter_length": 2000, "hidden_layer_size": 10, "activation": "tanh",
                "predict_increment": True, "loss": "one_step", "max_nfev": 200,
                "solver": "normal", "focus_region": (0.4, 18.5), "focus_weight": 100.0}

#: The control model, a tank filter as input memory (issue 10): 1 output lag, 1 input
#: lag and the outflow of one tank filter of ``u``
#: (:func:`cstrctl.narx._embedding.tank_features`; ``tau_1 = 275`` samples = 55 s at
#: ``u = 1``, offset ``c = 0.1``) over a 600-s window, 3-10-1
#: tanh predicting the increment, one-step LM (200 evaluations) weighted 100:1 to the rows
#: with ``u >= 0.4`` and ``Cb >= 18.5`` (``focus_region``, see :data:`FOCUS_PARAMS`),
#: the rows with ``Cb < 15`` left out (``output_floor``: near an empty tank one sample's
#: increment reaches 10 mol/l). Why: the slow level ``h`` is the state the NARX must
#: carry; the linear memories (block means, :data:`FILTER_PARAMS`) give it a time constant
#: fixed in advance, while the level's runs from ~5 s (empty) to ~200 s (``w1 = 4``), so
#: after a hold at small ``u`` they misjudge it and the model predicts the rise after a
#: step 2-5 times too fast. The tank filter is the level's own equation, ``dh/dt = w1 +
#: w2 - 0.2 sqrt(h)`` (Torricelli's outflow of a gravity-drained tank), with ``w2`` and
#: the outflow coefficient of the plant's nominal parameters: prior knowledge of the
#: plant's structure, as a grey-box NARX may use; the network still learns the
#: concentration's dynamics and the level's effect on them from the data, and the model
#: predicts from the measured ``Cb`` and the input alone (the level is not measured).
#: With ``(Cb, u, q)`` the network sees the plant's whole state, so one lag of each
#: suffices. The filter starts each 600-s window at the steady state of its oldest input;
#: an error there decays with the level's time constant (``exp(-3)`` or better at
#: ``w1 <= 2``). Measured: see :data:`CONTROL_PARAMS`.
TANK_PARAMS = {"n_output_lags": 1, "n_input_lags": 1, "input_delay": 0,
               "input_tanks": ((275.0, 0.1),), "tank_length": 3000,
               "hidden_layer_size": 10, "activation": "tanh", "predict_increment": True,
               "loss": "one_step", "max_nfev": 200, "solver": "normal",
               "focus_region": (0.4, 18.5), "focus_weight": 100.0, "output_floor": 15.0}

#: The NNMPC's prediction model: :data:`TANK_PARAMS`. Measured
#: (``benchmarks/bench_control_model.py --recipes control``; data seeds 0-4, the seed-1
#: test record, an AMD EPYC machine; each model fitted as the run fits it, up to 4 times
#: until its steady states agree with the plant's, ``[models] control_fits``): default
#: setting, free runs 0.015-0.076 NRMSE, 7-step errors below persistence's / 16, the
#: NNMPC (its default estimate) +0.12 % to +0.82 % of the ideal NMPC's IAE on ``steps``
#: and -19 % to -17 % on ``matlab-demo`` (below the ideal where the ideal chases the
#: first setpoint, 22.83, above the plant's peak); ``--quick`` (25 000 long-hold
#: samples), free runs 0.025-0.080, ``steps`` +0.04 % to +0.17 %, ``matlab-demo`` -39 %
#: to +0.26 %. Fitted once (``--fits 1``), seed 4 was +2.8 % on ``steps``. The
#: block-mean recipe it replaced (:data:`BLOCK_PARAMS`) free-ran at 0.07-4.1 and was
#: +3 % to +214 % on ``steps``.
CONTROL_PARAMS = TANK_PARAMS

#: Training records of :func:`fit_control_model` (each passed to ``IdentificationConfig``,
#: concatenated as separate segments): MATLAB's 8000 samples (holds 5-20 s) and 50000
#: samples with holds of 5-100 s, long enough for the level to settle at small and large
#: inputs, so Cb and h visit the control region (h down to ~2 at w1 = 0).
CONTROL_DATA = ({"n_samples": 8000, "seed": 0},
                {"n_samples": 50_000, "seed": 10, "hold_max": 100.0})


def fit_control_model(train=None, *, random_state=0, **overrides):
    """The NNMPC's prediction model: :data:`CONTROL_PARAMS` on :data:`CONTROL_DATA`.

    A model at the data's (the controller's) sample time whose tank filter of the input
    carries the slow level ``h``, trained on the one-step errors of records that reach
    the control region (about 10 CPU s). One fit: a run fits it up to ``[models]
    control_fits`` times until its steady states agree with the plant's
    (:func:`cstrctl.workflow.stages.fit_until_at_rest`); with the defaults the first fit
    passes, so the two give the same model.

    Parameters
    ----------
    train : IODataset or sequence of IODataset, optional
        Training record(s) at the controller's sample time (several are concatenated as
        separate segments); by default the records of :data:`CONTROL_DATA` are simulated.
    random_state : int, default=0
        Seed of the initial weights.
    **overrides
        Any :class:`NARXModel` parameter, replacing :data:`CONTROL_PARAMS`.

    Returns
    -------
    NARXModel
        The fitted model. ``u_past`` of :meth:`NARXModel.predict_horizon` must hold
        ``n_input_history_`` (3000) inputs; the NNMPC keeps that history itself.
    """
    if train is None:
        train = [generate_identification_data(IdentificationConfig(**c))
                 for c in CONTROL_DATA]
    if isinstance(train, list | tuple):
        train = train[0] if len(train) == 1 else concatenate_records(train)
    return NARXModel(**{**CONTROL_PARAMS, **overrides}, random_state=random_state).fit(train)
