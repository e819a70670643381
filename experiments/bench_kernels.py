"""Pair-kernel throughput: jaxfil's one-pair-vmapped kernels against a dense einsum baseline.

Times `velocity_from_forces + velocity_from_stresslets` (the right-hand side of the minimal
model) at several N, in float64 on the CPU, against the obvious dense formulation that builds
`(N, N, 3, 3)` mobility blocks and contracts them with `einsum`, run in the same process on the
same cores. Also times the full `ActiveFilament.velocity` (potentials, tangents, stresslets) to
report its overhead over the bare kernels. Prints a table; `--json` adds one JSON line.

    python experiments/bench_kernels.py [--sizes 32 128 512 2048] [--repeats 20] [--json]
"""

import argparse
import json
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxfil

A, ETA = 1.0, 1.0 / 6.0


def dense_baseline(r, F, s):
    """The dense formulation: (N, N, 3, 3) RPY blocks and (N, N, 3) stresslet terms, einsum."""
    n = r.shape[0]
    x = r[:, None, :] - r[None, :, :]
    r2 = jnp.sum(x * x, axis=-1) + jnp.eye(n)
    d = jnp.sqrt(r2)
    xh = x / d[..., None]
    off = 1.0 - jnp.eye(n)
    c = 1.0 / (8 * jnp.pi * ETA)
    a_coef = c * (1 / d + 2 * A**2 / (3 * d**3)) * off
    b_coef = c * (1 / d - 2 * A**2 / d**3) * off
    eye = jnp.eye(3)[None, None]
    mu = a_coef[..., None, None] * eye + b_coef[..., None, None] * (
        xh[..., :, None] * xh[..., None, :]
    )
    v = F / (6 * jnp.pi * ETA * A) + jnp.einsum("nmij,mj->ni", mu, F)
    sx = jnp.einsum("mij,nmj->nmi", s, xh)
    xsx = jnp.sum(xh * sx, axis=-1)
    radial = 3 * (1 - 8 * A**2 / (3 * r2)) * xsx / r2 * off
    trans = (16 * A**2 / 5) / r2**2 * off
    v2 = (7 * A**3 / 6) * (
        jnp.sum(radial[..., None] * xh, axis=1) + jnp.sum(trans[..., None] * sx, axis=1)
    )
    return v + v2


def jaxfil_kernels(r, F, s):
    return jaxfil.velocity_from_forces(r, F, A, ETA) + jaxfil.velocity_from_stresslets(r, s, A)


def best_time(fn, *args, repeats):
    jax.block_until_ready(fn(*args))  # compile
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[32, 128, 512, 2048])
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()

    rows = []
    print(f"jax {jax.__version__}, devices {jax.devices()}, float64")
    print(
        f"{'N':>6} {'dense einsum':>14} {'jaxfil kernels':>15} {'ratio':>7} "
        f"{'fil.velocity':>13} {'overhead':>9} {'pairs/s':>10}"
    )
    for n in args.sizes:
        rng = np.random.default_rng(n)
        fil = jaxfil.ActiveFilament(n_beads=n, stresslet=0.3)
        r = jaxfil.straight(n, perturbation=0.5, seed=n)
        F = jnp.asarray(rng.standard_normal((n, 3)))
        s = fil.stresslets(r)
        ref = jax.jit(dense_baseline)
        ours = jax.jit(jaxfil_kernels)
        np.testing.assert_allclose(ours(r, F, s), ref(r, F, s), rtol=1e-10, atol=1e-14)
        repeats = max(3, args.repeats if n <= 512 else args.repeats // 4)
        t_ref = best_time(ref, r, F, s, repeats=repeats)
        t_ours = best_time(ours, r, F, s, repeats=repeats)
        vel = jax.jit(lambda rr, fil=fil: fil.velocity_unchecked(rr))
        t_fil = best_time(vel, r, repeats=repeats)
        row = {
            "N": n,
            "dense_s": t_ref,
            "jaxfil_s": t_ours,
            "speedup_vs_dense": t_ref / t_ours,
            "fil_velocity_s": t_fil,
            "overhead": t_fil / t_ours - 1.0,
            "pair_evaluations_per_s": n * (n - 1) / t_ours,
        }
        rows.append(row)
        print(
            f"{n:>6} {t_ref * 1e6:>12.0f}us {t_ours * 1e6:>13.0f}us {t_ref / t_ours:>6.2f}x "
            f"{t_fil * 1e6:>11.0f}us {100 * row['overhead']:>8.0f}% "
            f"{row['pair_evaluations_per_s']:>10.3g}"
        )
    if args.json:
        print(json.dumps(rows))


if __name__ == "__main__":
    main()
