"""What ``cstrctl control`` and ``cstrctl bench`` share: the run's configuration, plant,
the NNMPC's model and the controllers, built by the workflow's own factories."""

from __future__ import annotations

import sys

from cstrctl.narx import NARXModel
from cstrctl.plant import CSTR
from cstrctl.workflow import fit_model, load_config, make_controllers, make_record, model_records

__all__ = ["controllers", "nnmpc_models", "run_setup", "select_scenarios"]


def nnmpc_models(config, path):
    """``{name: model}`` for the NNMPC: loaded from `path`, else fitted as the run does.

    Parameters
    ----------
    config : RunConfig
        The run's configuration, with all its scenarios (their setpoints decide the
        control region on which the control model's steady states are checked, so the
        model is the run's whichever scenarios a command runs); the NNMPC predicts with
        ``config.models.nnmpc``.
    path : str or None
        A model written by ``NARXModel.save``.

    Returns
    -------
    dict
    """
    name = config.models.nnmpc
    if path is not None:
        return {name: NARXModel.load(path)}
    print(f"fitting the run's {name} model of the NNMPC as `cstrctl run` does "
          f"(--model MODEL.npz skips this)", file=sys.stderr)
    train, _ = model_records(config, name, make_record(config, "data"))
    return {name: fit_model(config, name, train)}


def controllers(config, plant, models, name, methods):
    """``{label: factory}`` for one controller name (nnmpc and nmpc: one per method).

    Parameters
    ----------
    config : RunConfig
        The run's configuration.
    plant : CSTR
        The plant.
    models : dict
        The NNMPC's model (:func:`nnmpc_models`); only read for ``'nnmpc'``.
    name : str
        A controller of :data:`cstrctl._constants.CONTROLLERS`.
    methods : sequence of str
        Optimisers of the NNMPC and the ideal NMPC.

    Returns
    -------
    dict
    """
    if name in ("nnmpc", "nmpc"):
        label = "NNMPC" if name == "nnmpc" else "ideal NMPC"
        return {f"{label} ({m})": make_controllers(
                    config.replace(nnmpc={"method": m}, nmpc={"method": m}), plant,
                    models)[name]
                for m in methods}
    labels = {"lmpc": "linear MPC", "pi": f"PI (SIMC, tau_c={config.pi.tau_c:g} s)",
              "open-loop": "open loop"}
    return {labels[name]: make_controllers(config, plant, models)[name]}


def run_setup(args):
    """The run's configuration (``--config``, ``--quick``) and its plant.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed options; ``config`` (a TOML file or None) and ``quick`` as
        ``cstrctl run`` takes them.

    Returns
    -------
    config : RunConfig
        ``load_config(args.config)``, its :meth:`~RunConfig.quick` variant with
        ``--quick``.
    plant : CSTR
    """
    config = load_config(args.config)  # every key checked before any work
    if args.quick:
        config = config.quick()
    return config, CSTR(config.plant)


def select_scenarios(config, names, option):
    """The configuration with only the scenarios `names`: presets, the config's own
    ``[[scenarios.custom]]`` tables and its mismatch scenarios, by name.

    Parameters
    ----------
    config : RunConfig
        The run's configuration.
    names : sequence of str
        Scenario names, in order.
    option : str
        The command-line option that gave them (for the error).

    Returns
    -------
    RunConfig

    Raises
    ------
    ValueError
        Naming `option`, if a name is none of the config's scenarios.
    """
    try:
        changes = config.scenarios.selection(names)
    except ValueError as exc:
        raise ValueError(f"`{option}`: {exc}") from None
    return config.replace(scenarios=changes)
