"""Ensemble throughput: `jaxfil.simulate_ensemble` (one vmapped solve) vs sequential runs.

A batch of B short runs of a small filament (default N = 16, B = 64), deterministic (a sweep of
the activity s0, `Rodas5P` adaptive, the default on concrete values) and Brownian (one s0, B
noise seeds, Euler-Maruyama), each timed as one vmapped `simulate_ensemble` call against B
sequential `jaxfil.simulate` calls (after a warm-up of each, so compilation is excluded;
sequential runs reuse one compiled solve). Checks that the members agree, prints a table;
`--json` adds one JSON line.

    python experiments/bench_ensemble.py [--n-beads 16] [--batch 64] [--t-final 20]
        [--sequential 16] [--devices] [--json] [--parts]

`--sequential K` times only K of the B sequential runs and scales by B/K (the runs are
identical in cost up to step counts, which are reported). `--devices` also shards the members
over all visible devices (`devices=jax.devices()`). `--parts` times the parts of an implicit
step (velocity, the structured Jacobian, LU factorisation and solve of the 3N x 3N step
matrix, the Cholesky factor of the mobility) for one member and vmapped over the batch, each
inside a compiled loop, and prints the cost per member both ways: what batching gains.
"""

import argparse
import json
import time

import jax
import jax.numpy as jnp
import numpy as np
from _timing import per_call

import jaxfil


def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    jax.block_until_ready(out.positions)
    return out, time.perf_counter() - t0


def run_case(name, fils, r0, t_final, kwargs, keys, n_sequential, devices):
    batch = len(fils) if isinstance(fils, list) else len(keys)
    member = (lambda b: fils[b]) if isinstance(fils, list) else (lambda b: fils)
    seeds = list(keys) if keys is not None else [None] * batch

    def ensemble(devs=None):
        return jaxfil.simulate_ensemble(fils, r0, t_final, keys=keys, devices=devs, **kwargs)

    def one(b):
        return jaxfil.simulate(member(b), r0, t_final, key=seeds[b], **kwargs)

    _timed(ensemble)  # compile
    _timed(lambda: one(0))  # compile
    out, t_batch = _timed(ensemble)
    k = min(n_sequential, batch)
    members = np.linspace(0, batch - 1, k).astype(int)
    t_seq = 0.0
    worst = 0.0
    for b in members:
        single, dt = _timed(lambda b=b: one(int(b)))
        t_seq += dt
        worst = max(worst, float(np.max(np.abs(np.asarray(single.positions - out.positions[b])))))
    t_seq_total = t_seq * batch / k
    row = {
        "case": name,
        "batch": batch,
        "n_beads": int(r0.shape[0]),
        "vmapped_s": t_batch,
        "sequential_s": t_seq_total,
        "sequential_measured_runs": int(k),
        "throughput_ratio": t_seq_total / t_batch,
        "max_member_difference": worst,
        "steps_min_max": [int(np.min(out.stats["num_steps"])), int(np.max(out.stats["num_steps"]))],
    }
    if devices:
        _timed(lambda: ensemble(jax.devices()))
        _, t_sharded = _timed(lambda: ensemble(jax.devices()))
        row["sharded_s"] = t_sharded
        row["n_devices"] = len(jax.devices())
    return row


def parts_table(n, b):
    """Per-member cost of the parts of a step, one member against vmapped over `b`."""
    fil = jaxfil.ActiveFilament(n_beads=n, stresslet=0.3)
    r0 = jaxfil.straight(n, perturbation=0.05, seed=0)
    batch = r0[None] + 1e-3 * jax.random.normal(jax.random.key(0), (b, n, 3))

    def step_matrix(r):
        return jnp.eye(3 * n) - 50.0 * fil.velocity_jacobian(r).reshape(3 * n, 3 * n)

    def lu_solve(r):
        lu = jax.scipy.linalg.lu_factor(step_matrix(r))
        return jax.scipy.linalg.lu_solve(lu, r.ravel())

    parts = {
        "velocity": fil.velocity,
        "structured Jacobian": fil.velocity_jacobian,
        "Jacobian + LU factor and solve": lu_solve,
        "mobility + Cholesky": lambda r: jnp.linalg.cholesky(fil.mobility(r)),
    }
    print(f"\nparts of a step, N = {n}: per member, one at a time and vmapped over {b}")
    print(f"{'part':<32} {'one':>10} {'vmapped':>10} {'gain':>6}")
    for name, fn in parts.items():
        one = per_call(fn, r0, 200)
        many = per_call(jax.vmap(fn), batch, 20) / b
        print(f"{name:<32} {one * 1e6:7.1f} us {many * 1e6:7.1f} us {one / many:5.2f}x")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-beads", type=int, default=16)
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--t-final", type=float, default=20.0)
    parser.add_argument("--sequential", type=int, default=16)
    parser.add_argument("--devices", action="store_true")
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--parts", action="store_true")
    args = parser.parse_args()
    if args.parts:
        parts_table(args.n_beads, args.batch)

    n, b = args.n_beads, args.batch
    r0 = jaxfil.straight(n, perturbation=0.05, seed=0)
    print(f"jax {jax.__version__}, devices {jax.devices()}, N = {n}, batch {b}")
    rows = [
        run_case(
            "deterministic s0 sweep (Rodas5P)",
            [jaxfil.ActiveFilament(n_beads=n, stresslet=s0) for s0 in np.linspace(0, 0.5, b)],
            r0,
            args.t_final,
            {"n_saves": 11},
            None,
            args.sequential,
            args.devices,
        ),
        run_case(
            "Brownian seeds (Euler-Maruyama)",
            jaxfil.ActiveFilament(n_beads=n, stresslet=0.3),
            r0,
            args.t_final,
            {"n_saves": 11, "temperature": 0.01},
            list(range(b)),
            args.sequential,
            args.devices,
        ),
    ]
    print(
        f"{'case':<36} {'vmapped':>9} {'sequential':>11} {'ratio':>7} {'max diff':>9} "
        f"{'steps':>11}" + (f" {'sharded':>9}" if args.devices else "")
    )
    for row in rows:
        steps = "{}-{}".format(*row["steps_min_max"])
        line = (
            f"{row['case']:<36} {row['vmapped_s']:>8.2f}s {row['sequential_s']:>10.2f}s "
            f"{row['throughput_ratio']:>6.1f}x {row['max_member_difference']:>9.1e} {steps:>11}"
        )
        if args.devices:
            line += f" {row['sharded_s']:>8.2f}s"
        print(line)
    print(
        f"sequential: {rows[0]['sequential_measured_runs']} of {b} runs timed, scaled to {b}; "
        "ratio = sequential / vmapped time (throughput gain); max diff: positions, member runs "
        "vs the batch."
    )
    if args.json:
        print(json.dumps(rows))


if __name__ == "__main__":
    main()
