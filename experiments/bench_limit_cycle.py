"""Limit cycles of beating filaments at the paper's size: cost against forward solves.

For each problem a filament (paper parameters) is run from a perturbed straight shape onto its
attractor with `jaxfil.simulate` and classified (`jaxfil.classify_run`); the last frame and the
period estimate are cached in `experiments/output/limit_cycle_seeds/` (`--resettle` redoes
them). From that frame, with the period guess off by `--period-error` (3 % by default, as a
user's estimate from a short window would be), `jaxfil.limit_cycle` finds the orbit by each
route (`--methods`: `dense`, the default route, whose Newton passes carry the monodromy
matrix by the variational equation through `jaxfil._rosenbrock.VariationalRodas5P`;
`dense-kvaerno5`, the same by forward mode through the differentiable `Kvaerno5` solve, what
`solver=jaxfil.default_solver()` gives; `krylov`). The baselines, run in the same process and
compiled beforehand, are one forward solve over one period from the same frame at the same
tolerances, with `Rodas5P` (the default forward solver) and with `Kvaerno5`; every time is
given as a ratio to each. `limit_cycle` is called once per route; its compile time (measured by
`jaxfil._cache.CompileTime`) is taken off and given separately.

Problems (`--problems`):
- `tethered32`: tethered N = 32 at A_s = 200 (the README movie's beat, period about 6.6e5);
- `tethered64`: tethered N = 64 at A_s = 576 (Fig. 3 sweep; seeded from its saved run when
  `experiments/output/fig3_runs/tethered_N64_A576.cont1.h5` is there).

Prints a table; writes `experiments/output/bench_limit_cycle.json`.

    python experiments/bench_limit_cycle.py                      # tethered32, dense and krylov
    python experiments/bench_limit_cycle.py --problems tethered64 --methods krylov
"""

import argparse
import json
import pathlib
import time

import h5py
import jax
import jax.numpy as jnp
import numpy as np

import jaxfil
from jaxfil._cache import CompileTime
from jaxfil._integrate import default_solver
from jaxfil._limit_cycle import _flow

OUT = pathlib.Path(__file__).resolve().parent / "output"
SEEDS = OUT / "limit_cycle_seeds"
PROBLEMS = {
    "tethered32": dict(n_beads=32, activity=200.0, boundary="tethered", t_settle=3e6),
    "tethered64": dict(
        n_beads=64,
        activity=576.0,
        boundary="tethered",
        t_settle=2e6,
        run=OUT / "fig3_runs" / "tethered_N64_A576.cont1.h5",
    ),
}


def seed(name, spec, resettle):
    """The last frame of a settled run and its period estimate (cached)."""
    path = SEEDS / f"{name}.npz"
    if path.exists() and not resettle:
        data = np.load(path)
        return data["positions"], float(data["period"]), str(data["source"])
    fil = jaxfil.ActiveFilament.from_activity_number(
        spec["activity"], n_beads=spec["n_beads"], boundary=spec["boundary"]
    )
    run = spec.get("run")
    if run is not None and run.exists():
        with h5py.File(run, "r") as f:
            positions, times = np.asarray(f["positions"]), np.asarray(f["t"])
        source = f"saved run {run.name}"
    else:
        r0 = jaxfil.straight(spec["n_beads"], perturbation=0.05, seed=0)
        traj = jaxfil.simulate(fil, r0, spec["t_settle"], n_saves=1201, rtol=1e-7, atol=1e-9)
        positions, times = np.asarray(traj.positions), np.asarray(traj.t)
        source = f"simulate from a perturbed straight shape to t = {spec['t_settle']:g}"
    state = jaxfil.classify_run(fil, times, positions)
    period = state.period
    if state.state != "oscillating" and run is not None and run.exists():
        # the Fig. 3 sweep classified the run's segments together (more periods than this
        # continuation segment alone holds): its period
        sweep = jaxfil.read_sweep(run.parent)
        (record,) = [m for m in sweep["members"] if m["name"] == run.name.split(".")[0]]
        if record["state"] == "oscillating":
            period = record["period"]
            source += " (period from the sweep's classification of all its segments)"
    if period is None:
        raise RuntimeError(f"{name}: the settled state is {state.summary()}, not a beat")
    SEEDS.mkdir(parents=True, exist_ok=True)
    np.savez(path, positions=positions[-1], period=period, source=source)
    return positions[-1], float(period), source


def timed(fn, *args, **kwargs):
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(*args, **kwargs))
    return out, time.perf_counter() - t0


