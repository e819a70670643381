"""Cost and memory of the gradient of a trajectory loss through `jaxfil.simulate`.

A tethered filament (N = 16 by default, A_s = 400: it buckles and beats with period ~5.6e4) from
a slightly perturbed straight shape is integrated deterministically (Kvaerno5, PID, rtol = 1e-6)
for t_final = 2e5, ~10^4 implicit steps (`traj.stats["num_steps"]` is printed). The loss is a
scalar of the trajectory (sum over saved frames of the squared transverse coordinates plus
the final x coordinates); its gradient with respect to (s0, kbar) is taken by reverse mode with

- the default adjoint of `simulate` (`diffrax.RecursiveCheckpointAdjoint(checkpoints=C)`, C one
  per step within a 32 MiB budget: `jaxfil._integrate.default_checkpoints`) and the default solver,
  diffrax's `Kvaerno5` whose steps are differentiated by the batched stage-Jacobian tangent
  rule (`jaxfil._stage_tangents`);
- `diffrax.RecursiveCheckpointAdjoint(checkpoints=C)` for a few C;
- the default adjoint with `solver=diffrax.Kvaerno5(scan_kind="bounded")`: diffrax's own
  differentiation of the step, stage by stage through optimistix's implicit-function adjoint
  (the stage loop as a scan, diffrax's cheapest variant of that route);

and by forward mode (`jax.jacfwd` with `diffrax.ForwardMode()`: one tangent per parameter,
memory independent of the number of steps), with the default solver and with diffrax's route.

In one process, runs alternating between the variants: compile time (first call minus the best
later call) and run time (best of `--repeats`) of each, and the ratio to the forward solve with
the default solver (the same forward solve as `diffrax.Kvaerno5()`'s, timed too).

Memory: for several step budgets (`max_steps`, with t_final scaled so that the solve uses most
of it), XLA's temporary allocation of the compiled gradient
(`jax.jit(f).lower(...).compile().memory_analysis().temp_size_in_bytes`) with the default
adjoint and with a fixed C, against that of the forward solve; the peak RSS of the process
(`resource.getrusage`) is reported at the end.

    python experiments/bench_gradient.py [--n-beads 16] [--t-final 2e5] [--repeats 1]
        [--checkpoints 32 256] [--quick] [--json]
"""

import argparse
import json
import resource
import time

import diffrax
import jax
import jax.numpy as jnp
import numpy as np

import jaxfil

# compile times are measured: compile afresh, nothing loaded from the persistent cache
jax.config.update("jax_enable_compilation_cache", False)

RTOL, ATOL = 1e-6, 1e-8


def make_problem(n_beads):
    fil = jaxfil.ActiveFilament.from_activity_number(400.0, n_beads=n_beads, boundary="tethered")
    r0 = jaxfil.straight(n_beads, perturbation=0.05, seed=0)
    return fil, r0


def loss_fn(fil, r0, t_final, max_steps, adjoint, solver=None):
    def loss(theta):
        f = jaxfil.with_parameters(
            fil, stresslet=jnp.exp(theta[0]), bending_rigidity=jnp.exp(theta[1])
        )
        traj = jaxfil.simulate(
            f,
            r0,
            t_final,
            n_saves=21,
            rtol=RTOL,
            atol=ATOL,
            max_steps=max_steps,
            adjoint=adjoint,
            solver=solver,
        )
        return jnp.sum(traj.positions[..., 1:] ** 2) * 1e-3 + jnp.sum(traj.positions[-1, :, 0])

    return loss


def timed_alternating(fns, arg, repeats):
    """Compile time (first call minus the best later call) and best run time of each function,
    the runs alternating between the functions so that a drift of the host's speed hits all
    of them alike."""
    first = {}
    for name, fn in fns.items():
        t = time.perf_counter()
        jax.block_until_ready(fn(arg))
        first[name] = time.perf_counter() - t
    best = dict.fromkeys(fns, float("inf"))
    for _ in range(repeats):
        for name, fn in fns.items():
            t = time.perf_counter()
            jax.block_until_ready(fn(arg))
            best[name] = min(best[name], time.perf_counter() - t)
    return {name: (first[name] - best[name], best[name]) for name in fns}


