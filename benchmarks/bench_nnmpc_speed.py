"""Per-step time of the NNMPC against its peers on one harness, in one process.

Runs the closed loop of ``steps`` (600 samples, exact plant,
``cstrctl.simulation.run_closed_loop``) for the NNMPC with a control model (``--recipe``:
``tank``, :data:`cstrctl.narx.CONTROL_PARAMS` = :data:`cstrctl.narx.TANK_PARAMS`, the
default, or ``blocks``, :data:`cstrctl.narx.BLOCK_PARAMS`; fitted on the records of
:data:`cstrctl.narx.CONTROL_DATA` once and cached as .npz, benchmarks/_control_model.py), the ideal
NMPC, the linear MPC and, when ``casadi`` is installed (the ``peers`` extra), a CasADi +
IPOPT NMPC of the true plant: the same cost (N2, Nu, rho, bounds, the first move
penalised against u(k-1)) on the same RK4 prediction (``substeps`` of the ideal NMPC),
warm-started from the shifted last plan and its bound multipliers. The controllers take
turns, ``--repeats`` closed loops each, so the machine's load hits them alike.

With numba installed, the NNMPC also runs on its numpy paths ("NNMPC numpy": the same
controller without the compiled kernels). With a tank model it also runs with the tank
windows computed afresh at every call ("NNMPC fresh": no contents carried from the last
step, :class:`cstrctl.narx._horizon.TankWindows`), the algorithm before they were
carried. Prints for each controller the median and p95
step time (``StepInfo.solve_time`` of every
step of every repeat), the IAE, the closed-loop wall and CPU time (median of the
repeats), and the NNMPC / CasADi ratios measured in this process. The CasADi NMPC must
reach the ideal NMPC's IAE within 0.5 % (it solves the same problem); the line says so.

Run from the repository root::

    python benchmarks/bench_nnmpc_speed.py                     # numba kernels if installed
    CSTRCTL_NUMBA=0 python benchmarks/bench_nnmpc_speed.py     # the numpy paths
    python benchmarks/bench_nnmpc_speed.py --repeats 9 --model my_control_model.npz
    python benchmarks/bench_nnmpc_speed.py --recipe blocks     # the block-mean model

Timings depend on the machine's load: compare the ratios of one run, and quote ``uptime``.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import platform
import time

import numpy as np
from _control_model import cached_control_model

from cstrctl import CSTR, __version__
from cstrctl._compiled import ENV_VAR
from cstrctl.controllers import NNMPC, IdealNMPC, LinearMPC, NMPCConfig, _qp
from cstrctl.controllers import nnmpc as nnmpc_module
from cstrctl.controllers.base import Controller, StepInfo
from cstrctl.narx import BLOCK_PARAMS, CONTROL_PARAMS, _horizon
from cstrctl.narx._kernel import horizon_kernel
from cstrctl.plant import OUTFLOW_COEFF
from cstrctl.simulation import run_closed_loop, scenario

#: The control models ``--recipe`` names: NARXModel parameters fitted on CONTROL_DATA.
RECIPES = {"tank": CONTROL_PARAMS, "blocks": BLOCK_PARAMS}


def control_model(path=None, recipe="tank"):
    """The NNMPC's control model: loaded from `path`, else the `recipe` fitted on the
    records of CONTROL_DATA once and cached (benchmarks/_control_model.py)."""
    return cached_control_model(path, RECIPES[recipe], name=recipe)


class _FreshWindows(_horizon.TankWindows):
    """Tank windows computed from scratch at every call (no contents carried)."""

    __slots__ = ()

    def rows(self, u_ext, N):
        self._state = None
        return super().rows(u_ext, N)


@contextlib.contextmanager
def fresh_windows(model):
    """Run `model`'s horizon with the tank windows computed afresh at every call."""
    model.prepare_horizon(np.ones(model.n_output_lags), np.ones(model.n_input_history_), 1)
    cache = model.__dict__["_horizon_cache"]
    saved = cache["tank_windows"]
    cache["tank_windows"] = _FreshWindows(saved.nk, saved.length, saved.tb, saved.tc)
    try:
        yield
    finally:
        cache["tank_windows"] = saved


