"""A W-method that keeps its Jacobian over steps (ROS34PW2, `_wmethod.py`) against Rodas5P
(a fresh exact Jacobian and LU each step), on `bench_rosenbrock.py`'s problems, in one process.

Issue 20 left "optionally a W-method variant that keeps the Jacobian over steps while they
succeed". A Rodas5P step at N = 64 is 54-60 % Jacobian, so a method that needs none most steps
looks cheap; whether it is depends on how many more steps it takes. Each problem and tolerance
(rtol, atol = rtol / 100) runs the same `jaxfil.simulate` call with:

- `rodas5p`: the library's default for forward runs;
- `w1`: ROS34PW2 with an exact Jacobian every step (`jacobian_age=1`: the method's own order);
- `w20`: ROS34PW2 keeping the Jacobian for 20 steps and its LU while the step stays within a
  factor 1.5 (the W-method proper).

Reported: steps (rejected), wall time (best of `--repeats`, compiled beforehand), the largest
position error over the 101 saves against `bench_rosenbrock.py`'s cached rtol 1e-11 reference,
and Rodas5P's time over each W-method run's (> 1: the W-method is faster). Errors differ, so
read the ratios with them.

    python experiments/bench_wmethod.py [--problems free32,free64,tethered32] [--rtols 1e-6,1e-8]

Writes `experiments/output/bench_wmethod.json`.
"""

import argparse
import json
import pathlib

import jax.numpy as jnp
import numpy as np
from _wmethod import Ros34PW2
from bench_rosenbrock import problem, solve, timed

import jaxfil

OUT = pathlib.Path(__file__).resolve().parent / "output"
SOLVERS = {
    "rodas5p": jaxfil.Rodas5P,
    "w1": lambda: Ros34PW2(jacobian_age=1),
    "w20": lambda: Ros34PW2(jacobian_age=20, step_ratio=1.5),
}


def check_order():
    """The W-property, checked first: with fixed steps on a stiff non-autonomous problem
    (y0' = -50 (y0 - cos t), y1' = -y1^2 + y0 sin t) the error at t = 2 falls as h^3, with an
    exact Jacobian every step and with the first step's Jacobian kept for the whole run."""
    import diffrax

    def f(t, y, args):
        return jnp.stack([-50.0 * (y[0] - jnp.cos(t)), -(y[1] ** 2) + jnp.sin(t) * y[0]])

    y0, ts = jnp.array([0.0, 1.0]), jnp.linspace(0.0, 2.0, 9)
    ref = diffrax.diffeqsolve(
        diffrax.ODETerm(f), diffrax.Kvaerno5(), 0.0, 2.0, 1e-3, y0, max_steps=100_000,
        stepsize_controller=diffrax.PIDController(rtol=1e-13, atol=1e-13),
        saveat=diffrax.SaveAt(ts=ts),
    ).ys  # fmt: skip
    orders = {}
    for label, solver in [("exact", Ros34PW2(jacobian_age=1)),
                          ("kept", Ros34PW2(jacobian_age=10**6, step_ratio=1e9))]:  # fmt: skip
        errors = []
        for n in (20, 40, 80, 160):
            sol = diffrax.diffeqsolve(
                diffrax.ODETerm(f), solver, 0.0, 2.0, jnp.asarray(2.0 / n), y0,
                saveat=diffrax.SaveAt(ts=ts),
            )  # fmt: skip
            errors.append(float(jnp.max(jnp.abs(sol.ys - ref))))
        orders[label] = np.log2(np.array(errors[:-1]) / np.array(errors[1:])).tolist()
        print(f"fixed-step orders, {label} Jacobian: {np.round(orders[label], 2)}", flush=True)
        if min(orders[label]) < 2.6:
            raise SystemExit(f"ROS34PW2 is not of order 3 with the {label} Jacobian")
    return orders


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems", default="free32,free64,tethered32")
    parser.add_argument("--rtols", default="1e-6,1e-8")
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    rows = [dict(check="fixed-step orders", orders=check_order())]
    for name in args.problems.split(","):
        fil, r0, t_final = problem(name)
        cache = OUT / "bench_rosenbrock_references" / f"{name}_1e-11.npz"
        ref = jnp.asarray(np.load(cache)["positions"]) if cache.exists() else None
        if ref is None:
            ref = solve(fil, r0, t_final, jaxfil.Rodas5P(), 1e-11).positions
        for rtol in (float(r) for r in args.rtols.split(",")):
            row = dict(problem=name, rtol=rtol)
            for label, make in SOLVERS.items():
                out, seconds = timed(solve, args.repeats, fil, r0, t_final, make(), rtol)
                row[label] = dict(
                    steps=int(out.stats["num_steps"]),
                    rejected=int(out.stats["num_rejected_steps"]),
                    seconds=seconds,
                    error=float(jnp.max(jnp.abs(out.positions - ref))),
                )
                r = row[label]
                ratio = row["rodas5p"]["seconds"] / seconds
                print(
                    f"{name:10s} rtol {rtol:g} {label:8s} {r['steps']:7d} steps "
                    f"({r['rejected']} rejected) {seconds:8.3f} s  error {r['error']:.2e}  "
                    f"Rodas5P / this {ratio:.2f}",
                    flush=True,
                )
            rows.append(row)
    OUT.mkdir(exist_ok=True)
    (OUT / "bench_wmethod.json").write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    import jax

    jax.config.update("jax_enable_x64", True)
    main()