def temp_bytes(fn, arg):
    compiled = jax.jit(fn).lower(arg).compile()
    m = compiled.memory_analysis()
    return int(m.temp_size_in_bytes) if m is not None else -1


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--n-beads", type=int, default=16)
    p.add_argument("--t-final", type=float, default=None, help="default 2e5: ~1e4 steps at N = 16")
    p.add_argument("--repeats", type=int, default=1)
    p.add_argument("--checkpoints", type=int, nargs="+", default=[32, 256])
    p.add_argument("--quick", action="store_true", help="tiny run (N = 8, few steps)")
    p.add_argument("--json", action="store_true", help="also print one JSON line")
    args = p.parse_args(argv)
    if args.quick:
        args.n_beads, args.repeats, args.checkpoints = 8, 1, [8]
    fil, r0 = make_problem(args.n_beads)
    theta = jnp.log(jnp.array([float(fil.stresslet), float(fil.bending_rigidity)]))

    # the beating tethered N = 16 filament at A_s = 400 takes ~2900 steps per period (5.6e4)
    # at rtol 1e-6, so t_final = 2e5 is ~1e4 steps; --quick: N = 8 over t = 3000 (~100 steps)
    t_final = args.t_final if args.t_final is not None else (3000.0 if args.quick else 2e5)
    traj = jaxfil.simulate(fil, r0, t_final, n_saves=2, rtol=RTOL, atol=ATOL, max_steps=10**6)
    n_steps = traj.stats["num_steps"]
    max_steps = int(1.5 * n_steps) + 100
    print(
        f"N = {args.n_beads}, t_final = {t_final:.4g}: {n_steps} steps (max_steps {max_steps})",
        flush=True,
    )

    # The baseline is the forward solve with the default solver; the same solve with diffrax's
    # plain `Kvaerno5()` is timed too (the tangent rule changes nothing in a forward solve).
    # "diffrax stages": the step differentiated by diffrax itself, stage by stage.
    stagewise = diffrax.Kvaerno5(scan_kind="bounded")
    fns = {
        "forward loss": jax.jit(loss_fn(fil, r0, t_final, max_steps, None)),
        "forward, diffrax Kvaerno5": jax.jit(
            loss_fn(fil, r0, t_final, max_steps, None, diffrax.Kvaerno5())
        ),
        "grad, default adjoint": jax.jit(jax.grad(loss_fn(fil, r0, t_final, max_steps, None))),
    }
    for c in args.checkpoints:
        adj = diffrax.RecursiveCheckpointAdjoint(checkpoints=c)
        fns[f"grad, checkpoints={c}"] = jax.jit(jax.grad(loss_fn(fil, r0, t_final, max_steps, adj)))
    fns["grad, diffrax stages"] = jax.jit(
        jax.grad(loss_fn(fil, r0, t_final, max_steps, None, stagewise))
    )
    # forward mode: one tangent per parameter (two here), memory independent of the step count
    forward_mode = diffrax.ForwardMode()
    fns["jacfwd, ForwardMode"] = jax.jit(
        jax.jacfwd(loss_fn(fil, r0, t_final, max_steps, forward_mode))
    )
    fns["jacfwd, diffrax stages"] = jax.jit(
        jax.jacfwd(loss_fn(fil, r0, t_final, max_steps, forward_mode, stagewise))
    )
    times = timed_alternating(fns, theta, args.repeats)
    r_fwd = times["forward loss"][1]
    rows = [
        {"what": name, "compile_s": c, "run_s": r, "ratio": r / r_fwd}
        for name, (c, r) in times.items()
    ]
    grads = {
        name: np.asarray(fn(theta)) for name, fn in fns.items() if not name.startswith("forward")
    }
    ref = grads["grad, default adjoint"]
    for row in rows:
        if row["what"] in grads:
            row["max_rel_diff_vs_default"] = float(
                np.max(np.abs(grads[row["what"]] - ref) / np.abs(ref))
            )
    print(f"\n{'':28s} {'compile s':>10s} {'run s':>9s} {'run / forward':>14s} {'grad diff':>10s}")
    for row in rows:
        diff = row.get("max_rel_diff_vs_default")
        print(
            f"{row['what']:28s} {row['compile_s']:10.1f} {row['run_s']:9.3f} {row['ratio']:14.2f} "
            + (f"{diff:10.1e}" if diff is not None else "")
        )

    # memory against the step budget: temp allocation of the compiled executables
    budgets = [100, 300, 1000] if args.quick else [1000, 4000, 16_000, 64_000]
    c_fixed = args.checkpoints[0]
    mem = []
    for steps in budgets:
        t_b = t_final * steps / n_steps
        m_fwd = temp_bytes(loss_fn(fil, r0, t_b, steps, None), theta)
        m_def = temp_bytes(jax.grad(loss_fn(fil, r0, t_b, steps, None)), theta)
        adj = diffrax.RecursiveCheckpointAdjoint(checkpoints=c_fixed)
        m_fix = temp_bytes(jax.grad(loss_fn(fil, r0, t_b, steps, adj)), theta)
        m_fm = temp_bytes(jax.jacfwd(loss_fn(fil, r0, t_b, steps, diffrax.ForwardMode())), theta)
        mem.append(
            {
                "max_steps": steps,
                "forward": m_fwd,
                "grad_default": m_def,
                "grad_fixed": m_fix,
                "forward_mode": m_fm,
            }
        )
    state = 3 * args.n_beads * 8
    print(f"\nXLA temp allocation (MiB); one state = {state} B; fixed C = {c_fixed}")
    print(
        f"{'max_steps':>10s} {'forward':>9s} {'grad default':>13s} {'grad C fixed':>13s} "
        f"{'ForwardMode':>12s}"
    )
    for m in mem:
        print(
            f"{m['max_steps']:10d} {m['forward'] / 2**20:9.2f} {m['grad_default'] / 2**20:13.2f} "
            f"{m['grad_fixed'] / 2**20:13.2f} {m['forward_mode'] / 2**20:12.2f}"
        )
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak RSS of this process: {rss:.0f} MiB")
    if args.json:
        out = {
            "n_beads": args.n_beads,
            "t_final": t_final,
            "num_steps": n_steps,
            "max_steps": max_steps,
            "timings": rows,
            "memory_temp_bytes": mem,
            "fixed_checkpoints": c_fixed,
            "peak_rss_mib": rss,
            "device": jax.devices()[0].platform,
        }
        print(json.dumps(out))


if __name__ == "__main__":
    main()