class CasadiNMPC(Controller):
    """NMPC of the true plant with CasADi + IPOPT: the ideal NMPC's problem, another solver.

    Single shooting over the ``Nu`` free moves (held after ``Nu``), the plant integrated by
    ``substeps`` RK4 steps per sample as in :func:`cstrctl.controllers.nmpc.rk4_horizon`
    (with the level floor ``max(h, h_min)``), exact Hessian by CasADi's algorithmic
    differentiation; the NLP is built once, parameterised by the state, ``u(k-1)`` and the
    tracked reference.

    Parameters
    ----------
    plant : CSTR
        The plant the predictions integrate.
    config : NMPCConfig, optional
        Horizons, weights, bounds, sample time and ``substeps`` (``du_max`` becomes a
        constraint on every planned move).
    tol : float, default=1e-8
        IPOPT's tolerance (its default; 1e-6 and 1e-10 give the same IAE to 1e-6, and
        1e-10 is slower).
    """

    uses_state = True
    name = "CasADi NMPC"

    def __init__(self, plant, config=None, *, tol=1e-8):
        import casadi as ca  # optional peer (the `peers` extra), loaded only here

        config = NMPCConfig() if config is None else config
        super().__init__(dt=config.dt, u_min=config.u_min, u_max=config.u_max,
                         strict=config.strict)
        self.config = config
        c, p = config, plant.params
        v = ca.SX.sym("v", c.Nu)
        x0 = ca.SX.sym("x0", 2)
        u_prev = ca.SX.sym("u_prev")
        n_track = c.N2 - c.N1 + 1
        r = ca.SX.sym("r", n_track)

        def rhs(x, w):
            h = ca.fmax(x[0], p.h_min)
            cb = x[1]
            return ca.vertcat(w + p.w2 - OUTFLOW_COEFF * ca.sqrt(h),
                              ((p.Cb1 - cb) * w + (p.Cb2 - cb) * p.w2) / h
                              - p.k1 * cb / (1 + p.k2 * cb) ** 2)

        step = c.dt / c.substeps
        x = x0
        y = []
        for i in range(c.N2):
            w = v[min(i, c.Nu - 1)]
            for _ in range(c.substeps):
                k1 = rhs(x, w)
                k2 = rhs(x + 0.5 * step * k1, w)
                k3 = rhs(x + 0.5 * step * k2, w)
                k4 = rhs(x + step * k3, w)
                x = x + step / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
            y.append(x[1])
        y = ca.vertcat(*y)
        du = v - ca.vertcat(u_prev, v[:-1])
        J = ca.sumsqr(r - y[c.N1 - 1:c.N2]) + c.rho * ca.sumsqr(du)
        nlp = {"x": v, "p": ca.vertcat(x0, u_prev, r), "f": J}
        self._lbg = self._ubg = None
        if c.du_max is not None:
            nlp["g"] = du
            self._lbg, self._ubg = -c.du_max * np.ones(c.Nu), c.du_max * np.ones(c.Nu)
        opts = {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
                "ipopt.tol": tol, "ipopt.warm_start_init_point": "yes"}
        self._solver = ca.nlpsol("casadi_nmpc", "ipopt", nlp, opts)
        self._n_track = n_track
        self._plan = self._lam_x = None

    def _reset(self, y0, u0, x0):
        self._plan = self._lam_x = None

    def _compute(self, y_measured, r, x):
        c = self.config
        u_prev = self.u_last
        if self._plan is None:
            v0, lam_x0 = np.full(c.Nu, u_prev), np.zeros(c.Nu)
        else:
            v0 = np.concatenate([self._plan[1:], self._plan[-1:]])
            lam_x0 = np.concatenate([self._lam_x[1:], self._lam_x[-1:]])
        args = {"x0": np.clip(v0, c.u_min, c.u_max), "lam_x0": lam_x0,
                "lbx": np.full(c.Nu, c.u_min), "ubx": np.full(c.Nu, c.u_max),
                "p": np.concatenate([x, [u_prev], np.full(self._n_track, r)])}
        if self._lbg is not None:
            args.update(lbg=self._lbg, ubg=self._ubg)
        sol = self._solver(**args)
        stats = self._solver.stats()
        plan = np.asarray(sol["x"]).ravel()
        info = StepInfo(success=bool(stats["success"]), status=0 if stats["success"] else 1,
                        message=str(stats["return_status"]), cost=float(sol["f"]),
                        iterations=int(stats.get("iter_count", 0)))
        if info.success:
            self._plan, self._lam_x = plan, np.asarray(sol["lam_x"]).ravel()
        return float(plan[0]), info

    def _fallback(self):
        if self._plan is None:
            return self.u_last
        self._plan = np.concatenate([self._plan[1:], self._plan[-1:]])
        return float(self._plan[0])


@contextlib.contextmanager
def numpy_paths():
    """Run the numpy paths while numba is installed (as tests/test_kernels.py does)."""
    names = ("horizon_kernel", "tank_windows_kernel", "tank_advance_kernel")
    saved = ([getattr(_horizon, name) for name in names], _qp.compiled,
             nnmpc_module.gauss_newton_kernel)
    for name in names:
        setattr(_horizon, name, lambda: None)
    nnmpc_module.gauss_newton_kernel = lambda: None
    _qp.compiled = lambda func: None
    try:
        yield
    finally:
        for name, kernel in zip(names, saved[0], strict=True):
            setattr(_horizon, name, kernel)
        _qp.compiled, nnmpc_module.gauss_newton_kernel = saved[1:]


