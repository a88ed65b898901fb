"""The named scenarios of docs/design.md section 3, placed inside the plant's reachable range.

The presets are written for the default plant (MATLAB's parameters). For another plant
:func:`map_setpoints` moves every setpoint to the same fraction of the same steady-state
branch of that plant, inside its reachable range, and the starting inputs with them
(see :func:`scenario`, Notes); the default plant keeps the literal values bit for bit.
"""

from __future__ import annotations

import numpy as np

from cstrctl._constants import SCENARIOS
from cstrctl._validate import check_finite_positive, check_int
from cstrctl.excitation import random_staircase
from cstrctl.plant import CSTR, CSTRParams
from cstrctl.scenarios._record import MAX_SAMPLES, Scenario, _resize, _staircase

__all__ = ["BRANCHES", "PRESETS", "map_setpoints", "reachable_range", "scenario"]

#: Setpoints of the ``steps`` scenario, each held 20 s.
STEPS_SETPOINTS = (21.4764, 19.5, 21.0, 18.5, 21.5, 20.0)
#: Input whose steady state starts the ``steps`` scenario (l/s).
STEPS_W1 = 1.0
#: Setpoints of the ``near-peak`` scenario, each held 30 s.
NEAR_PEAK_SETPOINTS = (21.2, 21.3, 21.4, 21.5, 21.6)
#: Input whose steady state starts the ``falling-branch`` scenario (beyond the peak).
FALLING_BRANCH_W1 = 3.0
#: Setpoints after the initial steady state of the ``falling-branch`` scenario, 30 s each.
FALLING_BRANCH_SETPOINTS = (20.0, 20.6, 20.3)
#: Setpoint of the ``disturbance`` scenario and its steps of ``Cb1`` and ``w2``
#: ``(time in s, new value)`` on the default plant.
DISTURBANCE_SETPOINT = 21.0
DISTURBANCE_CB1_STEP = (20.0, 24.6)
DISTURBANCE_W2_STEP = (60.0, 0.11)
#: Range of MATLAB's random setpoints and its start ``(h, Cb)`` (``matlab-demo``).
MATLAB_DEMO_RANGE = (20.0, 23.0)
MATLAB_DEMO_X0 = (30.0, 22.0)
#: The branches of the steady-state curve ``Cb_ss(w1)``: below and beyond the peak.
BRANCHES = ("rising", "falling")

_NOMINAL = CSTR()


def _as_plant(plant):
    if plant is None:
        return _NOMINAL
    if isinstance(plant, CSTRParams):
        return CSTR(plant)
    if not isinstance(plant, CSTR):
        raise TypeError(f"`plant` must be a CSTR or CSTRParams; got {type(plant).__name__}.")
    return plant


def reachable_range(plant=None, branch="rising"):
    """The steady-state concentrations a plant can hold on one branch of ``Cb_ss(w1)``.

    Parameters
    ----------
    plant : CSTR or CSTRParams, optional
        The plant (default parameters when omitted); its input bounds count.
    branch : {"rising", "falling"}, default="rising"
        ``"rising"``: inputs from ``u_min`` up to the peak's ``w1`` (positive gain);
        ``"falling"``: from the peak's ``w1`` up to ``u_max`` (negative gain).

    Returns
    -------
    low, high : float
        ``Cb_ss`` at the branch's outer input bound and at the peak (at the inner input
        bound when the peak lies outside the bounds), mol/l.

    Raises
    ------
    ValueError
        If `branch` is unknown or the input bounds leave the branch out.

    Examples
    --------
    >>> [round(v, 4) for v in reachable_range()]
    [0.0298, 21.666]
    >>> [round(v, 4) for v in reachable_range(branch="falling")]
    [19.55, 21.666]
    """
    plant = _as_plant(plant)
    if branch not in BRANCHES:
        raise ValueError(f"`branch` must be one of {BRANCHES}; got {branch!r}.")
    p, peak = plant.params, plant.peak()
    inner = min(peak.w1, p.u_max) if branch == "rising" else max(peak.w1, p.u_min)
    outer = p.u_min if branch == "rising" else p.u_max
    if not (outer < inner if branch == "rising" else inner < outer):
        raise ValueError(f"the plant's input bounds [{p.u_min}, {p.u_max}] leave out the "
                         f"{branch} branch (peak at w1 = {peak.w1:.4g}).")
    high = peak.Cb if inner == peak.w1 else plant.steady_states(inner)[0].Cb
    return plant.steady_states(outer)[0].Cb, high


def _branch_range(plant, branch):
    """``(low, high)`` of the steady-state branch whatever the input bounds: rising
    ``[Cb_ss(0), peak]``, falling ``[Cb_ss(u_max), peak]``."""
    if branch not in BRANCHES:
        raise ValueError(f"`branch` must be one of {BRANCHES}; got {branch!r}.")
    end = 0.0 if branch == "rising" else plant.params.u_max
    return plant.steady_states(end)[0].Cb, plant.peak().Cb


