"""Stability scan speed: `jaxfil.scan` against what a PyStokes user would do.

A 64-point scan of the activity number A_s over [0, 40] for a free filament of N = 128 beads at
the paper's parameters (a = 1, b0 = 4, k = 1, kbar = 0.4, eta = 1/6; the threshold is
A_c = 12.2), two ways, in one process, float64, on the same cores:

(a) the PyStokes user: the right-hand side of `bench_solve.py` (PyStokes 2.3.2 `mobilityTT` +
    `propulsionT2s`, NumPy forces; checked against `fil.velocity` to 1e-10 first); at each A_s
    the straight stationary state by Newton's method with forward-difference Jacobians
    (3N + 1 right-hand sides each, `numpy.linalg.lstsq` steps, for the rigid zero modes), then
    the forward-difference Jacobian there and `numpy.linalg.eigvals` of the 3N x 3N matrix,
    the rigid zero modes dropped by magnitude (the 5 eigenvalues nearest zero).
    Reported two ways: the whole pipeline, and the Jacobian-plus-eigenvalues part alone
    (3N + 1 calls and one 3N x 3N eigenproblem per point: the cost if the stationary states
    were free).
(b) `jaxfil.scan`: one compiled, vmapped call (straight stationary state by Newton in the x
    coordinates with exact Jacobians, exact transverse and longitudinal blocks, zero modes
    projected out). Compile time reported apart; the run is the best of `--repeats` calls.

Agreement: at every A_s, each of jaxfil's 6 leading transverse eigenvalues is matched to the
nearest eigenvalue of the finite-difference spectrum; the largest difference is reported
relative to the spectral radius, and the leading growth rate's difference absolutely.

    python experiments/bench_stability.py [--n-beads 128] [--points 64] [--baseline-points 64]
        [--repeats 3] [--omp-threads 1] [--json]

`--baseline-points K < points` times the PyStokes pipeline on K of the points (evenly spread)
and scales its time to all of them (said in the output).
"""

import argparse
import json
import os
import time

import numpy as np
from _pystokes_pipeline import check_rhs
from bench_solve import (
    B0,
    CHECK_RTOL,
    ETA,
    KBAR,
    A,
    check_configurations,
    load_pystokes,
    make_pystokes_rhs,
    to_flat,
)

A_MAX = 40.0
N_ZERO = 5  # rigid zero modes of a straight free filament: 3 translations, 2 rotations


def fd_jacobian(rhs, y, f0=None):
    """Forward differences, 3N + 1 right-hand sides (f0 given: 3N)."""
    f0 = rhs(0.0, y) if f0 is None else f0
    jac = np.empty((y.size, y.size))
    for j in range(y.size):
        h = 1.5e-8 * max(1.0, abs(y[j]))
        yp = y.copy()
        yp[j] += h
        jac[:, j] = (rhs(0.0, yp) - f0) / h
    return jac, f0


