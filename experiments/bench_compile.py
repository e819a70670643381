"""Compile cost of a solve and of its gradient: tracing (Python), lowering, XLA compilation, run.

Every new process pays the first three once per shape and model options (each `jaxfil run`,
notebook kernel, test). Usage:

    python experiments/bench_compile.py [--n-beads 12] [--boundary tethered] [--json]

Prints one line per program (forward solve, reverse-mode gradient w.r.t. s0; with
`--rosenbrock` also a `Rodas5P` solve and a `VariationalRodas5P` solve with all 3N tangents,
the two solves of a limit cycle's Newton passes): trace, lower, XLA compile and run times (the
run: best of 3, compiled). To compare two versions of jaxfil, run
it once with each (e.g. `PYTHONPATH=path/to/other/checkout`); the numbers are absolute seconds,
so run both on the same idle host, one after the other.
"""

import argparse
import json
import time

import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402

import jaxfil  # noqa: E402
from jaxfil._limit_cycle import _flow, _flow_tangents  # noqa: E402

# compile times are measured: compile afresh, nothing loaded from the persistent cache
jax.config.update("jax_enable_compilation_cache", False)


def measure(fn, arg):
    t0 = time.perf_counter()
    traced = jax.jit(fn).trace(arg)
    t1 = time.perf_counter()
    lowered = traced.lower()
    t2 = time.perf_counter()
    compiled = lowered.compile()
    t3 = time.perf_counter()
    runs = []
    for _ in range(3):
        a = time.perf_counter()
        jax.block_until_ready(compiled(arg))
        runs.append(time.perf_counter() - a)
    return {
        "trace_s": t1 - t0,
        "lower_s": t2 - t1,
        "xla_compile_s": t3 - t2,
        "run_s": min(runs),
        "hlo_chars": len(lowered.as_text()),
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-beads", type=int, default=12)
    parser.add_argument("--boundary", default="tethered", choices=("free", "tethered", "clamped"))
    parser.add_argument("--t-final", type=float, default=3000.0)
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--rosenbrock", action="store_true", help="also the Rosenbrock solves")
    args = parser.parse_args()
    n = args.n_beads
    fil = jaxfil.ActiveFilament(n_beads=n, stresslet=0.3, boundary=args.boundary)
    r0 = jaxfil.straight(n, 4.0, perturbation=0.3, seed=0)

    def forward(s0):
        f = jaxfil.with_parameters(fil, stresslet=s0)
        return jaxfil.simulate(f, r0, args.t_final, n_saves=5).positions

    def loss(s0):
        return jnp.sum(forward(s0) ** 2)

    def rodas5p(x):
        return _flow(fil, x, args.t_final, 1e-8, 1e-10, 100_000, jaxfil.Rodas5P(), (1.0,))

    def variational(x):
        return _flow_tangents(fil, x, args.t_final, 1e-8, 1e-10, 100_000, (0.5, 1.0))

    programs = [("forward", forward, jnp.asarray(0.3)), ("gradient", jax.grad(loss), 0.3)]
    if args.rosenbrock:
        programs += [("rodas5p", rodas5p, r0), ("variational", variational, r0)]
    report = {"jaxfil": jaxfil.__file__, "n_beads": n, "boundary": args.boundary}
    for name, fn, arg in programs:
        m = measure(fn, jnp.asarray(arg))
        report[name] = m
        print(
            f"{name:9s} trace {m['trace_s']:6.2f} s  lower {m['lower_s']:5.2f} s  "
            f"XLA {m['xla_compile_s']:6.2f} s  run {m['run_s'] * 1e3:8.1f} ms  "
            f"HLO {m['hlo_chars'] / 1e6:.2f} M chars"
        )
    if args.json:
        print(json.dumps(report))


if __name__ == "__main__":
    main()
