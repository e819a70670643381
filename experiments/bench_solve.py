"""End-to-end solve time: a PyStokes + SciPy filament integration against `jaxfil.simulate`.

Integrates the paper's active filament (free ends, N = 32 beads, s0 = 0.3, a = 1, b0 = 4, k = 1,
kbar = 0.4, eta = 1/6, WCA eps = 1, sigma = 2a) from the same slightly perturbed straight shape
to `t_final` in two ways, at rtol = atol = 1e-8:

(a) the way a PyStokes user integrates it: PyStokes 2.3.2's `unbounded.Rbm` kernels
    (`mobilityTT`, `propulsionT2s`, flat `[x1..xN, y1..yN, z1..zN]` layouts), forces of the
    potentials, tangents and stresslets written in plain NumPy, and
    `scipy.integrate.solve_ivp(method="BDF")` (finite-difference Jacobian);
(b) `jaxfil.simulate` with its default solver (one compiled diffrax solve: `jaxfil.Rodas5P`
    since 2026-12-21, `Kvaerno5` before; both use the exact structured Jacobian
    `ActiveFilament.velocity_jacobian`);
    compile time (first call minus second) is reported apart from the run time (best of a
    few repeated calls).

Before timing, the NumPy/PyStokes right-hand side is checked against `fil.velocity` at three
configurations (to 1e-10 relative; it raises otherwise). PyStokes 2.3.2's `propulsionT2s`
has the opposite sign to jaxfil's stresslet velocity and takes `V^(2s) = a s`, so the user's
right-hand side passes `S = -a s`. Also times one right-hand side and one Jacobian of each,
reports the difference between the two final states, and the spread of repeated timings.
(c) measures the solver's own cost: the same compiled `Kvaerno5` solve (controller, tolerances,
saves) of the linearisation of the model at its straight stationary state, `dR/dt = J R`,
whose right-hand side is one matrix-vector product; its time per step times jaxfil's steps
bounds the ratio that any faster model evaluation could reach.
Without PyStokes only the jaxfil part runs. Single process, CPU, float64.

PyStokes' kernels are OpenMP `prange` loops. In a process that also runs XLA, OpenMP's threads
and XLA's thread pool compete for the cores (on 2 cores this made one PyStokes right-hand side
~200x slower, with timings spread over 100x), and at N = 32 one OpenMP thread is also the fastest
choice in a process of its own; so OMP_NUM_THREADS defaults to 1 here (`--omp-threads`).

    python experiments/bench_solve.py [--n-beads 32] [--t-final 2.5e5] [--repeats 3] [--json]
"""

import argparse
import json
import os
import time

import diffrax
import equinox as eqx
import jax
import numpy as np
from _pystokes_pipeline import (
    PyStokesFilament,
    check_rhs,
    from_flat,
    load_pystokes as _load_pystokes,
    to_flat,
)
from _timing import host_per_call as per_call, timings
from scipy.integrate import solve_ivp

import jaxfil
from jaxfil._integrate import _solve_ode

# compile times are measured: compile afresh, nothing loaded from the persistent cache
jax.config.update("jax_enable_compilation_cache", False)

pystokes = None  # imported in `load_pystokes`, after OMP_NUM_THREADS is set

# the paper's parameters (jaxfil's defaults, which the PyStokes pipeline reads from the model)
A, B0, KBAR, ETA = 1.0, 4.0, 0.4, 1.0 / 6.0
S0 = 0.3
RTOL = ATOL = 1e-8
CHECK_RTOL = 1e-10


# ----------------------------------------------------------------------------------------------
# (a) The PyStokes user's right-hand side: NumPy forces, tangents, stresslets; PyStokes kernels.


class _Linear(eqx.Module):
    """dR/dt = A R (flattened): a model whose right-hand side and Jacobian cost ~nothing."""

    matrix: jax.Array

    def vector_field(self, t, y, args):
        return (self.matrix @ y.reshape(-1)).reshape(y.shape)


def load_pystokes(omp_threads):
    """Import PyStokes (None if it is missing), with OpenMP limited to `omp_threads` threads."""
    global pystokes
    pystokes = _load_pystokes(omp_threads)
    return pystokes


