"""Cost of one Euler-Maruyama step of a Brownian filament, and what the Brownian path costs.

For a passive free filament at each N: `jaxfil.simulate(..., temperature=1.0)` (the per-step
Wiener increments of `jaxfil._integrate._StepBrownianPath`) against the same diffrax solve with a
`diffrax.VirtualBrownianTree` (the former default, still used for `BacksolveAdjoint`), both
compiled beforehand, in one process; and the parts of a step timed inside a compiled loop (the
drift, the mobility matrix, its Cholesky factor). Usage:

    python experiments/bench_brownian.py [--n-beads 8 32 128] [--steps 5000]
"""

import argparse
import time

import jax

jax.config.update("jax_enable_x64", True)
import diffrax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

import jaxfil  # noqa: E402
from jaxfil._integrate import _FilamentDrift  # noqa: E402


def best_of(fn, arg, repeats=3):
    jax.block_until_ready(fn(arg))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(arg))
        times.append(time.perf_counter() - t0)
    return min(times)


def tree_solve(fil, r0, t_final, dt, temperature):
    """The same Euler-Maruyama solve on a VirtualBrownianTree."""
    n3 = r0.size
    drift = _FilamentDrift(fil, jnp.asarray(temperature))
    amplitude = jnp.sqrt(2.0 * temperature)

    def solve(key):
        path = diffrax.VirtualBrownianTree(
            0.0, t_final, tol=dt / 2, shape=jax.ShapeDtypeStruct((n3,), r0.dtype), key=key
        )
        terms = diffrax.MultiTerm(
            diffrax.ODETerm(lambda t, y, a: drift(y)),
            diffrax.ControlTerm(
                lambda t, y, a: (amplitude * fil.noise_factor(y)).reshape(*r0.shape, n3), path
            ),
        )
        return diffrax.diffeqsolve(
            terms,
            diffrax.Euler(),
            0.0,
            t_final,
            dt,
            r0,
            saveat=diffrax.SaveAt(t1=True),
            max_steps=int(round(t_final / dt)) + 1,
        ).ys

    return jax.jit(solve)


def in_loop(fn, r, m=200):
    """Seconds per call of `fn(r)` inside a compiled loop of `m` calls."""

    def loop(r):
        def body(i, acc):
            return acc + 1e-30 * jnp.sum(fn(r + 1e-12 * acc[0, 0]))

        return jax.lax.fori_loop(0, m, body, jnp.zeros_like(r))

    return best_of(jax.jit(loop), r) / m


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-beads", type=int, nargs="+", default=[8, 32, 128])
    parser.add_argument("--steps", type=int, default=5000)
    args = parser.parse_args()
    temperature, dt = 1.0, 0.02
    print(f"{'N':>4s} {'step path':>11s} {'tree path':>11s} {'ratio':>6s}   parts of a step")
    for n in args.n_beads:
        steps = args.steps if n <= 32 else max(args.steps // 10, 100)
        t_final = steps * dt
        fil = jaxfil.ActiveFilament(n_beads=n, stresslet=0.0)
        r0 = jaxfil.straight(n, perturbation=0.3, seed=0)

        def step_solve(key, fil=fil, r0=r0, t_final=t_final):
            return jaxfil.simulate(
                fil, r0, t_final, temperature=temperature, key=key, dt=dt, n_saves=2
            ).positions

        ours = best_of(jax.jit(step_solve), jax.random.key(0)) / steps
        tree = best_of(tree_solve(fil, r0, t_final, dt, temperature), jax.random.key(0)) / steps
        drift = in_loop(lambda r, fil=fil: fil._constrained_velocity(r), r0)
        mob = in_loop(lambda r, fil=fil: fil._mobility_impl(r), r0)
        chol = in_loop(lambda r, fil=fil: jnp.linalg.cholesky(fil._mobility_impl(r)), r0)
        print(
            f"{n:4d} {ours * 1e6:8.1f} us {tree * 1e6:8.1f} us {tree / ours:5.2f}x   "
            f"drift {drift * 1e6:.1f} us, mobility {mob * 1e6:.1f} us, "
            f"mobility + Cholesky {chol * 1e6:.1f} us"
        )


if __name__ == "__main__":
    main()