def pystokes_point(n, s0, tol=1e-12, max_iter=12):
    """(stationary state, eigenvalues sorted by real part without zero modes, seconds of the
    Jacobian + eigenvalue part alone, Newton iterations)."""
    rhs, _ = make_pystokes_rhs(n, s0)
    y = to_flat(np.stack([np.arange(n) * B0, np.zeros(n), np.zeros(n)], axis=1))
    f = rhs(0.0, y)
    it = 0
    while np.abs(f).max() > tol and it < max_iter:
        jac, _ = fd_jacobian(rhs, y, f)
        y = y - np.linalg.lstsq(jac, f, rcond=None)[0]
        f = rhs(0.0, y)
        it += 1
    t0 = time.perf_counter()
    jac, _ = fd_jacobian(rhs, y)
    w = np.linalg.eigvals(jac)
    t_jac_eig = time.perf_counter() - t0
    w = w[np.argsort(np.abs(w))][N_ZERO:]
    return y, w[np.argsort(-w.real)], t_jac_eig, it, float(np.abs(f).max())


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n-beads", type=int, default=128)
    p.add_argument("--points", type=int, default=64)
    p.add_argument("--baseline-points", type=int, default=None)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--omp-threads", type=int, default=int(os.environ.get("OMP_NUM_THREADS", 1)))
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    pystokes = load_pystokes(args.omp_threads)
    import jax

    import jaxfil

    n = args.n_beads
    fil = jaxfil.ActiveFilament(
        n_beads=n, bead_radius=A, bond_length=B0, bending_rigidity=KBAR, viscosity=ETA
    )
    a_s = np.linspace(0.0, A_MAX, args.points)
    s0s = a_s * float(fil.kappa) / float(fil.contour_length)
    out = {"N": n, "points": args.points, "activity_range": [0.0, A_MAX], "jax": jax.__version__}
    print(
        f"free filament, N = {n}, {args.points} activity numbers in [0, {A_MAX:g}]; jax "
        f"{jax.__version__} on {jax.devices()[0].platform}, {os.cpu_count()} cores, float64; "
        f"PyStokes {getattr(pystokes, '__version__', None)}, OMP_NUM_THREADS={args.omp_threads}"
    )

    # ---- (b) jaxfil
    t0 = time.perf_counter()
    res = jaxfil.scan(fil, a_s)
    jax.block_until_ready(res.eigenvalues)
    first = time.perf_counter() - t0
    runs = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        res = jaxfil.scan(fil, a_s)
        jax.block_until_ready(res.eigenvalues)
        runs.append(time.perf_counter() - t0)
    t_jaxfil = min(runs)
    out["jaxfil_run_s"], out["jaxfil_compile_s"] = t_jaxfil, first - t_jaxfil
    print(
        f"jaxfil.scan: {t_jaxfil:.3f} s run (best of {args.repeats}: "
        f"{', '.join(f'{t:.3f}' for t in runs)}), compile {first - t_jaxfil:.1f} s; "
        f"max residual of the stationary states {float(np.max(res.residuals)):.1e}"
    )
    if pystokes is None:
        print("pystokes is not importable: only the jaxfil part ran.")
        return

    # ---- (a) the PyStokes user
    rhs, _ = make_pystokes_rhs(n, float(s0s[1]))
    model = jaxfil.ActiveFilament(
        n_beads=n,
        bead_radius=A,
        bond_length=B0,
        bending_rigidity=KBAR,
        viscosity=ETA,
        stresslet=float(s0s[1]),
    )
    for name, err in check_rhs(rhs, model, check_configurations(n), CHECK_RTOL).items():
        print(f"RHS check at {name:18s}: relative difference {err:.1e}")
    k = args.baseline_points or args.points
    idx = np.unique(np.linspace(0, args.points - 1, k).round().astype(int))
    t_total, t_part, worst_rel, worst_lead, iters = 0.0, 0.0, 0.0, 0.0, []
    radius = 0.0
    for i in idx:
        t0 = time.perf_counter()
        y, w, t_je, it, resid = pystokes_point(n, float(s0s[i]))
        t_total += time.perf_counter() - t0
        t_part += t_je
        iters.append(it)
        ours = np.asarray(res.eigenvalues[i])[:6]
        radius = max(radius, float(np.abs(w).max()))
        diffs = [np.abs(w - lam).min() for lam in ours]
        worst_rel = max(worst_rel, max(diffs) / float(np.abs(w).max()))
        worst_lead = max(worst_lead, abs(float(w[0].real) - float(ours[0].real)))
    scale = len(a_s) / len(idx)
    t_total, t_part = t_total * scale, t_part * scale
    note = "" if len(idx) == len(a_s) else f" (timed on {len(idx)} points, scaled)"
    print(
        f"PyStokes + FD Jacobians + Newton: {t_total:.2f} s{note}; "
        f"Newton iterations per point {min(iters)}-{max(iters)}"
    )
    print(f"PyStokes FD Jacobian + eigvals only: {t_part:.2f} s{note}")
    print(f"ratio (whole PyStokes pipeline / jaxfil): {t_total / t_jaxfil:.1f}x")
    print(f"ratio (Jacobian + eigvals part alone / jaxfil): {t_part / t_jaxfil:.1f}x")
    print(
        f"eigenvalues: max |lambda_fd - lambda_jaxfil| / spectral radius = {worst_rel:.1e} "
        f"(6 leading, every point); leading growth rate max |difference| = {worst_lead:.1e} "
        f"(spectral radius {radius:.2e})"
    )
    out.update(
        pystokes_pipeline_s=t_total,
        pystokes_jacobian_eig_s=t_part,
        ratio_pipeline=t_total / t_jaxfil,
        ratio_jacobian_eig=t_part / t_jaxfil,
        eig_max_rel_diff=worst_rel,
        lead_max_abs_diff=worst_lead,
        baseline_points_timed=len(idx),
        omp_threads=args.omp_threads,
    )
    if args.json:
        print(json.dumps(out))


if __name__ == "__main__":
    main()
