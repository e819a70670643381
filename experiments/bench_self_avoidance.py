"""Self-avoidance (WCA) cost: the former dense autodiff form against the blocked closed form.

Times, at several N, for a random compact chain (beads in contact, so WCA is active):

- `dense grad`: the former implementation, `-jax.grad` of the energy built on `(N, N, 3)`
  separations with a vmapped pair energy (kept here as the reference);
- `new forces`: `jaxfil.self_avoidance_forces` (closed form, blocks of 256 rows above 256 beads);
- `vel. now`: the full `ActiveFilament.velocity_unchecked` (bonds, bending, WCA, RPY and
  stresslet kernels), which now uses the new forces; `vel. before` the same velocity with the
  dense WCA gradient; `hydro` the bare two kernels.

Also prints the largest difference between the two force evaluations (relative to the largest
force). Timings are the minimum over `--repeats` jitted calls.

    python experiments/bench_self_avoidance.py [--sizes 128 512 2048] [--repeats 10]
"""

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxfil
from jaxfil._potentials import wca_pair_energy


def dense_energy(positions, strength, sigma):
    """The former `self_avoidance_energy`: all pairs at once, `(N, N, 3)` separations."""
    n = positions.shape[0]
    i = jnp.arange(n)
    pairs = (i[None, :] - i[:, None]) >= 2
    d = positions[:, None, :] - positions[None, :, :]
    u = jax.vmap(jax.vmap(lambda x: wca_pair_energy(x, strength, sigma)))(
        jnp.where(pairs[..., None], d, 2.0 * sigma)
    )
    return jnp.sum(jnp.where(pairs, u, 0.0))


def compact_chain(n, seed=0):
    """A random walk of bond 4 folded into a box, so that many non-bonded beads touch."""
    rng = np.random.default_rng(seed)
    steps = rng.standard_normal((n, 3))
    steps = 4.0 * steps / np.linalg.norm(steps, axis=1, keepdims=True)
    r = np.cumsum(steps, axis=0)
    box = 4.0 * n ** (1 / 3)
    return jnp.asarray(np.mod(r, box) + 0.05 * rng.standard_normal((n, 3)))


def best(fn, arg, repeats):
    jax.block_until_ready(fn(arg))
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(fn(arg))
        times.append(time.perf_counter() - t)
    return min(times)


def bench_one(n, repeats, eps=1.0, sigma=2.0):
    """Print one row of the table for N = n."""
    r = compact_chain(n)
    old = jax.jit(jax.grad(lambda q: -dense_energy(q, eps, sigma)))
    new = jax.jit(lambda q: jaxfil.self_avoidance_forces(q, eps, sigma))
    fil = jaxfil.ActiveFilament(n_beads=n, stresslet=0.3)
    vel = jax.jit(lambda q: fil.velocity_unchecked(q))

    def vel_dense(q):  # the velocity as it was, with the dense WCA gradient
        forces = fil._local_forces(q) - jax.grad(dense_energy)(q, eps, sigma)
        return fil._mobility_times(q, forces) + fil._active_velocity(q)

    vel_old = jax.jit(vel_dense)
    s = fil.stresslets(r)
    f = fil.forces(r)
    hydro = jax.jit(
        lambda q: (
            jaxfil.velocity_from_forces(q, f, 1.0, 1 / 6)
            + jaxfil.velocity_from_stresslets(q, s, 1.0)
        )
    )
    f_old, f_new = old(r), new(r)
    err = float(jnp.max(jnp.abs(f_old - f_new)) / jnp.max(jnp.abs(f_old)))
    t_old, t_new = best(old, r, repeats), best(new, r, repeats)
    t_vel, t_hyd = best(vel, r, repeats), best(hydro, r, repeats)
    t_vel_old = best(vel_old, r, repeats)
    print(
        f"{n:>6} {1e3 * t_old:>9.2f} ms {1e3 * t_new:>9.2f} ms {t_old / t_new:>8.1f}x "
        f"{1e3 * t_vel_old:>9.2f} ms {1e3 * t_vel:>7.2f} ms {1e3 * t_hyd:>6.2f} ms "
        f"{err:>13.2e}"
    )


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[128, 512, 2048])
    parser.add_argument("--repeats", type=int, default=10)
    args = parser.parse_args()
    print(
        f"{'N':>6} {'dense grad':>12} {'new forces':>12} {'speed-up':>9} {'vel. before':>12} "
        f"{'vel. now':>10} {'hydro':>9} {'max |dF|/|F|':>13}"
    )
    for n in args.sizes:
        bench_one(n, args.repeats)


if __name__ == "__main__":
    main()
