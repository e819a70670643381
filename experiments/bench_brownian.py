"""Cost of one Euler-Maruyama step of a Brownian filament, what the Brownian path costs, and
the Cholesky factor against a Lanczos square root for the correlated noise.

For a passive free filament at each N: `jaxfil.simulate(..., temperature=1.0)` (the per-step
Wiener increments of `jaxfil._integrate._StepBrownianPath`) against the same diffrax solve with a
`diffrax.VirtualBrownianTree` (the former default, still used for `BacksolveAdjoint`), both
compiled beforehand, in one process; and the parts of a step timed inside a compiled loop (the
drift, the mobility matrix, its Cholesky factor).

The noise of a step is `B xi` with `B B^T = M` (M the 3N x 3N RPY mobility). The Cholesky factor
costs O(N^3); a Krylov route gets `M^(1/2) xi` from m Lanczos steps on M (Chow & Saad 2014, as
in Ando et al. 2012 for Brownian dynamics): m products with M, O(m N^2). `--lanczos` times both
(mobility, factor or square root, and the product with xi, in a compiled loop) and prints the
Lanczos error against the exact symmetric square root (eigendecomposition), and a whole
`simulate` step with `noise="cholesky"` and `noise="lanczos"` (the first `--iterations`). Usage:

    python experiments/bench_brownian.py [--n-beads 8 32 128] [--steps 5000]
        [--lanczos 32 64 128 256] [--iterations 16 24] [--ito 10 32 64]

If PyStokes 2.3.2 is importable, each N also times its correlated-noise helper
`Rbm.noiseTT(v, r)` (one OpenMP thread; a Cholesky factor of its RPY mobility per call) in the
same process, the baseline of a step's cost.

`--ito`: the Ito drift of a tethered filament with hydrodynamic interactions, the closed form
of `ActiveFilament.ito_drift` (only the pin's term of the constrained mobility has a
divergence) against forward-mode differentiation of `P mu P^T` (the former route), per call in
a compiled loop, with their largest difference, and a whole tethered step.
"""

import argparse

import jax

jax.config.update("jax_enable_x64", True)
import diffrax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from _pystokes_pipeline import load_pystokes, to_flat  # noqa: E402
from _timing import best_of, host_per_call, per_call  # noqa: E402

import jaxfil  # noqa: E402
from jaxfil._integrate import _FilamentDrift  # noqa: E402
from jaxfil._model import _lanczos_sqrt  # noqa: E402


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


