"""Names shared by the library, its configuration and the command line (stdlib only).

Every choice list of the package is declared here once: the classes that check a value
against it, the run configuration and the ``cstrctl`` parser all read these tuples, so
``cstrctl --help`` can list them without importing numpy, scikit-learn or cvxpy.
"""

__all__ = [
    "ACTIVATIONS",
    "BIAS_CORRECTIONS",
    "CONTROLLERS",
    "CSV_DELIMITERS",
    "DATA_FORMATS",
    "DECIMAL_MARKS",
    "DEFAULT_METHOD",
    "EXCITATIONS",
    "LM_SOLVERS",
    "LOSSES",
    "MAT_LAYOUTS",
    "METHODS",
    "MISMATCH_PARAMETERS",
    "MODEL_PRESETS",
    "PREDICTION_KINDS",
    "QP_INTERFACES",
    "SCENARIOS",
    "SWEEP_CRITERIA",
    "SWEEP_ENGINES",
    "VALIDATION_METRICS",
]

#: Controllers of a run, in the order of the report and of ``summary.json``.
CONTROLLERS = ("nnmpc", "lmpc", "pi", "nmpc", "open-loop")

#: Built-in closed-loop scenarios (defined in :mod:`cstrctl.simulation`).
SCENARIOS = ("matlab-demo", "steps", "disturbance", "near-peak", "falling-branch")

#: Optimisers of the NNMPC and the ideal NMPC.
METHODS = ("L-BFGS-B", "SLSQP", "trf", "gauss-newton", "matlab")

#: The optimiser every MPC, configuration and command uses unless told otherwise.
DEFAULT_METHOD = "gauss-newton"

#: Output-bias corrections of the NNMPC (its default is set in NNMPCConfig);
#: ``'input-kalman'`` also estimates a disturbance that enters with the input.
BIAS_CORRECTIONS = ("none", "one-step", "parallel", "kalman", "input-kalman")

#: How the linear MPC hands its QP to OSQP: directly (``'osqp'``, the default) or through
#: its cvxpy formulation (``'cvxpy'``, the readable reference path).
QP_INTERFACES = ("osqp", "cvxpy")

#: Identified NARX models of a run (:mod:`cstrctl.narx.presets`).
MODEL_PRESETS = ("paper", "best", "control")

#: Training losses of :class:`cstrctl.narx.NARXModel`.
LOSSES = ("one_step", "k_step", "free_run")

#: Hidden-layer activations of the NARX network.
ACTIVATIONS = ("tanh", "logistic")

#: Levenberg-Marquardt implementations (scipy's MINPACK, or the normal equations).
LM_SOLVERS = ("minpack", "normal")

#: What early stopping of a NARX fit watches.
VALIDATION_METRICS = ("loss", "free_run")

#: Validation errors that pick the hidden-size sweep's best size.
SWEEP_CRITERIA = ("val_one_step", "val_k_step", "val_free_run")

#: Prediction kinds of the validation (one-step, k-step and free-run).
PREDICTION_KINDS = ("one_step", "k_step", "free_run")

#: Input signals of an identification experiment.
EXCITATIONS = ("random_steps", "aprbs", "prbs")

#: File formats :meth:`cstrctl.data.IODataset.from_file` and ``cstrctl import`` read.
DATA_FORMATS = ("csv", "mat", "npz")

#: Field delimiters of a CSV file, by the name the command line takes.
CSV_DELIMITERS = {"comma": ",", "semicolon": ";", "tab": "\t"}

#: Decimal marks of the numbers in a CSV file.
DECIMAL_MARKS = (".", ",")

#: How :meth:`cstrctl.data.IODataset.to_mat` stores ``u`` and ``y``: numeric column
#: vectors, or 1xN cell arrays of scalars (MATLAB's ``con2seq`` layout of ``narxnet`` data).
MAT_LAYOUTS = ("vector", "cell")

#: Plant parameters a robustness sweep may scale in the simulated plant (mismatch).
MISMATCH_PARAMETERS = ("k1", "k2", "Cb1", "Cb2", "w2")

#: Engines of ``cstrctl sweep``: joblib's loky processes, a Dask ``LocalCluster``, an
#: existing Dask cluster reached through its scheduler's address.
SWEEP_ENGINES = ("loky", "dask-local", "dask")
