"""Rodas5P (linearly implicit, `jaxfil.Rodas5P`), Kvaerno5 (implicit, chord Newton) and the
PyStokes + SciPy BDF pipeline on the project's benchmark problems, in one process.

Problems (paper parameters: a = 1, b0 = 4, k = 1, kbar = 0.4, eta = 1/6, WCA):

- `free32`, `free64`: the bench_solve problem, a free filament at s0 = 0.3 from a slightly
  perturbed straight shape to t = 2.5e5 (it stays nearly straight and translates);
- `tethered32`: tethered N = 32 at A_s = 200 from a perturbed straight shape to t = 1.5e6:
  buckling, then two beats of the Fig. 3 state (period 6.6e5);
- `free48`: free N = 48 at A_s = 480 from a perturbed straight shape to t = 1e6: the filament
  curls and starts to swim and oscillate (Fig. 3).

For each problem and tolerance (rtol, atol = rtol / 100), both solvers run the same
`jaxfil.simulate` call (101 saves), compiled beforehand; reported: steps (accepted and
rejected), wall time (best of `--repeats` calls) and the largest position error over the saves
against a reference solve (Rodas5P at rtol 1e-11; for the free N = 32 and 64 problems also
Kvaerno5 at rtol 1e-11, whose distance from it bounds the reference's own error). Per step
Rodas5P evaluates eight right-hand sides, one Jacobian and one LU factorisation; Kvaerno5 one
Jacobian and LU and 1 + 6 x (chord iterations) right-hand sides, about 13.

`pystokes` (in `--solvers`) is the baseline the project measures itself against: PyStokes
2.3.2's kernels, NumPy forces and `solve_ivp(method="BDF")` with its finite-difference Jacobian
(`_pystokes_pipeline.py`; one OpenMP thread), its right-hand side checked against
`fil.velocity` to 1e-10 first, run once per tolerance (`--pystokes-repeats`). Solvers are
compared at equal *error*, not equal tolerance: for each jaxfil run the PyStokes time at the
same error is interpolated (log-log, between the PyStokes runs that bracket it) and the ratio
printed; a jaxfil error outside the PyStokes runs' range is not compared.

    python experiments/bench_rosenbrock.py [--problems free32,tethered32] [--rtols 1e-6,1e-8]
        [--solvers kvaerno5,rodas5p,pystokes] [--repeats 2] [--json] [--step-parts]

`--step-parts` also splits a Rodas5P step (the solve's time per step at each rtol) into its
parts, each timed in a compiled loop at the run's last state: one structured Jacobian, one LU
factorisation of the 3N x 3N step matrix, eight right-hand sides and eight LU solves; the rest
is diffrax's and the method's own bookkeeping (controller, error norm, saving, loop).

Writes `experiments/output/bench_rosenbrock.json`.
"""

import argparse
import json
import pathlib
import time

import jax
import jax.numpy as jnp
import numpy as np
from _pystokes_pipeline import PyStokesFilament, load_pystokes
from _timing import per_call

import jaxfil
from jaxfil._stage_tangents import StageTangentKvaerno5

OUT = pathlib.Path(__file__).resolve().parent / "output"
PROBLEMS = {
    # name: (boundary, n_beads, activity number or None, stresslet, t_final)
    "free32": ("free", 32, None, 0.3, 2.5e5),
    "free64": ("free", 64, None, 0.3, 2.5e5),
    "tethered32": ("tethered", 32, 200.0, None, 1.5e6),
    "free48": ("free", 48, 480.0, None, 1.0e6),
}
SOLVERS = {"kvaerno5": StageTangentKvaerno5, "rodas5p": jaxfil.Rodas5P}
LABELS = (*SOLVERS, "pystokes")


def problem(name):
    boundary, n, activity, s0, t_final = PROBLEMS[name]
    if activity is None:
        fil = jaxfil.ActiveFilament(n_beads=n, boundary=boundary, stresslet=s0)
    else:
        fil = jaxfil.ActiveFilament.from_activity_number(activity, n_beads=n, boundary=boundary)
    r0 = jaxfil.straight(n, float(fil.bond_length), perturbation=0.1, seed=1)
    return fil, r0, t_final


def solve(fil, r0, t_final, solver, rtol, max_steps=2_000_000):
    return jaxfil.simulate(
        fil,
        r0,
        t_final,
        n_saves=101,
        rtol=rtol,
        atol=rtol * 1e-2,
        solver=solver,
        max_steps=max_steps,
    )


def timed(fn, repeats, *args):
    out = fn(*args)
    jax.block_until_ready(out.positions)
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn(*args)
        jax.block_until_ready(out.positions)
        best = min(best, time.perf_counter() - t0)
    return out, best