def map_setpoints(values, plant=None, *, branch="rising", clip=False):
    """Move setpoints of the default plant to the same place on another plant's branch.

    A setpoint keeps its fraction of the steady-state branch: with ``[lo, hi]`` the
    default plant's and ``[lo', hi']`` the plant's (rising: ``lo = Cb_ss(0)``, falling:
    ``lo = Cb_ss(u_max)``; ``hi`` the peak), ``r' = lo' + (r - lo) (hi' - lo') /
    (hi - lo)``, computed as a correction of ``r`` so that the default plant returns
    `values` bit for bit. Values above the peak (MATLAB's demo reaches 23) stay as far
    above it, in the same units of the branch.

    Parameters
    ----------
    values : sequence of float
        Setpoints on the default plant (mol/l).
    plant : CSTR or CSTRParams, optional
        The plant to map onto (the default plant when omitted: `values` unchanged).
    branch : {"rising", "falling"}, default="rising"
        The branch the setpoints are meant on.
    clip : bool, default=False
        Move a mapped setpoint that the plant's input bounds put out of reach to the
        nearest end of :func:`reachable_range` (by a millionth of the range inside it).
        The default plant's setpoints inside its range are never moved.

    Returns
    -------
    tuple of float

    Raises
    ------
    ValueError
        If `branch` is unknown, or (with `clip`) the bounds leave the branch out.

    Examples
    --------
    >>> map_setpoints((21.4764, 19.5)) == (21.4764, 19.5)
    True
    >>> [round(v, 3) for v in map_setpoints((21.4764, 19.5), CSTRParams(Cb1=26.0))]
    [22.57, 20.493]
    """
    plant = _as_plant(plant)
    low, high = _branch_range(_NOMINAL, branch)
    new_low, new_high = _branch_range(plant, branch)
    stretch = ((new_high - new_low) - (high - low)) / (high - low)
    out = [float(r) + (new_low - low) + (float(r) - low) * stretch for r in values]
    if clip:
        low, high = reachable_range(plant, branch)
        margin = 1e-6 * (high - low)
        out = [min(max(r, low + margin), high - margin) if not low <= r <= high else r
               for r in out]
    return tuple(out)


def _input_for(plant, cb, branch):
    """The input holding `cb` at steady state on `branch` (ValueError if none)."""
    inputs = plant.inputs_for_concentration(cb)
    peak = plant.peak().w1
    inputs = [w for w in inputs if (w <= peak if branch == "rising" else w >= peak)]
    if not inputs:
        raise ValueError(f"no input within [{plant.params.u_min}, {plant.params.u_max}] "
                         f"holds Cb = {cb:.6g} on the {branch} branch of this plant.")
    return inputs[0] if branch == "rising" else inputs[-1]


def _map_input(w1, plant, branch):
    """The input at the same place as `w1` of the default plant: that of the mapped
    concentration, written as a correction of `w1` (exact on the default plant)."""
    cb = _NOMINAL.steady_states(w1)[0].Cb
    (mapped,) = map_setpoints((cb,), plant, branch=branch, clip=True)
    moved = w1 + (_input_for(plant, mapped, branch) - _input_for(_NOMINAL, cb, branch))
    return float(np.clip(moved, plant.params.u_min, plant.params.u_max))


def _map_step(value, name, plant):
    """A disturbance step's new value as the same factor of the plant's own parameter."""
    nominal, own = getattr(_NOMINAL.params, name), getattr(plant.params, name)
    return value + (own - nominal) * (value / nominal)


def _numbers(values):
    return ", ".join(f"{v:.4g}" for v in values)