def make_pystokes_rhs(n, s0=S0):
    """The PyStokes user's right-hand side of the free filament at the paper's parameters
    (`_pystokes_pipeline.PyStokesFilament`, flat layout) and a one-element list counting its
    calls."""
    pipeline = PyStokesFilament(jaxfil.ActiveFilament(n_beads=n, stresslet=s0))
    calls = [0]

    def rhs(t, y):
        calls[0] += 1
        return pipeline.rhs(t, y)

    return rhs, calls


# ----------------------------------------------------------------------------------------------
# Timing helpers.


def spread(t):
    """(max - min) / min of repeated timings."""
    return float((t.max() - t.min()) / t.min())


def check_configurations(n):
    rng = np.random.default_rng(1)
    # a gentle arc (less than a full turn at any N: no overlaps, which plain RPY does not treat)
    bent = np.asarray(jaxfil.arc(n, B0, radius=60.0 * max(1.0, n / 32)))
    bent = bent + 0.05 * rng.standard_normal((n, 3))
    # a sharp planar zigzag (30 degree bond angles): beads i, i+2 are 2.07 apart, inside the
    # WCA range 2^(1/6) sigma = 2.245, so self-avoidance and large bending forces are exercised
    half = np.deg2rad(15.0)
    zig = np.zeros((n, 3))
    zig[:, 0] = B0 * np.sin(half) * np.arange(n)
    zig[1::2, 1] = B0 * np.cos(half)
    zig += 0.02 * rng.standard_normal((n, 3))
    return {"bent arc + noise": bent, "zigzag (WCA on)": zig}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-beads", type=int, default=32)
    parser.add_argument("--t-final", type=float, default=2.5e5)
    parser.add_argument("--n-saves", type=int, default=101)
    parser.add_argument("--repeats", type=int, default=3, help="jaxfil solve repeats")
    parser.add_argument("--scipy-repeats", type=int, default=2, help="PyStokes/SciPy repeats")
    parser.add_argument(
        "--omp-threads",
        type=int,
        default=int(os.environ.get("OMP_NUM_THREADS", 1)),
        help="OpenMP threads of the PyStokes kernels (default: $OMP_NUM_THREADS, else 1)",
    )
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    n, t_final = args.n_beads, args.t_final
    load_pystokes(args.omp_threads)

    fil = jaxfil.ActiveFilament(n_beads=n, stresslet=S0)
    r0 = jaxfil.straight(n, B0, perturbation=1e-2, seed=0)
    r0_np = np.asarray(r0)
    ts = np.linspace(0.0, t_final, args.n_saves)
    out = {
        "N": n,
        "t_final": t_final,
        "rtol": RTOL,
        "atol": ATOL,
        "jax": jax.__version__,
        "cpu_count": os.cpu_count(),
        "pystokes": getattr(pystokes, "__version__", None) if pystokes else None,
        "omp_threads": args.omp_threads,
    }
    print(
        f"N = {n}, s0 = {S0}, t_final = {t_final:g}, rtol = atol = {RTOL:g}; jax "
        f"{jax.__version__} on {jax.devices()[0].platform}, {os.cpu_count()} cores, float64; "
        f"PyStokes {out['pystokes']}, OMP_NUM_THREADS={args.omp_threads}"
    )

    vel = jax.jit(lambda r: fil.velocity_unchecked(r))
    jac = jax.jit(jax.jacfwd(lambda r: fil.velocity_unchecked(r)))

    # ---- checks of the PyStokes user's right-hand side
    if pystokes is None:
        print("pystokes is not importable: only the jaxfil part runs.")
        rhs = None
    else:
        rhs, calls = make_pystokes_rhs(n)
        configs = {"r0 (straight + 1e-2)": r0_np, **check_configurations(n)}
        out["rhs_check_relerr"] = check_rhs(rhs, fil, configs, CHECK_RTOL)
        for name, err in out["rhs_check_relerr"].items():
            print(f"RHS check at {name:22s}: max |v_pystokes - v_jaxfil| / max |v| = {err:.2e}")

    # ---- one right-hand side and one Jacobian
    y0 = to_flat(r0_np)
    jax.block_until_ready(vel(r0))
    jax.block_until_ready(jac(r0))
    t_vel = per_call(lambda: jax.block_until_ready(vel(r0)), 7, 200)
    t_jac = per_call(lambda: jax.block_until_ready(jac(r0)), 7, 20)
    out["jaxfil_rhs_us"] = float(np.median(t_vel) * 1e6)
    out["jaxfil_rhs_spread"] = spread(t_vel)
    out["jaxfil_jac_us"] = float(np.median(t_jac) * 1e6)
    out["jaxfil_jac_spread"] = spread(t_jac)
    if rhs is not None:
        t_rhs = per_call(lambda: rhs(0.0, y0), 7, 200)
        f0 = rhs(0.0, y0)

        def fd_jacobian():  # what BDF does without a Jacobian: 3N extra right-hand sides
            h = 1e-7 * np.maximum(1.0, np.abs(y0))
            J = np.empty((3 * n, 3 * n))
            for k in range(3 * n):
                yk = y0.copy()
                yk[k] += h[k]
                J[:, k] = (rhs(0.0, yk) - f0) / h[k]
            return J

        t_fd = per_call(fd_jacobian, 7, 3)
        out["pystokes_rhs_us"] = float(np.median(t_rhs) * 1e6)
        out["pystokes_rhs_spread"] = spread(t_rhs)
        out["pystokes_fd_jac_us"] = float(np.median(t_fd) * 1e6)
        out["pystokes_fd_jac_spread"] = spread(t_fd)

    # ---- (b) jaxfil solve
    def jax_solve():
        traj = jaxfil.simulate(fil, r0, t_final, n_saves=args.n_saves, rtol=RTOL, atol=ATOL)
        return jax.block_until_ready(traj)

    t_first = timings(jax_solve, 1)[0]
    t_jax = timings(jax_solve, max(1, args.repeats))
    traj = jax_solve()
    out["jaxfil_first_call_s"] = float(t_first)
    out["jaxfil_compile_s"] = float(t_first - t_jax[0])
    out["jaxfil_solve_s"] = float(t_jax.min())
    out["jaxfil_solve_times_s"] = t_jax.tolist()
    out["jaxfil_stats"] = dict(traj.stats)
    r_jax = np.asarray(traj.positions[-1])

    # ---- (c) the solver's own cost: the same compiled solve (Kvaerno5, PID, saves) of the
    # linearisation at the straight stationary state, whose right-hand side is one 3N x 3N
    # matrix-vector product and whose Jacobian is that matrix: jaxfil with a free model
    straight = jaxfil.straight_stationary_state(fil).positions
    lin = _Linear(jax.numpy.asarray(fil.velocity_jacobian(straight).reshape(3 * n, 3 * n)))

    def floor_solve():
        sol = _solve_ode(
            lin,
            r0 - straight,
            jax.numpy.asarray(ts),
            RTOL,
            ATOL,
            diffrax.Kvaerno5(),
            100_000,
            False,
            True,
            diffrax.RecursiveCheckpointAdjoint(),
        )
        return jax.block_until_ready(sol)

    floor_solve()
    t_floor = timings(floor_solve, max(3, args.repeats))
    floor_steps = int(floor_solve().stats["num_steps"])
    out["floor_solve_s"] = float(t_floor.min())
    out["floor_num_steps"] = floor_steps
    out["floor_ms_per_step"] = 1e3 * out["floor_solve_s"] / floor_steps
    out["jaxfil_ms_per_step"] = 1e3 * out["jaxfil_solve_s"] / int(traj.stats["num_steps"])

    # ---- (a) PyStokes + SciPy BDF solve
    if rhs is not None:
        t_sp, sol = [], None
        for _ in range(max(1, args.scipy_repeats)):
            calls[0] = 0
            t0 = time.perf_counter()
            sol = solve_ivp(rhs, (0.0, t_final), y0, method="BDF", t_eval=ts, rtol=RTOL, atol=ATOL)
            t_sp.append(time.perf_counter() - t0)
        if not sol.success:
            raise RuntimeError(f"solve_ivp failed: {sol.message}")
        t_sp = np.array(t_sp)
        r_sp = from_flat(sol.y[:, -1], n)
        out["scipy_solve_s"] = float(t_sp.min())
        out["scipy_solve_times_s"] = t_sp.tolist()
        out["scipy_nfev"] = int(sol.nfev)
        out["scipy_njev"] = int(sol.njev)
        out["scipy_nlu"] = int(sol.nlu)
        out["scipy_rhs_calls_total"] = int(calls[0])
        out["ratio_scipy_over_jaxfil"] = out["scipy_solve_s"] / out["jaxfil_solve_s"]
        disp = np.abs(r_jax - r0_np).max()
        out["final_state_maxdiff"] = float(np.abs(r_sp - r_jax).max())
        out["final_state_maxdiff_over_displacement"] = out["final_state_maxdiff"] / float(disp)

    # ---- report
    st = out["jaxfil_stats"]
    print()
    print(f"{'pipeline':34s} {'solve (s)':>10s} {'runs (s)':>22s}  RHS / Jacobian evaluations")
    if rhs is not None:
        runs = ", ".join(f"{x:.2f}" for x in t_sp)
        print(
            f"{'(a) PyStokes kernels + SciPy BDF':34s} {out['scipy_solve_s']:>10.2f} "
            f"{runs:>22s}  nfev {out['scipy_nfev']}, njev {out['scipy_njev']}, "
            f"nlu {out['scipy_nlu']}; {out['scipy_rhs_calls_total']} RHS calls incl. FD Jacobians"
        )
    runs = ", ".join(f"{x:.2f}" for x in t_jax)
    print(
        f"{'(b) jaxfil.simulate (Rodas5P)':34s} {out['jaxfil_solve_s']:>10.2f} {runs:>22s}  "
        f"num_steps {st['num_steps']} (accepted {st['num_accepted_steps']}, "
        f"rejected {st['num_rejected_steps']})"
    )
    print(
        f"    jaxfil compile: {out['jaxfil_compile_s']:.2f} s "
        f"(first call {out['jaxfil_first_call_s']:.2f} s)"
    )
    print(
        f"{'(c) the same, linearised model':34s} {out['floor_solve_s']:>10.3f} "
        f"{'':>22s}  num_steps {floor_steps}: the solver's own cost "
        f"{out['floor_ms_per_step']:.3f} ms/step (jaxfil: {out['jaxfil_ms_per_step']:.3f})"
    )
    if rhs is not None:
        print(f"    ratio scipy / jaxfil (run time): {out['ratio_scipy_over_jaxfil']:.1f}x")
        bound = out["scipy_solve_s"] / (out["floor_ms_per_step"] * 1e-3 * st["num_steps"])
        out["ratio_bound_free_model"] = bound
        print(
            f"    bound with a free model (jaxfil's steps at the solver's own cost): {bound:.1f}x"
        )
        print(
            f"    final states: max |R_scipy - R_jaxfil| = {out['final_state_maxdiff']:.2e}, "
            f"{out['final_state_maxdiff_over_displacement']:.2e} of the max displacement"
        )
    print()
    print("one evaluation at r0 (median of 7 batches; spread = (max - min) / min):")
    if rhs is not None:
        print(
            f"    PyStokes + NumPy RHS            {out['pystokes_rhs_us']:>10.1f} us  "
            f"(spread {100 * out['pystokes_rhs_spread']:.0f}%)"
        )
        print(
            f"    its FD Jacobian ({3 * n} RHS calls)  {out['pystokes_fd_jac_us']:>10.1f} us  "
            f"(spread {100 * out['pystokes_fd_jac_spread']:.0f}%)"
        )
    print(
        f"    jaxfil velocity_unchecked (jit) {out['jaxfil_rhs_us']:>10.1f} us  "
        f"(spread {100 * out['jaxfil_rhs_spread']:.0f}%)"
    )
    print(
        f"    jaxfil jacfwd (jit)             {out['jaxfil_jac_us']:>10.1f} us  "
        f"(spread {100 * out['jaxfil_jac_spread']:.0f}%)"
    )
    if args.json:
        print(json.dumps(out))


if __name__ == "__main__":
    main()