def step_parts(fil, r, per_step):
    """Print the parts of a Rodas5P step at state `r` against the measured `per_step` seconds."""
    n3 = r.size
    gamma_h = 0.19 * 1e3  # a typical gamma * step; the cost does not depend on its value

    def matrix(x):
        return jnp.eye(n3) - gamma_h * fil.velocity_jacobian(x).reshape(n3, n3)

    lu = jax.scipy.linalg.lu_factor(matrix(r))
    parts = {
        "Jacobian": per_call(fil.velocity_jacobian, r),
        "LU factor": per_call(lambda m: jax.scipy.linalg.lu_factor(m)[0], matrix(r)),
        "8 right-hand sides": 8 * per_call(fil.velocity, r),
        "8 LU solves": 8 * per_call(lambda x: jax.scipy.linalg.lu_solve(lu, x.ravel()), r),
    }
    rest = per_step - sum(parts.values())
    text = ", ".join(f"{k} {v * 1e6:.0f} us" for k, v in parts.items())
    print(
        f"    a step {per_step * 1e6:.0f} us: {text}; the rest (bookkeeping) {rest * 1e6:.0f} us "
        f"({rest / per_step:.0%})",
        flush=True,
    )
    return dict(per_step=per_step, rest=rest, **parts)


def equal_error_ratios(results):
    """{label: PyStokes seconds / label's seconds at label's error} over one problem's runs
    (`results`: {rtol: {label: row}}), for each jaxfil run whose error lies between two
    PyStokes runs' errors (log-log interpolation of PyStokes' time against its error)."""
    ps = sorted(
        (r["pystokes"]["error"], r["pystokes"]["seconds"])
        for r in results.values()
        if "pystokes" in r
    )
    out = {}
    if len(ps) < 2:
        return out
    log_e, log_s = np.log([e for e, _ in ps]), np.log([s for _, s in ps])
    for rtol, row in results.items():
        for label in SOLVERS:
            if label not in row:
                continue
            e = np.log(row[label]["error"])
            if not log_e[0] <= e <= log_e[-1]:
                continue
            seconds = float(np.exp(np.interp(e, log_e, log_s)))
            out[(rtol, label)] = seconds / row[label]["seconds"]
    return out


def print_table(rows):
    """The stored rows that have a PyStokes run, as the README's Markdown table."""
    print(
        "| problem | rtol | PyStokes + BDF: time, error | Kvaerno5: time, error | "
        "Rodas5P: time, error | PyStokes time at equal error / jaxfil's (Kvaerno5, Rodas5P) |"
    )
    print("|---|---|---|---|---|---|")
    for r in sorted(rows, key=lambda r: (r["problem"], -r["rtol"])):
        if "pystokes" not in r:
            continue
        cells = [
            f"{r[k]['seconds']:.2f} s, {r[k]['error']:.1e}" if k in r else "-"
            for k in ("pystokes", "kvaerno5", "rodas5p")
        ]
        eq = r.get("pystokes_over_at_equal_error", {})
        ratios = ", ".join(f"{eq[k]:.2f}x" if k in eq else "-" for k in ("kvaerno5", "rodas5p"))
        print(f"| {r['problem']} | {r['rtol']:g} | " + " | ".join(cells) + f" | {ratios} |")


def pystokes_pipeline(fil, r0):
    """The problem's PyStokes + BDF pipeline, its right-hand side checked against
    `fil.velocity` at the start and on a noisy arc."""
    pipeline = PyStokesFilament(fil)
    rng = np.random.default_rng(1)
    bent = np.asarray(jaxfil.arc(fil.n_beads, float(fil.bond_length), radius=60.0))
    configurations = {"start": np.asarray(r0), "arc": bent + 0.05 * rng.standard_normal(bent.shape)}
    pipeline.check_against(fil, configurations)
    return pipeline