def scenario(name, /, *, plant=None, **changes) -> Scenario:
    """One of the named scenarios of docs/design.md section 3, optionally with fields changed.

    Parameters
    ----------
    name : {"matlab-demo", "steps", "disturbance", "near-peak", "falling-branch"}
        As written for the default plant:

        - ``matlab-demo``: MATLAB's run: reference uniform in [20, 23], a new value every
          20 s, 120 s, start ``h = 30``, ``Cb = 22``, ``u(-1) = 1``.
        - ``steps``: start at the steady state for ``w1 = 1`` (``h = 30.25``,
          ``Cb = 21.4764``); setpoints 21.4764, 19.5, 21.0, 18.5, 21.5, 20.0, each 20 s
          (600 samples), ``u(-1) = 1``.
        - ``disturbance``: regulate at 21.0 from its steady state (``w1 = 0.7254``): ``Cb1``
          24.9 -> 24.6 at 20 s, ``w2`` 0.1 -> 0.11 at 60 s (21.0 stays reachable; the
          needed input rises to 1.03, nearer the peak), noise std 0.02 mol/l, 120 s.
        - ``near-peak``: from the steady state at 21.2 (``w1 = 0.812``), setpoints 21.2,
          21.3, 21.4, 21.5, 21.6 (peak 21.666), each 30 s (750 samples).
        - ``falling-branch``: from the steady state at ``w1 = 3`` (``h = 240.25``,
          ``Cb = 20.692``), beyond the peak where the steady-state gain is negative,
          setpoints 20.0, 20.6, 20.3, each 30 s after 30 s at the start (600 samples): far
          from the linear MPC's linearisation point at ``w1 = 1``, whose gain has the
          other sign.
    plant : CSTR or CSTRParams, optional
        The plant the scenario runs on (default parameters when omitted). For another
        plant every setpoint and start is moved to the same place in its reachable range
        (Notes); the default plant gets the values above exactly.
    **changes
        Fields to override (e.g. ``seed=3``, ``noise_std=0.05``). The setpoint holds are
        in seconds, so a changed ``dt`` keeps them; a changed ``n_samples`` without a
        ``reference`` cuts the preset's reference or extends its last setpoint.

    Returns
    -------
    Scenario

    Raises
    ------
    ValueError
        If `name` is not a preset, the plant's input bounds leave out a branch the
        preset needs, or the changed fields are invalid (a ``dt`` so small that the
        preset's duration would exceed :data:`MAX_SAMPLES` samples, ...).
    TypeError
        If `plant` is neither a CSTR nor a CSTRParams.

    Notes
    -----
    A setpoint keeps its fraction of its steady-state branch (:func:`map_setpoints`):
    the rising branch ``[Cb_ss(0), peak]`` for every preset but ``falling-branch``, whose
    setpoints use ``[Cb_ss(u_max), peak]``; one that the input bounds put out of reach is
    moved just inside :func:`reachable_range`. Why the concentration and not the same
    inputs ``w1``: the peak moves in ``w1`` as well as in ``Cb`` (README's plant: 21.67
    at 1.43 -> 22.07 at 1.46), and a fixed ``w1`` puts ``near-peak``'s last setpoint
    1.4 times as far below the new peak (0.093 instead of 0.066), or past it on a plant
    whose peak lies below ``w1 = 1.16``. The fraction of the branch keeps each setpoint
    on its branch at nearly the same steady-state gain and share of the peak's input
    (README's plant: the gain at the mapped 21.5 is 1.00 against 0.95, ``w1`` 0.73 of
    the peak's against 0.71), and MATLAB's demo as far above the peak. A start at rest
    moves with its
    concentration: ``steps`` starts at the input holding the mapped ``Cb_ss(1)``,
    ``falling-branch`` at the falling-branch input holding the mapped ``Cb_ss(3)``,
    ``disturbance`` and ``near-peak`` at rest at their first setpoint. The disturbance
    steps are the same factors of the plant's own ``Cb1`` and ``w2``.

    Examples
    --------
    >>> s = scenario("steps")
    >>> s.n_samples, s.x0[0], round(s.x0[1], 4), s.reference[100]
    (600, 30.25, 21.4764, 19.5)
    >>> scenario("steps", dt=0.1).n_samples
    1200
    >>> own = scenario("steps", plant=CSTRParams(Cb1=26.0, k1=1.2, w2=0.12))
    >>> round(own.reference[0], 3), round(own.x0[1], 3), round(own.u_prev, 3)
    (21.874, 21.874, 1.048)
    """
    if name not in SCENARIOS:
        raise ValueError(f"`name` must be one of {SCENARIOS}; got {name!r}.")
    return PRESETS[name](_as_plant(plant), **changes)


def _preset(base, duration, changes):
    """A Scenario from preset fields `base`, `duration` (s) and user `changes`."""
    dt = check_finite_positive("dt", changes.get("dt", 0.2))
    if not duration / dt <= MAX_SAMPLES:   # before the preset's reference is built
        raise ValueError(f"`dt` must be >= {duration / MAX_SAMPLES:g} s for the "
                         f"{duration:g} s scenario {base['name']!r} (at most {MAX_SAMPLES} "
                         f"samples); got {dt}.")
    fields = {**base, "dt": dt, "n_samples": max(round(duration / dt), 1)}
    if "hold" in fields:
        fields["reference"] = _staircase(fields.pop("reference"), fields.pop("hold"), dt)
    fields.update(changes)
    if "reference" not in changes and not callable(fields["reference"]):
        n = check_int("n_samples", fields["n_samples"], minimum=1, maximum=MAX_SAMPLES)
        fields["reference"] = _resize(fields["reference"], n)
    return Scenario(**fields)


def _nominal(plant):
    return plant.params == _NOMINAL.params


