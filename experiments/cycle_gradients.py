"""Derivatives of beat observables through the limit cycle, against central differences.

On the tethered N = 32 beat at A_s = 200 (paper parameters; the seed of
`experiments/bench_limit_cycle.py`, `experiments/output/limit_cycle_seeds/tethered32.npz`):

1. the orbit, by `jaxfil.limit_cycle` from the seed;
2. the observables of `jaxfil.cycle_observables` (period, mean dissipated power, thrust,
   tip amplitude, wave speed, first-harmonic angle amplitude at the tip) and their reverse-mode
   gradient (`jax.jacrev`) with respect to the per-bead stresslet profile (32 entries) and the
   bending rigidity, by the implicit function theorem at the orbit;
3. central differences of converged orbits along two directions of parameter space (a
   non-uniform stresslet profile change and a bending-rigidity change), each orbit
   re-converged (Newton-Picard) from the base orbit moved by the first-order prediction;
4. the cost: the gradient of one observable with respect to the 32-entry profile, started
   from the converged orbit, as a ratio to one forward solve over the period (same process,
   compiled beforehand).

Writes `experiments/output/cycle_gradients.json`.

    python experiments/cycle_gradients.py [--rtol 1e-9] [--tol 1e-6] [--step 3e-3]
"""

import argparse
import json
import pathlib
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxfil
from jaxfil._integrate import default_solver
from jaxfil._limit_cycle import _flow

OUT = pathlib.Path(__file__).resolve().parent / "output"
SEED = OUT / "limit_cycle_seeds" / "tethered32.npz"
N, ACTIVITY = 32, 200.0
NAMES = ("period", "power", "thrust", "amplitude", "wave_speed", "tip_angle_amplitude")


