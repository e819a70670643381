"""The cost of a beat observable's gradient through `jaxfil.limit_cycle`, against period solves.

On the tethered N = 32 beat at A_s = 200 (paper parameters), started from its converged orbit
(`experiments/output/limit_cycle_seeds/tethered32_orbit.npz`, written by
`experiments/cycle_gradients.py`), all in one process, each timed after compiling:

1. one forward solve over the period (the units: with Rodas5P, the default forward solver, and
   with the differentiable Kvaerno5);
2. `jaxfil.limit_cycle` alone (from the converged orbit: one Newton pass, which is the
   convergence check);
3. the reverse-mode gradient of the mean dissipated power with respect to a per-bead profile
   (`stresslet`, and `bending_rigidity` with `--profiles both`), which runs 2. and the
   implicit-function rule, by `limit_cycle`'s `derivative` route: by default ("auto", here
   "variational") one solve of the forced variational equation with a tangent per profile
   entry; "replay": one solve recording its steps and the discrete adjoint through them;
4. unless `--derivative replay` was asked for, the same gradient by the replay route, timed,
   and the largest difference between the two, relative to the gradient's largest entry.

Prints the times and the ratios to 1.; the extra cost of the gradient is 3. minus 2.

    python experiments/bench_cycle_gradient.py [--rtol 1e-8] [--tol 1e-4] [--profiles stresslet]
        [--solver default|rodas5p] [--derivative auto|variational|replay]
"""

import argparse
import pathlib
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxfil
from jaxfil._integrate import default_solver
from jaxfil._limit_cycle import _flow

OUT = pathlib.Path(__file__).resolve().parent / "output"
ORBIT = OUT / "limit_cycle_seeds" / "tethered32_orbit.npz"


def timed(fn, *args, repeats=1):
    jax.block_until_ready(fn(*args))  # compile (and a first run)
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t0)
    return best


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rtol", type=float, default=1e-8)
    parser.add_argument("--tol", type=float, default=1e-4, help="Newton tolerance (length)")
    parser.add_argument("--profiles", choices=("stresslet", "both"), default="stresslet")
    parser.add_argument(
        "--solver",
        choices=("default", "rodas5p"),
        default="default",
        help="limit_cycle's `solver`: default (the derivative's recorded solve and its replay "
        "by Kvaerno5) or jaxfil.Rodas5P() (recorded and replayed by Rodas5P's own step "
        "derivative, second derivatives of the field included)",
    )
    parser.add_argument("--derivative", choices=("auto", "variational", "replay"), default="auto")
    args = parser.parse_args()
    rtol, atol = args.rtol, args.rtol * 1e-2
    seed = np.load(ORBIT)
    x0, period = jnp.asarray(seed["positions"]), float(seed["period"])
    base = jaxfil.ActiveFilament.from_activity_number(200.0, n_beads=32, boundary="tethered")
    n = base.n_beads
    kw = dict(tol=args.tol, rtol=rtol, atol=atol, method="dense", period_window=None)

    if args.solver == "rodas5p":
        kw["solver"] = jaxfil.Rodas5P()
    units = {}
    for label, forward in (("Rodas5P", jaxfil.Rodas5P()), ("Kvaerno5", default_solver())):
        solve = jax.jit(
            lambda x, s=forward: _flow(base, x, period, rtol, atol, 1_000_000, s, (1.0,))
        )
        units[label] = timed(solve, x0, repeats=2)
        print(f"one period solve, {label}: {units[label]:.1f} s", flush=True)

    def ratios(seconds):
        return ", ".join(f"{seconds / t:.2f} {label} solves" for label, t in units.items())

    def model(s, k):
        return jaxfil.with_parameters(base, stresslet=s, bending_rigidity=k)

    s_prof = jnp.full(n, base.stresslet)
    k_prof = base.bending_rigidity
    if args.profiles == "both":
        k_prof = jnp.full(n, k_prof)

    @jax.jit
    def cycle_only(s, k):
        return jaxfil.limit_cycle(model(s, k), x0, period, throw=False, **kw).period

    def power(s, k, derivative):
        fil = model(s, k)
        cycle = jaxfil.limit_cycle(fil, x0, period, throw=False, derivative=derivative, **kw)
        return jaxfil.cycle_observables(fil, cycle).power

    argnums = (0, 1) if args.profiles == "both" else 0
    t_cycle = timed(cycle_only, s_prof, k_prof)
    print(f"limit_cycle from the orbit: {t_cycle:.1f} s = {ratios(t_cycle)}", flush=True)
    routes = [args.derivative] + ([] if args.derivative == "replay" else ["replay"])
    grads = {}
    for route in routes:
        grad = jax.jit(jax.grad(lambda s, k, r=route: power(s, k, r), argnums=argnums))
        grads[route] = np.concatenate([np.ravel(g) for g in jax.tree.leaves(grad(s_prof, k_prof))])
        t_grad = timed(grad, s_prof, k_prof)
        extra = t_grad - t_cycle
        print(
            f"gradient of the mean power w.r.t. the {args.profiles} profile(s), derivative="
            f"{route!r}: {t_grad:.1f} s = {ratios(t_grad)}; beyond the limit cycle "
            f"{extra:.1f} s = {ratios(extra)}",
            flush=True,
        )
        print(f"  gradient (first entries): {grads[route][:4]}", flush=True)
    if len(grads) == 2:
        a, b = grads.values()
        print(
            f"the two routes' gradients differ by {np.max(np.abs(a - b)) / np.max(np.abs(b)):.1e} "
            "of the largest entry",
            flush=True,
        )


if __name__ == "__main__":
    main()