def _steps(plant=_NOMINAL, /, **changes):
    w1 = _map_input(STEPS_W1, plant, "rising")
    ss = plant.steady_states(w1)[0]
    values = map_setpoints(STEPS_SETPOINTS, plant, clip=True)
    text = ("setpoint steps 21.4764, 19.5, 21.0, 18.5, 21.5, 20.0 (20 s each)"
            if _nominal(plant) else f"setpoint steps {_numbers(values)} (20 s each)")
    base = dict(name="steps", x0=(ss.h, ss.Cb), reference=values, hold=20.0, u_prev=w1,
                description=text)
    return _preset(base, 120.0, changes)


def _matlab_demo_reference(n_samples, dt, rng=None):
    return random_staircase(n_samples, dt, low=MATLAB_DEMO_RANGE[0],
                            high=MATLAB_DEMO_RANGE[1], hold=20.0, rng=rng)


def _mapped_demo_reference(low, high):
    def _matlab_demo_reference(n_samples, dt, rng=None):
        return random_staircase(n_samples, dt, low=low, high=high, hold=20.0, rng=rng)

    return _matlab_demo_reference


def _matlab_demo(plant=_NOMINAL, /, **changes):
    low, high, cb0 = map_setpoints((*MATLAB_DEMO_RANGE, MATLAB_DEMO_X0[1]), plant)
    if _nominal(plant):
        reference = _matlab_demo_reference
        text = "random setpoints in [20, 23], new every 20 s (MATLAB's demo)"
    else:
        reference = _mapped_demo_reference(low, high)
        text = (f"random setpoints in [{low:.4g}, {high:.4g}], new every 20 s (MATLAB's "
                f"demo)")
    base = dict(name="matlab-demo", x0=(MATLAB_DEMO_X0[0], cb0), reference=reference,
                u_prev=1.0, description=text)
    return _preset(base, 120.0, changes)


def _disturbance(plant=_NOMINAL, /, **changes):
    (r,) = map_setpoints((DISTURBANCE_SETPOINT,), plant, clip=True)
    w1 = _input_for(plant, r, "rising")
    ss = plant.steady_states(w1)[0]
    (t_cb1, cb1), (t_w2, w2) = DISTURBANCE_CB1_STEP, DISTURBANCE_W2_STEP
    cb1, w2 = _map_step(cb1, "Cb1", plant), _map_step(w2, "w2", plant)
    p = plant.params
    text = ("regulate at 21.0; Cb1 24.9->24.6 at 20 s, w2 0.1->0.11 at 60 s, noise 0.02"
            if _nominal(plant) else
            f"regulate at {r:.4g}; Cb1 {p.Cb1:g}->{cb1:.4g} at 20 s, w2 {p.w2:g}->"
            f"{w2:.4g} at 60 s, noise 0.02")
    base = dict(name="disturbance", x0=(ss.h, ss.Cb), reference=(r,), hold=120.0,
                u_prev=w1, cb1_steps=((t_cb1, cb1),), w2_steps=((t_w2, w2),),
                noise_std=0.02, description=text)
    return _preset(base, 120.0, changes)


def _near_peak(plant=_NOMINAL, /, **changes):
    values = map_setpoints(NEAR_PEAK_SETPOINTS, plant, clip=True)
    w1 = _input_for(plant, values[0], "rising")
    ss = plant.steady_states(w1)[0]
    peak = plant.peak().Cb
    text = ("setpoints 21.2 -> 21.6 towards the peak 21.666 (30 s each)" if _nominal(plant)
            else f"setpoints {values[0]:.4g} -> {values[-1]:.4g} towards the peak "
                 f"{peak:.5g} (30 s each)")
    base = dict(name="near-peak", x0=(ss.h, ss.Cb), reference=values, hold=30.0,
                u_prev=w1, description=text)
    return _preset(base, 150.0, changes)


def _falling_branch(plant=_NOMINAL, /, **changes):
    w1 = _map_input(FALLING_BRANCH_W1, plant, "falling")
    ss = plant.steady_states(w1)[0]
    values = map_setpoints(FALLING_BRANCH_SETPOINTS, plant, branch="falling", clip=True)
    text = ("beyond the peak (start at w1 = 3): setpoints 20.0, 20.6, 20.3 (30 s each)"
            if _nominal(plant) else
            f"beyond the peak (start at w1 = {w1:.3g}): setpoints {_numbers(values)} "
            f"(30 s each)")
    base = dict(name="falling-branch", x0=(ss.h, ss.Cb), reference=(ss.Cb, *values),
                hold=30.0, u_prev=w1, description=text)
    return _preset(base, 120.0, changes)


#: The named scenarios: name -> factory ``(plant=default, /, **changes)``, in the order of
#: :data:`cstrctl._constants.SCENARIOS`.
PRESETS = {"matlab-demo": _matlab_demo, "steps": _steps, "disturbance": _disturbance,
           "near-peak": _near_peak, "falling-branch": _falling_branch}