def observables(fil, cycle):
    obs = jaxfil.cycle_observables(fil, cycle)
    return jnp.stack(
        [
            obs.period,
            obs.power,
            obs.thrust,
            obs.amplitude,
            obs.wave_speed,
            jnp.abs(obs.harmonics[0, -1]),
        ]
    )


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rtol", type=float, default=1e-9)
    parser.add_argument("--tol", type=float, default=1e-6, help="Newton tolerance (length)")
    parser.add_argument("--step", type=float, default=3e-3, help="relative central-difference step")
    args = parser.parse_args()
    rtol, atol = args.rtol, args.rtol * 1e-2
    seed = np.load(SEED)
    base = jaxfil.ActiveFilament.from_activity_number(ACTIVITY, n_beads=N, boundary="tethered")
    s_ref = float(base.stresslet)
    k_ref = float(base.bending_rigidity)
    kw = dict(tol=args.tol, rtol=rtol, atol=atol)

    def model(s, kappa):
        return jaxfil.with_parameters(base, stresslet=s, bending_rigidity=kappa)

    t0 = time.perf_counter()
    cycle0 = jaxfil.limit_cycle(base, seed["positions"], float(seed["period"]), verbose=True, **kw)
    np.savez(
        OUT / "limit_cycle_seeds" / "tethered32_orbit.npz",
        positions=np.asarray(cycle0.positions),
        period=float(cycle0.period),
        rtol=rtol,
        tol=args.tol,
    )
    print(
        f"orbit: T = {float(cycle0.period):.10g}, residual {float(cycle0.residual):.2e}, "
        f"{int(cycle0.iterations)} passes, {time.perf_counter() - t0:.0f} s; "
        f"|mu| {np.round(np.abs(np.asarray(cycle0.multipliers[:8])), 5)}",
        flush=True,
    )
    x0, period0 = cycle0.positions, cycle0.period
    # from the converged orbit: the Newton-Picard route's first pass is one plain solve that
    # finds the residual within tol (no Krylov space, no multipliers, no first-return scan)
    quick = dict(kw, method="krylov", n_multipliers=0, period_window=None)

    profile = jnp.full(N, s_ref)

    def everything(s, kappa):
        fil = model(s, kappa)
        cycle = jaxfil.limit_cycle(fil, x0, period0, **quick)
        return observables(fil, cycle), cycle.positions, cycle.period

    value = everything(profile, jnp.asarray(k_ref))[0]
    print("observables:", dict(zip(NAMES, np.asarray(value).tolist(), strict=True)), flush=True)
    t0 = time.perf_counter()
    # reverse mode: one linearisation at the orbit (3N + 33 tangents), transposed for every
    # output (the 6 observables, the orbit point and the period)
    jac = jax.jacrev(everything, argnums=(0, 1))(profile, jnp.asarray(k_ref))
    (d_s, d_k), (dx_s, dx_k), (dt_s, dt_k) = jac
    t_jac = time.perf_counter() - t0
    print(f"jacobian (6 observables, orbit, period x 33 parameters): {t_jac:.0f} s", flush=True)

    # central differences of converged orbits along two directions
    n = jnp.arange(N) / (N - 1)
    directions = {
        "stresslet profile 1 + cos(pi n/(N-1))": (s_ref * (1.0 + jnp.cos(jnp.pi * n)), 0.0),
        "bending rigidity": (jnp.zeros(N), k_ref),
    }
    rows = []
    for label, (ds, dk) in directions.items():
        predicted = np.asarray(d_s @ ds + d_k * dk)
        dx = jnp.einsum("nip,p->ni", dx_s, ds) + dx_k * dk
        dt = dt_s @ ds + dt_k * dk
        h = args.step

        def converged(sign, ds=ds, dk=dk, h=h, dx=dx, dt=dt):
            # from the base orbit moved by the first-order prediction: a residual of O(h^2)
            fil = model(profile + sign * h * ds, k_ref + sign * h * dk)
            cycle = jaxfil.limit_cycle(
                fil, x0 + sign * h * dx, period0 + sign * h * dt, **dict(quick, verbose=True)
            )
            return np.asarray(observables(fil, cycle)), cycle

        t0 = time.perf_counter()
        (plus, c_plus), (minus, c_minus) = converged(1.0), converged(-1.0)
        fd = (plus - minus) / (2 * h)
        err = np.abs(fd - predicted) / np.maximum(np.abs(fd), 1e-300)
        print(f"{label}: central differences (h = {h:g}) in {time.perf_counter() - t0:.0f} s")
        for name, a, b, e in zip(NAMES, predicted, fd, err, strict=True):
            print(f"  d{name:20s} IFT (reverse) {a: .8e}  central {b: .8e}  relative {e:.1e}")
        rows.append(
            dict(
                direction=label,
                step=h,
                ift_reverse=predicted.tolist(),
                central=fd.tolist(),
                relative_error=err.tolist(),
                residuals=[float(c_plus.residual), float(c_minus.residual)],
            )
        )

    # the cost of one profile gradient from the converged orbit, against one forward solve
    solver = default_solver()
    forward = jax.jit(_flow, static_argnums=(3, 4, 5, 6))
    flow_args = (base, x0, period0, rtol, atol, 1_000_000, solver)
    jax.block_until_ready(forward(*flow_args))
    t0 = time.perf_counter()
    jax.block_until_ready(forward(*flow_args))
    t_solve = time.perf_counter() - t0

    def thrust_per_power(s):
        o = everything(s, jnp.asarray(k_ref))[0]
        return o[2] / o[1]

    grad_fn = jax.value_and_grad(thrust_per_power)
    value_fn = thrust_per_power
    jax.block_until_ready(grad_fn(profile))  # compile
    jax.block_until_ready(value_fn(profile))
    t0 = time.perf_counter()
    jax.block_until_ready(value_fn(profile))
    t_value = time.perf_counter() - t0
    t0 = time.perf_counter()
    jax.block_until_ready(grad_fn(profile))
    t_grad = time.perf_counter() - t0
    print(
        f"forward solve over the period {t_solve:.1f} s; thrust/power from the converged orbit "
        f"{t_value:.1f} s = {t_value / t_solve:.2f} solves; with its 32-entry profile gradient "
        f"{t_grad:.1f} s = {t_grad / t_solve:.2f} solves (the gradient alone "
        f"{(t_grad - t_value) / t_solve:.2f})"
    )
    result = dict(
        n_beads=N,
        activity_number=ACTIVITY,
        rtol=rtol,
        tol=args.tol,
        period=float(period0),
        observables=dict(zip(NAMES, np.asarray(value).tolist(), strict=True)),
        multipliers_abs=np.abs(np.asarray(cycle0.multipliers[:8])).tolist(),
        checks=rows,
        forward_solve_s=t_solve,
        value_s=t_value,
        value_and_gradient_s=t_grad,
        gradient_in_solves=(t_grad - t_value) / t_solve,
        value_and_gradient_in_solves=t_grad / t_solve,
    )
    OUT.mkdir(exist_ok=True)
    (OUT / "cycle_gradients.json").write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