def lanczos_table(sizes, iterations):
    print(f"\n{'N':>4s} {'mobility':>10s} {'Cholesky':>10s}", end="")
    for m in iterations:
        print(f" {'Lanczos ' + str(m):>12s} {'error':>8s} {'ratio':>6s}", end="")
    print("   (times: mobility + factor + product with xi, per step)")
    for n in sizes:
        fil = jaxfil.ActiveFilament(n_beads=n, stresslet=0.0)
        r0 = jaxfil.straight(n, perturbation=0.3, seed=0)
        xi = jax.random.normal(jax.random.key(1), (3 * n,))
        loops = 200 if n <= 64 else 50
        mob = per_call(lambda r, fil=fil: fil._mobility_impl(r), r0, loops)
        chol = per_call(
            lambda r, fil=fil, xi=xi: jnp.linalg.cholesky(fil._mobility_impl(r)) @ xi, r0, loops
        )
        lam, q = np.linalg.eigh(np.asarray(fil.mobility(r0)))
        exact = q @ (np.sqrt(lam) * (q.T @ np.asarray(xi)))
        print(f"{n:4d} {mob * 1e6:7.0f} us {chol * 1e6:7.0f} us", end="")
        for m in iterations:
            t = per_call(
                lambda r, fil=fil, xi=xi, m=m: _lanczos_sqrt(fil._mobility_impl(r), xi, m),
                r0,
                loops,
            )
            approx = np.asarray(_lanczos_sqrt(fil.mobility(r0), xi, m))
            err = np.linalg.norm(approx - exact) / np.linalg.norm(exact)
            print(f" {t * 1e6:9.0f} us {err:8.1e} {chol / t:5.2f}x", end="")
        print(f"   (condition number of M {lam.max() / lam.min():.1f})")
        # end to end: a Brownian step of `simulate` with each noise route
        steps, dt = (500 if n <= 64 else 100), 0.02
        step = {}
        for noise in ("cholesky", "lanczos"):

            def run(key, fil=fil, r0=r0, noise=noise, steps=steps, dt=dt):
                return jaxfil.simulate(
                    fil,
                    r0,
                    steps * dt,
                    temperature=1.0,
                    key=key,
                    dt=dt,
                    n_saves=2,
                    noise=noise,
                    lanczos_iterations=iterations[0],
                ).positions

            step[noise] = best_of(jax.jit(run), jax.random.key(0)) / steps
        print(
            f"     simulate, a step: Cholesky {step['cholesky'] * 1e6:.0f} us, Lanczos "
            f"({iterations[0]} iterations) {step['lanczos'] * 1e6:.0f} us, "
            f"{step['cholesky'] / step['lanczos']:.2f}x"
        )


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-beads", type=int, nargs="*", default=[8, 32, 128])
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--lanczos", type=int, nargs="*", default=[])
    parser.add_argument("--iterations", type=int, nargs="+", default=[16, 24])
    parser.add_argument("--ito", type=int, nargs="*", default=[])
    args = parser.parse_args()
    temperature, dt = 1.0, 0.02
    pystokes = load_pystokes(1)  # before anything loads OpenMP
    if args.n_beads:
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
        drift = per_call(lambda r, fil=fil: fil._constrained_velocity(r), r0)
        mob = per_call(lambda r, fil=fil: fil._mobility_impl(r), r0)
        chol = per_call(lambda r, fil=fil: jnp.linalg.cholesky(fil._mobility_impl(r)), r0)
        print(
            f"{n:4d} {ours * 1e6:8.1f} us {tree * 1e6:8.1f} us {tree / ours:5.2f}x   "
            f"drift {drift * 1e6:.1f} us, mobility {mob * 1e6:.1f} us, "
            f"mobility + Cholesky {chol * 1e6:.1f} us"
        )
        if pystokes is not None:
            rbm = pystokes.unbounded.Rbm(radius=1.0, particles=n, viscosity=1.0 / 6.0)
            flat, v = to_flat(r0), np.zeros(3 * n)
            calls = 2000 if n <= 32 else 50

            def noise_call(rbm=rbm, v=v, flat=flat):
                rbm.noiseTT(v, flat)

            noise = float(np.median(host_per_call(noise_call, 5, calls)))
            print(
                f"     PyStokes noiseTT (one thread, same process) {noise * 1e6:.1f} us a call: "
                f"a jaxfil step is {ours / noise:.2f} of it"
            )
    if args.lanczos:
        lanczos_table(args.lanczos, args.iterations)
    if args.ito:
        ito_table(args.ito, args.steps)


def ito_table(sizes, steps):
    """Closed-form Ito drift of a tethered filament against forward mode, and a step."""
    temperature, dt = 1.0, 0.02
    print(
        f"{'N':>4s} {'closed form':>12s} {'forward mode':>13s} {'ratio':>7s} {'max diff':>9s}"
        f" {'tethered step':>14s}"
    )
    for n in sizes:
        fil = jaxfil.ActiveFilament(n_beads=n, stresslet=0.0, boundary="tethered")
        r0 = jaxfil.straight(n, perturbation=0.3, seed=0)

        def forward(r, fil=fil):
            def constrained(flat):
                mu = fil._mobility_impl(flat.reshape(-1, 3))
                p = fil._constraint_projection(mu)
                return p @ mu @ p.T

            jac = jax.jacfwd(constrained)(r.reshape(-1))
            return temperature * jnp.einsum("ijj->i", jac).reshape(-1, 3)

        closed = per_call(lambda r, fil=fil: fil._ito_drift_impl(r, temperature), r0)
        fwd = per_call(forward, r0, loops=20 if n > 32 else 200)
        diff = float(jnp.max(jnp.abs(fil.ito_drift(r0, temperature) - jax.jit(forward)(r0))))
        s = max(steps // (10 if n > 32 else 1), 100)

        def step_solve(key, fil=fil, r0=r0, s=s):
            return jaxfil.simulate(
                fil, r0, s * dt, temperature=temperature, key=key, dt=dt, n_saves=2
            ).positions

        step = best_of(jax.jit(step_solve), jax.random.key(0)) / s
        print(
            f"{n:4d} {closed * 1e6:9.1f} us {fwd * 1e6:10.1f} us {fwd / closed:6.1f}x "
            f"{diff:9.1e} {step * 1e6:11.1f} us"
        )


if __name__ == "__main__":
    main()
