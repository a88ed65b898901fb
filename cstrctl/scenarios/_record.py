"""The :class:`Scenario` record: one closed-loop experiment, checked on creation.

A scenario fixes the initial state, the setpoint, the disturbance steps of ``Cb1`` and
``w2``, the measurement noise, lost (non-finite) measurements and the mismatch between
the simulated plant and the nominal one of one run, all seeded.
:meth:`Scenario.reachable` decides from the true plant's steady-state map which
setpoints can be held; :meth:`Scenario.from_dict` builds one from a table of setpoints
and holds (a ``[[scenarios.custom]]`` table of a run's TOML file).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field

import numpy as np

from cstrctl._constants import MISMATCH_PARAMETERS
from cstrctl._validate import as_float_array, check_finite_positive, check_int
from cstrctl.plant import CSTR, CSTRParams

__all__ = ["BAD_VALUES", "MAX_SAMPLES", "MISMATCH_RANGE", "SCENARIO_KEYS", "Scenario"]

#: Longest scenario (samples): every sample is a controller step and a plant integration.
MAX_SAMPLES = 10_000_000

#: Open interval of the allowed mismatch factors.
MISMATCH_RANGE = (0.5, 1.5)
#: What a lost measurement reads (``Scenario.bad_value``).
BAD_VALUES = ("nan", "inf", "-inf")
#: The keys of a scenario table (:meth:`Scenario.from_dict`, ``[[scenarios.custom]]``)
#: and the kind of value each takes; ``name`` and ``setpoints`` are required.
SCENARIO_KEYS = {
    "name": "a string", "setpoints": "a list of numbers (mol/l)",
    "hold": "a number or a list of numbers, one per setpoint (s)",
    "x0": "a list [h, Cb]", "u_prev": "a number (l/s)", "noise_std": "a number (mol/l)",
    "seed": "an integer", "cb1_steps": "a list of [time, value] pairs",
    "w2_steps": "a list of [time, value] pairs",
    "plant_mismatch": "a table of factors, e.g. {k1 = 1.1}",
    "bad_samples": "a list of integers", "bad_sample_rate": "a number",
    "bad_value": "a string", "description": "a string",
}
#: Hold of each setpoint of a scenario table without ``hold`` (s).
DEFAULT_HOLD = 20.0



def _check_steps(name, steps):
    out = []
    for item in steps:
        try:
            time, value = item
        except (TypeError, ValueError) as exc:
            raise ValueError(f"`{name}` must be a sequence of (time, new value) pairs; got "
                             f"{item!r}.") from exc
        time = check_finite_positive(f"{name} time", time, allow_zero=True)
        value = check_finite_positive(f"{name} value", value)
        out.append((time, value))
    return tuple(sorted(out))


@dataclass(frozen=True, kw_only=True)
class Scenario:
    """One closed-loop experiment: initial state, reference, disturbances, noise.

    Parameters
    ----------
    name : str
        Name shown in tables and legends.
    n_samples : int
        Number of samples ``N``, at most :data:`MAX_SAMPLES`; the run covers
        ``t = 0 .. (N - 1) dt``.
    x0 : tuple of float
        Initial state ``(h, Cb)``.
    reference : array_like of shape (n_samples,) or callable
        The setpoint ``r(k)`` (mol/l), or a function ``reference(n_samples, dt, rng=...)``
        returning it (e.g. ``cstrctl.excitation.random_staircase``), drawn from the
        scenario's seed.
    dt : float, default=0.2
        Sample time (s).
    u_prev : float, default=1.0
        The input applied before the run, ``u(-1)`` (l/s).
    cb1_steps, w2_steps : tuple of (float, float), default=()
        Disturbance steps ``(time in s, new value)`` of the feed concentration ``Cb1``
        (mol/l) and the dilute feed ``w2`` (l/s).
    noise_std : float, default=0.0
        Standard deviation of the white Gaussian measurement noise on ``Cb`` (mol/l).
    seed : int, default=0
        Seed of the reference (when drawn), of the noise and of the lost measurements
        (independent streams).
    description : str, default=""
        One line for tables.
    plant_mismatch : mapping of str to float or sequence of (str, float), default=()
        Factors on the parameters of the SIMULATED plant, e.g. ``{"k1": 1.1, "Cb1": 0.9}``
        (names from :data:`MISMATCH_PARAMETERS`, factors in the open interval
        :data:`MISMATCH_RANGE`); the controllers keep the nominal plant they were built
        on. The values of the disturbance steps are scaled by the same factors. Stored
        as sorted ``(name, factor)`` pairs.
    bad_samples : sequence of int, default=()
        Samples ``k`` (``1 <= k < n_samples``) whose measurement is lost: the controller
        reads `bad_value` instead of ``Cb(k) + noise``. The first measurement, which
        starts the controller, is never lost.
    bad_sample_rate : float, default=0.0
        Probability in ``[0, 1)`` that a sample's measurement (after the first) is lost,
        drawn from the seed (on top of `bad_samples`).
    bad_value : {"nan", "inf", "-inf"}, default="nan"
        What a lost measurement reads.

    Raises
    ------
    ValueError
        If a field is out of range (``n_samples`` outside ``1 .. MAX_SAMPLES``, a
        non-positive level or time step, a reference of the wrong length, an unknown
        mismatch parameter or a factor outside ``(0.5, 1.5)``, a bad sample outside the
        run, ...).
    TypeError
        If `name` is not a non-empty string or a number is not a number.
    """

    name: str
    n_samples: int
    x0: tuple[float, float]
    reference: tuple[float, ...] | Callable = field(repr=False)
    dt: float = 0.2
    u_prev: float = 1.0
    cb1_steps: tuple[tuple[float, float], ...] = ()
    w2_steps: tuple[tuple[float, float], ...] = ()
    noise_std: float = 0.0
    seed: int = 0
    description: str = ""
    plant_mismatch: tuple[tuple[str, float], ...] = ()
    bad_samples: tuple[int, ...] = ()
    bad_sample_rate: float = 0.0
    bad_value: str = "nan"

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise TypeError(f"`name` must be a non-empty str; got {self.name!r}.")
        set_ = object.__setattr__
        set_(self, "n_samples", check_int("n_samples", self.n_samples, minimum=1,
                                          maximum=MAX_SAMPLES))
        set_(self, "dt", check_finite_positive("dt", self.dt))
        x0 = as_float_array("x0", self.x0, shape=(2,))
        if x0[0] <= 0:
            raise ValueError(f"`x0` must have a positive level h; got h={x0[0]}.")
        set_(self, "x0", (float(x0[0]), float(x0[1])))
        if not callable(self.reference):
            ref = as_float_array("reference", self.reference, shape=(None,),
                                 allow_column=True)
            if ref.size != self.n_samples:
                raise ValueError(f"`reference` must have n_samples={self.n_samples} "
                                 f"entries; got {ref.size}.")
            set_(self, "reference", tuple(float(v) for v in ref))
        set_(self, "u_prev", check_finite_positive("u_prev", self.u_prev, allow_zero=True))
        set_(self, "cb1_steps", _check_steps("cb1_steps", self.cb1_steps))
        set_(self, "w2_steps", _check_steps("w2_steps", self.w2_steps))
        set_(self, "noise_std", check_finite_positive("noise_std", self.noise_std,
                                                       allow_zero=True))
        set_(self, "seed", check_int("seed", self.seed, minimum=0))
        set_(self, "plant_mismatch", _check_mismatch(self.plant_mismatch))
        set_(self, "bad_samples", _check_bad_samples(self.bad_samples, self.n_samples))
        rate = check_finite_positive("bad_sample_rate", self.bad_sample_rate,
                                     allow_zero=True)
        if not rate < 1:
            raise ValueError(f"`bad_sample_rate` must lie in [0, 1); got {rate}.")
        set_(self, "bad_sample_rate", rate)
        if self.bad_value not in BAD_VALUES:
            raise ValueError(f"`bad_value` must be one of {BAD_VALUES}; got "
                             f"{self.bad_value!r}.")

    @property
    def duration(self):
        """Length of the run, ``n_samples dt`` (s)."""
        return self.n_samples * self.dt

    def _streams(self):
        # a third child for the lost measurements: the first two are those of before
        ref_seed, noise_seed, bad_seed = np.random.SeedSequence(self.seed).spawn(3)
        return (np.random.default_rng(ref_seed), np.random.default_rng(noise_seed),
                np.random.default_rng(bad_seed))

    @property
    def mismatch(self):
        """The mismatch factors as a dict ``{name: factor}`` (empty when nominal)."""
        return dict(self.plant_mismatch)

    def reference_signal(self) -> np.ndarray:
        """The setpoint ``r(k)``, drawn from the seed if random.

        Returns
        -------
        ndarray, shape (n_samples,)
        """
        if not callable(self.reference):
            return np.array(self.reference)
        ref_rng, _, _ = self._streams()
        ref = self.reference(self.n_samples, self.dt, rng=ref_rng)
        return as_float_array("reference()", ref, shape=(self.n_samples,),
                              allow_column=True)

    def noise_signal(self) -> np.ndarray:
        """The measurement noise, from the seed.

        Returns
        -------
        ndarray, shape (n_samples,)
        """
        _, noise_rng, _ = self._streams()
        return self.noise_std * noise_rng.standard_normal(self.n_samples)

    def bad_sample_mask(self) -> np.ndarray:
        """Which measurements are lost: `bad_samples` and the seeded `bad_sample_rate`.

        Returns
        -------
        ndarray of bool, shape (n_samples,)
            True where the measurement is lost (never at sample 0).
        """
        mask = np.zeros(self.n_samples, dtype=bool)
        mask[list(self.bad_samples)] = True
        if self.bad_sample_rate > 0:
            _, _, bad_rng = self._streams()
            mask |= bad_rng.random(self.n_samples) < self.bad_sample_rate
            mask[0] = False   # the first measurement starts the controller
        return mask

    def true_plant(self, plant: CSTR) -> CSTR:
        """The simulated plant at the start: `plant` with the mismatch factors applied.

        Parameters
        ----------
        plant : CSTR
            The nominal plant (the one the controllers were designed on).

        Returns
        -------
        CSTR
            `plant` itself when there is no mismatch.
        """
        if not self.plant_mismatch:
            return plant
        p = plant.params
        return CSTR(p.replace(**{name: getattr(p, name) * factor
                                 for name, factor in self.plant_mismatch}))

    def reachable(self, plant: CSTR) -> np.ndarray:
        """Whether the true plant can hold each setpoint at steady state.

        ``r(k)`` is reachable when the simulated plant in force at sample ``k`` (the
        mismatch and the disturbance steps so far applied to `plant`) has a steady state
        with ``Cb = r(k)`` for some ``w1`` in its ``[u_min, u_max]``
        (``CSTR.inputs_for_concentration``); a setpoint ``<= 0`` is not.

        Parameters
        ----------
        plant : CSTR
            The nominal plant.

        Returns
        -------
        ndarray of bool, shape (n_samples,)
            True where the true plant can hold ``r(k)``.
        """
        r = self.reference_signal()
        changes = self.plant_changes(plant)
        current = self.true_plant(plant)
        out = np.empty(self.n_samples, dtype=bool)
        known = {}
        for k in range(self.n_samples):
            current = changes.get(k, current)
            key = (id(current), float(r[k]))
            if key not in known:
                known[key] = bool(r[k] > 0 and current.inputs_for_concentration(r[k]))
            out[k] = known[key]
        return out

    def plant_changes(self, plant: CSTR):
        """The plant to use from each disturbance step on.

        Parameters
        ----------
        plant : CSTR
            The nominal plant before the first step; the mismatch factors apply to it and
            to the stepped values.

        Returns
        -------
        dict of int to CSTR
            ``{k: plant}``: the plant from sample ``k`` on.
        """
        events = sorted([(t, "Cb1", v) for t, v in self.cb1_steps]
                        + [(t, "w2", v) for t, v in self.w2_steps])
        changes = {}
        factors = self.mismatch
        params = self.true_plant(plant).params
        for time, name, value in events:
            k = max(math.ceil(time / self.dt - 1e-9), 0)
            if name in factors:
                value = value * factors[name]
            params = params.replace(**{name: value})
            changes[k] = CSTR(params)
        return changes

    def with_changes(self, **changes) -> Scenario:
        """A copy with some fields changed (validated again).

        Parameters
        ----------
        **changes
            Fields to replace.

        Returns
        -------
        Scenario
        """
        return dataclasses.replace(self, **changes)

    def to_dict(self):
        """JSON-ready settings (a drawn reference is described, not listed).

        Returns
        -------
        dict
        """
        out = asdict(self)
        out["reference"] = (getattr(self.reference, "__name__", repr(self.reference))
                            if callable(self.reference) else "array")
        out["plant_mismatch"] = self.mismatch
        out["bad_samples"] = list(self.bad_samples)
        return out

    @classmethod
    def from_dict(cls, table, *, plant=None, dt=0.2, seed=0):
        """A scenario from a table of setpoints, holds and the other fields.

        The form of a ``[[scenarios.custom]]`` table of a run's TOML file (README,
        "Your own plant parameters"): the reference is the staircase of `setpoints`,
        each held for its `hold`; every other key is the :class:`Scenario` field of the
        same name. Every key and value is checked before anything is simulated.

        Parameters
        ----------
        table : mapping
            Keys of :data:`SCENARIO_KEYS`: ``name`` and ``setpoints`` (required),
            ``hold`` (s, one number or one per setpoint; default 20), ``x0``, ``u_prev``,
            ``noise_std``, ``seed``, ``cb1_steps``, ``w2_steps``, ``plant_mismatch``,
            ``bad_samples``, ``bad_sample_rate``, ``bad_value``, ``description``.
            Without ``x0`` the run starts at rest on the simulated plant: at the
            steady state of ``u_prev`` when given, else at the first setpoint (the
            lowest input holding it, on the rising branch). With ``x0`` and no
            ``u_prev``, ``u_prev`` is 1.0.
        plant : CSTR or CSTRParams, optional
            The nominal plant (default parameters when omitted); with the table's
            ``plant_mismatch`` it gives the simulated plant the start rests on.
        dt : float, default=0.2
            Sample time (s); the holds are in seconds.
        seed : int, default=0
            Seed of the noise and the lost measurements unless the table sets ``seed``.

        Returns
        -------
        Scenario

        Raises
        ------
        TypeError
            If `table` is not a mapping, a key is unknown or a value has the wrong type
            (the message names the key).
        ValueError
            If a value is out of range, or the first setpoint cannot be held at rest on
            the simulated plant and neither ``x0`` nor ``u_prev`` says where to start.

        Examples
        --------
        >>> s = Scenario.from_dict({"name": "two steps", "setpoints": [21.0, 20.0],
        ...                         "hold": [10, 30], "noise_std": 0.01})
        >>> s.n_samples, s.reference[0], s.reference[-1], round(s.u_prev, 4)
        (200, 21.0, 20.0, 0.7254)
        """
        if not isinstance(table, Mapping):
            raise TypeError(f"a scenario must be a table of {', '.join(SCENARIO_KEYS)}; "
                            f"got {type(table).__name__}.")
        unknown = [key for key in table if key not in SCENARIO_KEYS]
        if unknown:
            raise TypeError(f"unknown scenario key `{unknown[0]}`; known keys: "
                            f"{', '.join(SCENARIO_KEYS)}.")
        for key in ("name", "setpoints"):
            if key not in table:
                raise TypeError(f"`{key}` is required in a scenario table ({SCENARIO_KEYS[key]}).")
        fields = dict(table)
        if not isinstance(fields["name"], str) or not fields["name"]:
            raise TypeError(f"`name` must be a non-empty string; got {fields['name']!r}.")
        for key in ("bad_value", "description"):
            if key in fields and not isinstance(fields[key], str):
                raise TypeError(f"`{key}` must be a string; got {fields[key]!r}.")
        setpoints = _numbers_list("setpoints", fields.pop("setpoints"))
        if not setpoints:
            raise ValueError("`setpoints` must hold at least one setpoint; got none.")
        for i, value in enumerate(setpoints):
            check_finite_positive(f"setpoints[{i}]", value)
        hold = fields.pop("hold", DEFAULT_HOLD)
        holds = (_numbers_list("hold", hold) if isinstance(hold, list | tuple)
                 else [hold] * len(setpoints))
        if len(holds) != len(setpoints):
            raise ValueError(f"`hold` must be one number or one per setpoint "
                             f"({len(setpoints)}); got {len(holds)}.")
        holds = [check_finite_positive(f"hold[{i}]" if isinstance(hold, list | tuple)
                                       else "hold", h) for i, h in enumerate(holds)]
        dt = check_finite_positive("dt", dt)
        if not sum(holds) / dt <= MAX_SAMPLES:
            raise ValueError(f"`hold` must add up to at most {MAX_SAMPLES * dt:g} s at "
                             f"dt={dt} ({MAX_SAMPLES} samples); got {sum(holds):g} s.")
        for key in ("x0", "cb1_steps", "w2_steps", "bad_samples"):
            if key in fields and not isinstance(fields[key], list | tuple):
                raise TypeError(f"`{key}` must be {SCENARIO_KEYS[key]}; got "
                                f"{fields[key]!r}.")
        if "plant_mismatch" in fields and not isinstance(fields["plant_mismatch"], Mapping):
            raise TypeError(f"`plant_mismatch` must be {SCENARIO_KEYS['plant_mismatch']}; "
                            f"got {fields['plant_mismatch']!r}.")
        reference = _staircase(setpoints, holds, dt)
        fields.setdefault("seed", seed)
        fields.update(dt=dt, n_samples=reference.size, reference=reference)
        if "x0" in fields:
            return cls(**fields)
        # the start at rest: checked on a provisional record (every field but x0) first
        check = cls(**{**fields, "x0": (1.0, 1.0)})
        plant = CSTR(plant) if isinstance(plant, CSTRParams) else plant
        true = check.true_plant(CSTR() if plant is None else plant)
        if "u_prev" in fields:
            start = true.steady_states(check.u_prev)[0]
        else:
            inputs = true.inputs_for_concentration(setpoints[0])
            if not inputs:
                peak = true.peak()
                raise ValueError(
                    f"`setpoints[0]` = {setpoints[0]:g} cannot be held at rest on the "
                    f"simulated plant (peak Cb = {peak.Cb:.4f} at w1 = {peak.w1:.4f}): "
                    f"give `u_prev` or `x0` for the start.")
            fields["u_prev"] = inputs[0]
            start = true.steady_states(inputs[0])[0]
        return cls(**{**fields, "x0": (start.h, start.Cb)})


def _numbers_list(name, value):
    """A TOML list of numbers as floats (TypeError naming `name` otherwise)."""
    if not isinstance(value, list | tuple) or any(
            isinstance(v, bool) or not isinstance(v, numbers.Real) for v in value):
        raise TypeError(f"`{name}` must be a list of numbers; got {value!r}.")
    return [float(v) for v in value]


def _check_mismatch(mismatch):
    items = mismatch.items() if isinstance(mismatch, Mapping) else mismatch
    try:
        items = [(name, factor) for name, factor in items]
    except (TypeError, ValueError) as exc:
        raise TypeError(f"`plant_mismatch` must be a mapping of parameter name to factor "
                        f"or a sequence of (name, factor) pairs; got {mismatch!r}.") from exc
    out = {}
    low, high = MISMATCH_RANGE
    for name, factor in items:
        if name not in MISMATCH_PARAMETERS:
            raise ValueError(f"`plant_mismatch` names must be among {MISMATCH_PARAMETERS}; "
                             f"got {name!r}.")
        if name in out:
            raise ValueError(f"`plant_mismatch` names {name!r} twice.")
        factor = check_finite_positive(f"plant_mismatch[{name!r}]", factor)
        if not low < factor < high:
            raise ValueError(f"`plant_mismatch[{name!r}]` must lie in the open interval "
                             f"({low}, {high}); got {factor}.")
        out[name] = factor
    return tuple(sorted(out.items()))


def _check_bad_samples(bad_samples, n_samples):
    out = set()
    for k in bad_samples:
        k = check_int("bad_samples entry", k, minimum=1)  # y(0) starts the controller
        if k >= n_samples:
            raise ValueError(f"`bad_samples` entries must be < n_samples={n_samples}; "
                             f"got {k}.")
        out.add(k)
    return tuple(sorted(out))


def _staircase(values, hold, dt):
    """The reference that steps through `values`, each held for its `hold`.

    `hold` (s) is one number for every value or one per value; each is at least one
    sample of `dt` (s).
    """
    values = np.asarray(values, dtype=float)
    holds = np.broadcast_to(np.asarray(hold, dtype=float), values.shape)
    return np.repeat(values, [max(round(float(h) / dt), 1) for h in holds])


def _resize(reference, n_samples):
    """`reference` cut to `n_samples`, or extended with its last value."""
    ref = np.asarray(reference, dtype=float)[:n_samples]
    return np.concatenate([ref, np.full(n_samples - ref.size, ref[-1])])