def tangent_costs(fil, x0, t, rtol, atol, solver, rows, name):
    """One solve carrying k forward tangents against the plain solve, compiled beforehand."""

    def end(x):
        return _flow(fil, x, t, rtol, atol, 1_000_000, solver)[-1]

    primal = jax.jit(end)
    timed(primal, x0)
    _, t_primal = timed(primal, x0)
    batched = jax.jit(lambda v: jax.vmap(lambda d: jax.jvp(end, (x0,), (d,))[1])(v))
    for k in (1, 4, 12, x0.size):
        tangents = jax.random.normal(jax.random.key(k), (k,) + x0.shape)
        timed(batched, tangents)
        _, t_k = timed(batched, tangents)
        rows.append(dict(problem=name, tangents=k, solve_s=t_primal, with_tangents_s=t_k))
        print(
            f"  {k:4d} tangents: {t_k:.2f} s = {t_k / t_primal:.2f} plain solves ({t_primal:.2f} s)"
        )


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems", nargs="+", default=["tethered32"], choices=list(PROBLEMS))
    parser.add_argument(
        "--methods",
        nargs="+",
        default=["dense", "dense-kvaerno5", "krylov"],
        choices=["dense", "dense-kvaerno5", "krylov"],
    )
    parser.add_argument("--period-error", type=float, default=0.03)
    parser.add_argument("--rtol", type=float, default=1e-8)
    parser.add_argument("--tol", type=float, default=1e-5, help="Newton tolerance (bead radii)")
    parser.add_argument("--resettle", action="store_true")
    parser.add_argument(
        "--tangent-costs",
        action="store_true",
        help="also time one solve over a quarter period carrying 1, 4, 12 and 3N tangents",
    )
    args = parser.parse_args()
    jax.config.update("jax_enable_compilation_cache", False)  # compile times are measured
    rtol, atol = args.rtol, args.rtol * 1e-2
    rows = []
    for name in args.problems:
        spec = PROBLEMS[name]
        x0, period, source = seed(name, spec, args.resettle)
        fil = jaxfil.ActiveFilament.from_activity_number(
            spec["activity"], n_beads=spec["n_beads"], boundary=spec["boundary"]
        )
        x0 = jnp.asarray(x0)
        guess = period * (1.0 + args.period_error)
        print(f"{name}: seed from {source}; period estimate {period:.6g}, guess {guess:.6g}")
        solver = default_solver()
        forward = jax.jit(_flow, static_argnums=(3, 4, 5, 6))
        baselines = {}
        for label, base in (("rodas5p", jaxfil.Rodas5P()), ("kvaerno5", solver)):
            flow_args = (fil, x0, period, rtol, atol, 1_000_000, base)
            _, t_first = timed(forward, *flow_args)
            _, baselines[label] = timed(forward, *flow_args)
            print(
                f"  forward solve over one period, {label}: {baselines[label]:.2f} s (first "
                f"call {t_first:.2f} s)"
            )
        t_solve = baselines["rodas5p"]
        if args.tangent_costs:
            tangent_costs(fil, x0, period / 4, rtol, atol, solver, rows, name)
        for method in args.methods:
            kw = dict(tol=args.tol, rtol=rtol, atol=atol, verbose=True)
            if method == "dense-kvaerno5":  # the dense route by forward mode through Kvaerno5
                kw.update(method="dense", solver=solver)
            else:
                kw.update(method=method)
            # one call (a period solve is long): its compile time, measured, is taken off
            with CompileTime() as compile_time:
                cycle, t_lc_first = timed(jaxfil.limit_cycle, fil, x0, guess, **kw)
            t_lc = t_lc_first - compile_time.total
            mult = np.asarray(cycle.multipliers)
            row = dict(
                problem=name,
                method=method,
                n_beads=spec["n_beads"],
                period=float(cycle.period),
                period_estimate=period,
                period_guess=guess,
                residual=float(cycle.residual),
                status=int(cycle.status),
                iterations=int(cycle.iterations),
                monodromy_evaluations=int(cycle.monodromy_evaluations),
                stable=bool(cycle.stable),
                leading_multipliers=[[float(m.real), float(m.imag)] for m in mult[:8]],
                multiplier_errors=[float(e) for e in np.asarray(cycle.multiplier_errors)[:8]],
                forward_solve_s=t_solve,
                forward_solve_kvaerno5_s=baselines["kvaerno5"],
                limit_cycle_s=t_lc,
                limit_cycle_first_call_s=t_lc_first,
                ratio=t_lc / t_solve,
                ratio_kvaerno5=t_lc / baselines["kvaerno5"],
            )
            rows.append(row)
            print(
                f"  {method:7s} T = {row['period']:.8g}, residual {row['residual']:.1e}, "
                f"{row['iterations']} Newton iterations, {row['monodromy_evaluations']} tangent "
                f"solves: {t_lc:.1f} s = {row['ratio']:.1f} Rodas5P forward solves, "
                f"{row['ratio_kvaerno5']:.1f} Kvaerno5 ones (with compiling {t_lc_first:.1f} s); "
                f"|mu| {np.round(np.abs(mult[:6]), 4)}",
                flush=True,
            )
    OUT.mkdir(exist_ok=True)
    (OUT / "bench_limit_cycle.json").write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
