"""The scenario families of docs/design.md section 3: plant mismatch and measurement noise.

:func:`mismatch_family` and :func:`mismatch_scenario` (the simulated plant's ``k1, k2,
Cb1, Cb2, w2`` off their nominal values), :func:`noise_scenarios` (measurement noise
levels and seeds).
"""

from __future__ import annotations

import numpy as np

from cstrctl._constants import MISMATCH_PARAMETERS
from cstrctl._validate import check_finite_positive, check_int
from cstrctl.plant import CSTR
from cstrctl.scenarios._presets import map_setpoints, scenario
from cstrctl.scenarios._record import MAX_SAMPLES, Scenario, _check_mismatch, _staircase

__all__ = ["MISMATCH_HOLD", "MISMATCH_SETPOINTS", "NOISE_LEVELS", "mismatch_family",
           "mismatch_label", "mismatch_scenario", "noise_scenarios"]

#: Setpoints of :func:`mismatch_scenario` on the default plant (moved onto another nominal
#: plant by :func:`map_setpoints`): ``"peak"`` is just below the true peak; 21.5
#: (near the nominal peak) is unreachable when the mismatch moves the peak below it, and
#: 20.5 after it shows whether the loop recovers from the falling branch.
MISMATCH_SETPOINTS = (21.0, "peak", 20.0, 21.5, 20.5)
#: How far below the true plant's peak the ``"peak"`` setpoint lies (mol/l).
MISMATCH_PEAK_MARGIN = 0.1
#: Hold of each setpoint of :func:`mismatch_scenario` (s): the level's slow mode has a
#: time constant of about 55 s near ``w1 = 1`` (``10 sqrt(h)``), so 20 s holds end long
#: before it settles; 200 s is about four time constants.
MISMATCH_HOLD = 200.0
#: Measurement-noise standard deviations of :func:`noise_scenarios` (mol/l).
NOISE_LEVELS = (0.01, 0.02, 0.05)


def mismatch_label(plant_mismatch) -> str:
    """A short label of mismatch factors, e.g. ``"k1 x1.1, Cb1 x0.9"``; ``"nominal"``.

    Parameters
    ----------
    plant_mismatch : mapping of str to float or sequence of (str, float)
        Factors, as :class:`Scenario` takes them.

    Returns
    -------
    str
        The factors in the order of :data:`MISMATCH_PARAMETERS`.
    """
    items = _check_mismatch(plant_mismatch)
    if not items:
        return "nominal"
    order = {name: i for i, name in enumerate(MISMATCH_PARAMETERS)}
    return ", ".join(f"{name} x{factor:g}"
                     for name, factor in sorted(items, key=lambda item: order[item[0]]))


def mismatch_family(*, levels=(0.8, 0.9, 1.1, 1.2), n_combined=6, spread=0.2, seed=0):
    """The mismatch family of docs/design.md section 3: single and combined factors.

    Parameters
    ----------
    levels : sequence of float, default=(0.8, 0.9, 1.1, 1.2)
        Factors applied to one parameter at a time (``+-10 %`` and ``+-20 %``).
    n_combined : int, default=6
        Number of combined mismatches, at most 10 000: every parameter of
        :data:`MISMATCH_PARAMETERS` gets a factor drawn uniformly from
        ``[1 - spread, 1 + spread]``, rounded to three decimals.
    spread : float, default=0.2
        Half-width of the combined factors' range, below 0.5.
    seed : int, default=0
        Seed of the combined factors.

    Returns
    -------
    list of dict
        ``{name: factor}`` for ``Scenario(plant_mismatch=...)``: first each parameter
        at each level (in the order of :data:`MISMATCH_PARAMETERS`), then the combined
        ones.

    Raises
    ------
    ValueError
        If a level is outside ``(0.5, 1.5)``, `spread` outside ``(0, 0.5)`` or
        `n_combined` negative or above 10 000.

    Examples
    --------
    >>> family = mismatch_family(n_combined=2)
    >>> len(family), family[0], mismatch_label(family[-1])
    (22, {'k1': 0.8}, 'k1 x1.165, k2 x1.043, Cb1 x1.092, Cb2 x1.017, w2 x1.174')
    """
    n_combined = check_int("n_combined", n_combined, minimum=0, maximum=10_000)
    spread = check_finite_positive("spread", spread)
    if not spread < 0.5:
        raise ValueError(f"`spread` must lie in (0, 0.5); got {spread}.")
    seed = check_int("seed", seed, minimum=0)
    family = []
    for name in MISMATCH_PARAMETERS:
        for level in levels:
            family.append(dict(_check_mismatch({name: level})))
    rng = np.random.default_rng(seed)
    for _ in range(n_combined):
        factors = np.round(rng.uniform(1 - spread, 1 + spread, len(MISMATCH_PARAMETERS)), 3)
        family.append({name: float(f) for name, f in zip(MISMATCH_PARAMETERS, factors,
                                                         strict=True)})
    return family