def run_pystokes(pipeline, r0, t_final, rtol):
    """The PyStokes + BDF solve at `rtol` (atol = rtol / 100), as a Trajectory and its seconds."""
    ts = np.linspace(0.0, t_final, 101)
    positions, seconds, stats = pipeline.solve(np.asarray(r0), ts, rtol, rtol * 1e-2)
    traj = jaxfil.Trajectory(t=ts, positions=jnp.asarray(positions), stats=stats, result=None)
    return traj, seconds


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems", default="free32,tethered32,free48,free64")
    parser.add_argument("--rtols", default="1e-6,1e-8,1e-10")
    parser.add_argument("--reference-rtol", type=float, default=1e-11)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--pystokes-repeats", type=int, default=1)
    parser.add_argument("--solvers", default="kvaerno5,rodas5p")
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--step-parts", action="store_true")
    parser.add_argument(
        "--table", action="store_true", help="print the stored results as a Markdown table"
    )
    args = parser.parse_args()
    if args.table:
        print_table(json.loads((OUT / "bench_rosenbrock.json").read_text()))
        return
    labels = args.solvers.split(",")
    for label in labels:
        if label not in LABELS:
            parser.error(f"--solvers: {label!r} is not one of {', '.join(LABELS)}")
    if "pystokes" in labels and load_pystokes(1) is None:
        parser.error("--solvers pystokes: PyStokes 2.3.2 is not importable")
    path = OUT / "bench_rosenbrock.json"
    rows = json.loads(path.read_text()) if path.exists() else []
    for name in args.problems.split(","):
        fil, r0, t_final = problem(name)
        t0 = time.perf_counter()
        cache = OUT / "bench_rosenbrock_references" / f"{name}_{args.reference_rtol:g}.npz"
        if cache.exists():  # the reference of an earlier run (its positions and step count)
            c = np.load(cache)
            ref = jaxfil.Trajectory(
                t=c["t"],
                positions=jnp.asarray(c["positions"]),
                stats=dict(num_steps=int(c["steps"])),
                result=None,
            )
        else:
            ref = solve(fil, r0, t_final, jaxfil.Rodas5P(), args.reference_rtol)
            cache.parent.mkdir(exist_ok=True)
            np.savez(cache, t=ref.t, positions=ref.positions, steps=ref.stats["num_steps"])
        ref_s = time.perf_counter() - t0
        ref_check = None
        if name.startswith("free") and name != "free48":
            other = solve(fil, r0, t_final, StageTangentKvaerno5(), args.reference_rtol)
            ref_check = float(jnp.max(jnp.abs(other.positions - ref.positions)))
        print(
            f"{name}: reference (Rodas5P, rtol {args.reference_rtol:g}) {ref.stats['num_steps']} "
            f"steps in {ref_s:.0f} s; against Kvaerno5 at the same rtol: {ref_check}",
            flush=True,
        )
        scale = float(jnp.max(jnp.abs(ref.positions[-1] - ref.positions[-1, 0])))
        pipeline = pystokes_pipeline(fil, r0) if "pystokes" in labels else None
        for rtol in (float(r) for r in args.rtols.split(",")):
            results = {}
            for label in labels:
                if label == "pystokes":
                    best = np.inf
                    for _ in range(max(1, args.pystokes_repeats)):
                        out, seconds = run_pystokes(pipeline, r0, t_final, rtol)
                        best = min(best, seconds)
                    st = out.stats
                    steps, rejected = None, None  # BDF's counts are in its stats below
                    extra = f"nfev {st['nfev']}, njev {st['njev']}, nlu {st['nlu']} "
                    extra += f"({st['calls']} right-hand sides with the FD Jacobians)"
                else:
                    out, best = timed(solve, args.repeats, fil, r0, t_final, SOLVERS[label](), rtol)
                    steps = int(out.stats["num_steps"])
                    rejected = int(out.stats["num_rejected_steps"])
                    extra = f"{steps:7d} steps ({rejected} rejected)"
                err = float(jnp.max(jnp.abs(out.positions - ref.positions)))
                results[label] = dict(
                    steps=steps,
                    rejected=rejected,
                    seconds=best,
                    error=err,
                    relative_error=err / scale,
                )
                if label == "pystokes":
                    results[label].update(out.stats)
                print(
                    f"  rtol {rtol:g} {label:9s}: {extra}, {best:8.2f} s, max error "
                    f"{err:.2e} ({err / scale:.1e} of the size)",
                    flush=True,
                )
                if args.step_parts and label == "rodas5p":
                    per_step = best / results[label]["steps"]
                    results[label]["step_parts"] = step_parts(fil, out.positions[-1], per_step)
            # a solver not run this time keeps its row from an earlier run
            old = [r for r in rows if r["problem"] == name and r["rtol"] == rtol]
            results = {**{k: v for r in old for k, v in r.items() if k in LABELS}, **results}
            ratio = None
            if "kvaerno5" in results and "rodas5p" in results:
                ratio = results["kvaerno5"]["seconds"] / results["rodas5p"]["seconds"]
                print(f"  rtol {rtol:g}: Kvaerno5 / Rodas5P time {ratio:.2f}", flush=True)
            rows = [r for r in rows if not (r["problem"] == name and r["rtol"] == rtol)]
            rows.append(
                dict(
                    problem=name,
                    rtol=rtol,
                    t_final=t_final,
                    reference_rtol=args.reference_rtol,
                    reference_steps=int(ref.stats["num_steps"]),
                    reference_check=ref_check,
                    time_ratio=ratio,
                    **results,
                    date=time.strftime("%Y-%m-%d"),
                )
            )
            path.write_text(json.dumps(rows, indent=1))
        # every stored tolerance of the problem (earlier runs too) brackets the errors
        by_rtol = {r["rtol"]: r for r in rows if r["problem"] == name}
        for (rtol, label), ratio in equal_error_ratios(by_rtol).items():
            err = by_rtol[rtol][label]["error"]
            print(
                f"  {name}: PyStokes + BDF / {label} at its rtol {rtol:g} error {err:.1e}: "
                f"{ratio:.2f}x",
                flush=True,
            )
            for r in rows:
                if r["problem"] == name and r["rtol"] == rtol:
                    r.setdefault("pystokes_over_at_equal_error", {})[label] = ratio
        path.write_text(json.dumps(rows, indent=1))
    if args.json:
        print(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