def _run(plant, make, sc):
    make, context = make if isinstance(make, tuple) else (make, contextlib.nullcontext)
    with context():
        controller = make()
        start, cpu = time.perf_counter(), time.process_time()
        result = run_closed_loop(plant, controller, sc)
    return result, time.perf_counter() - start, time.process_time() - cpu


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--model", help="a saved control model (.npz); fitted and cached "
                                        "in /tmp when omitted")
    parser.add_argument("--scenario", default="steps")
    parser.add_argument("--repeats", type=int, default=5,
                        help="closed loops per controller (default: 5)")
    parser.add_argument("--recipe", choices=sorted(RECIPES), default="tank",
                        help="the control model fitted when --model is omitted (default: "
                             "tank)")
    args = parser.parse_args(argv)

    plant = CSTR()
    model = control_model(args.model, args.recipe)
    factories = {"NNMPC": lambda: NNMPC(model)}
    if model.input_tanks is not None:  # the same controller without carried windows
        factories["NNMPC fresh"] = (lambda: NNMPC(model), lambda: fresh_windows(model))
    if horizon_kernel() is not None:  # the same controller without numba, for comparison
        factories["NNMPC numpy"] = (lambda: NNMPC(model), numpy_paths)
    factories.update({"ideal NMPC": lambda: IdealNMPC(plant),
                      "linear MPC": lambda: LinearMPC(plant)})
    try:
        import casadi  # optional peer, skipped when absent

        factories["CasADi NMPC"] = lambda: CasadiNMPC(plant)
        peer = f"casadi {casadi.__version__}"
    except ImportError:
        peer = "casadi not installed: CasADi NMPC skipped (pip install -e '.[peers]')"
    kernels = "numba kernels" if horizon_kernel() is not None else (
        f"numpy paths ({ENV_VAR}=0 or numba not installed)")
    print(f"cstrctl {__version__}, Python {platform.python_version()}, "
          f"{platform.machine()}, {os.cpu_count()} cores, load average "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}; {kernels}; {peer}")
    memory = (f"tank filters {model.input_tanks} over {model.tank_length} inputs"
              if model.input_tanks is not None else f"input blocks {model.input_blocks}")
    print(f"control model: {args.model or args.recipe}, {model.n_network_inputs}-"
          f"{model.hidden_layer_size}-1, {memory}")

    sc = scenario(args.scenario)
    warm = scenario(args.scenario, n_samples=20, reference=[sc.reference_signal()[0]] * 20)
    for make in factories.values():  # warm up: kernels compiled or loaded, caches built
        _run(plant, make, warm)
    runs = {name: [] for name in factories}
    for _ in range(args.repeats):
        for name, make in factories.items():
            runs[name].append(_run(plant, make, sc))

    print(f"\nscenario {args.scenario!r}, {sc.n_samples} samples, {args.repeats} closed "
          f"loops per controller, taking turns")
    print(f"{'controller':12s} {'median ms':>9s} {'p95 ms':>7s} {'IAE':>9s} "
          f"{'loop wall s':>11s} {'loop CPU s':>10s} {'failed':>6s}")
    table = {}
    for name, rs in runs.items():
        times = 1e3 * np.concatenate([r.solve_time for r, _, _ in rs])
        met = rs[-1][0].metrics()
        table[name] = {"median": float(np.median(times)), "p95": float(np.percentile(times, 95)),
                       "iae": met.iae, "wall": float(np.median([w for _, w, _ in rs])),
                       "cpu": float(np.median([c for _, _, c in rs]))}
        t = table[name]
        print(f"{name:12s} {t['median']:9.4f} {t['p95']:7.3f} {t['iae']:9.4f} "
              f"{t['wall']:11.3f} {t['cpu']:10.3f} {met.n_failed:6d}")
    if "CasADi NMPC" in table:
        nn, cas, ideal = table["NNMPC"], table["CasADi NMPC"], table["ideal NMPC"]
        gap = 100 * (cas["iae"] / ideal["iae"] - 1)
        print(f"\nNNMPC / CasADi NMPC (same process): median step "
              f"{nn['median'] / cas['median']:.4f}, p95 {nn['p95'] / cas['p95']:.4f}, loop "
              f"wall {nn['wall'] / cas['wall']:.4f}")
        print(f"CasADi NMPC IAE vs the ideal NMPC: {gap:+.4f} % "
              f"({'within' if abs(gap) <= 0.5 else 'NOT within'} 0.5 %)")
    if "NNMPC fresh" in table:
        nn, fresh = table["NNMPC"], table["NNMPC fresh"]
        print(f"NNMPC / NNMPC fresh windows (same process): median step "
              f"{nn['median'] / fresh['median']:.4f}, loop CPU {nn['cpu'] / fresh['cpu']:.4f}")
    nn = table["NNMPC"]
    # CPU above wall: OpenBLAS's idle threads spin after a call (OPENBLAS_NUM_THREADS=1
    # gives CPU = wall and the same wall time)
    print(f"targets (issue 14 item 6): NNMPC median step {nn['median']:.4f} ms (<= 0.15), "
          f"600-sample loop wall {nn['wall']:.3f} s (<= 0.15; CPU {nn['cpu']:.3f} s)")


if __name__ == "__main__":
    main()