def mismatch_scenario(plant_mismatch, *, plant=None, setpoints=None,
                      hold=MISMATCH_HOLD, peak_margin=MISMATCH_PEAK_MARGIN, u_prev=1.0,
                      **changes) -> Scenario:
    """Setpoint steps with long holds on a plant whose parameters are off the nominal.

    The run starts at rest on the TRUE plant (its steady state for ``w1 = u_prev``) and
    steps through `setpoints`, each held `hold` seconds; ``"peak"`` stands for the true
    plant's peak concentration minus `peak_margin`, a reachable setpoint near the moved
    peak, where a controller that overshoots the input runs onto the falling branch.

    Parameters
    ----------
    plant_mismatch : mapping of str to float or sequence of (str, float)
        Factors on the simulated plant's parameters (see :class:`Scenario`).
    plant : CSTR, optional
        The nominal plant (default parameters when omitted).
    setpoints : sequence of float or "peak", optional
        The setpoints in order (mol/l), as given. By default :data:`MISMATCH_SETPOINTS`
        (21.0, "peak", 20.0, 21.5, 20.5), the numbers moved onto the nominal `plant`'s
        reachable range by :func:`map_setpoints` (unchanged on the default plant).
    hold : float, default=200.0
        Hold of each setpoint (s); long enough for the slow level mode (time constant
        about 55 s near ``w1 = 1``) to settle under feedback.
    peak_margin : float, default=0.1
        Distance of the ``"peak"`` setpoint below the true peak (mol/l).
    u_prev : float, default=1.0
        The input before the run (l/s), whose true steady state is the start.
    **changes
        Other :class:`Scenario` fields (``noise_std``, ``seed``, ``dt``, ``bad_samples``,
        ``name``, ...).

    Returns
    -------
    Scenario
        Named ``"mismatch <label>"`` (see :func:`mismatch_label`) unless `changes` names
        it.

    Raises
    ------
    ValueError
        If the mismatch is invalid, a setpoint is neither a positive number nor
        ``"peak"``, or the run would exceed :data:`MAX_SAMPLES` samples.

    Examples
    --------
    >>> s = mismatch_scenario({"k1": 1.1})
    >>> s.name, s.n_samples, round(s.reference[1000], 3)
    ('mismatch k1 x1.1', 5000, 21.396)
    """
    plant = CSTR() if plant is None else plant
    if not isinstance(plant, CSTR):
        raise TypeError(f"`plant` must be a CSTR; got {type(plant).__name__}.")
    mismatch = _check_mismatch(plant_mismatch)
    hold = check_finite_positive("hold", hold)
    peak_margin = check_finite_positive("peak_margin", peak_margin, allow_zero=True)
    u_prev = check_finite_positive("u_prev", u_prev, allow_zero=True)
    dt = check_finite_positive("dt", changes.pop("dt", 0.2))
    if setpoints is None:
        numbers = [v for v in MISMATCH_SETPOINTS if not isinstance(v, str)]
        moved = iter(map_setpoints(numbers, plant))
        setpoints = tuple(v if isinstance(v, str) else next(moved)
                          for v in MISMATCH_SETPOINTS)
    setpoints = tuple(setpoints)
    if not setpoints:
        raise ValueError("`setpoints` must hold at least one setpoint; got none.")
    if not hold * len(setpoints) / dt <= MAX_SAMPLES:
        raise ValueError(f"`hold` must be <= {MAX_SAMPLES * dt / len(setpoints):g} s for "
                         f"{len(setpoints)} setpoints at dt={dt} (at most {MAX_SAMPLES} "
                         f"samples); got {hold}.")
    true = Scenario(name="mismatch", n_samples=1, x0=(1.0, 1.0), reference=(1.0,),
                    plant_mismatch=mismatch).true_plant(plant)
    values = []
    for value in setpoints:
        if isinstance(value, str) and value == "peak":
            value = true.peak().Cb - peak_margin
        values.append(check_finite_positive("setpoints entry", value))
    start = true.steady_states(u_prev)[0]
    fields = dict(name=f"mismatch {mismatch_label(mismatch)}", x0=(start.h, start.Cb),
                  reference=_staircase(values, hold, dt), dt=dt, u_prev=u_prev,
                  plant_mismatch=mismatch,
                  description=f"setpoints {', '.join(f'{v:.3f}' for v in values)} "
                              f"({hold:g} s each) on a plant with "
                              f"{mismatch_label(mismatch)}")
    fields["n_samples"] = len(fields["reference"])
    fields.update(changes)
    return Scenario(**fields)


def noise_scenarios(base, *, levels=NOISE_LEVELS, seeds=(0, 1, 2)) -> list[Scenario]:
    """A scenario with white Gaussian measurement noise at several levels and seeds.

    The metrics of a run are computed on the true output, so the noise shows in the
    controller's moves (TV(u)) and in what it makes of them, not in the error it is
    scored on.

    Parameters
    ----------
    base : Scenario or str
        The scenario (or preset name) to add noise to.
    levels : sequence of float, default=(0.01, 0.02, 0.05)
        Noise standard deviations on ``Cb`` (mol/l).
    seeds : sequence of int, default=(0, 1, 2)
        Seeds of the noise (for a preset with a drawn reference, as ``matlab-demo``, the
        seed also draws the reference).

    Returns
    -------
    list of Scenario
        One per level and seed, named ``"<base> noise <sigma> seed <seed>"``.

    Examples
    --------
    >>> [s.name for s in noise_scenarios("steps", levels=(0.02,), seeds=(0, 1))]
    ['steps noise 0.02 seed 0', 'steps noise 0.02 seed 1']
    """
    base = scenario(base) if isinstance(base, str) else base
    if not isinstance(base, Scenario):
        raise TypeError(f"`base` must be a Scenario or a preset name; got "
                        f"{type(base).__name__}.")
    return [base.with_changes(name=f"{base.name} noise {sigma:g} seed {seed}",
                              noise_std=sigma, seed=seed)
            for sigma in levels for seed in seeds]
