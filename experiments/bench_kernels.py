"""Pair-kernel throughput: jaxfil's hydrodynamic kernels against PyStokes 2.3.2 and dense einsum.

Times `velocity_from_forces + velocity_from_stresslets` (the right-hand side of the minimal
model) at several N, float64 on the CPU, all in one process on the same cores:

- `pystokes`: PyStokes 2.3.2 `Rbm.mobilityTT + Rbm.propulsionT2s` (Cython/OpenMP), if
  importable (otherwise that column is skipped with a message); timed with all OpenMP threads
  and with one, and the faster of the two is the baseline (see `_time_pystokes`);
- `einsum`: the obvious dense formulation with `(N, N, 3, 3)` mobility blocks;
- `default`: jaxfil with its default `block_size=None` (direct all-pairs form up to 12 beads,
  the moment form as one block up to 256, blocked moment form above);
- `blocked`: jaxfil with `block_size=--block` (the blocked moment form at every N).

Reports the ratio to PyStokes (>1: jaxfil faster), pair evaluations per second (ordered pairs
`N (N - 1)` per call), the fraction of the machine's float64 peak (the peak estimated by a large
float64 matmul timed in the same process; flops per pair counted from the moment-form kernels,
see `FLOPS_PER_PAIR`), and the overhead of the full `ActiveFilament.velocity` (potentials,
tangents, stresslets and both kernels, at the same `block_size`) over the bare kernels.
`--large N` also evaluates one velocity at N beads (blocked; random forces) first and prints
its time, XLA's temporary buffer size and the process's peak RSS.
Timings are the minimum over `--repeats` calls (robust to other load on the machine).

    python experiments/bench_kernels.py [--sizes 32 128 512 2048] [--repeats 20] [--block 128]
        [--large 10000] [--no-pystokes] [--json]
"""

import argparse
import ctypes
import ctypes.util
import functools
import json
import os
import resource
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxfil

A, ETA = 1.0, 1.0 / 6.0

#: Floating-point operations per ordered pair in the moment-form kernels (far-field branch,
#: sqrt and divide counted as one flop each; comparisons and selects not counted):
#: forces: separation and r^2 8, 1/r^2 + sqrt + square 3, A 4, B 5, w = B (x.F) 6,
#: products A @ F 6 and w @ [1, R] 8: 40. Stresslets: 8 + 3, r^-5 2, P 4, Q 1,
#: x.s.x 17, u = P x.s.x 1, products u @ [1, R] 8 and Q @ [s, s.R] 24: 68.
FLOPS_PER_PAIR = 40 + 68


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


def jaxfil_kernels(r, F, s, block_size=None):
    return jaxfil.velocity_from_forces(
        r, F, A, ETA, block_size=block_size
    ) + jaxfil.velocity_from_stresslets(r, s, A, block_size=block_size)


def best_time(fn, *args, repeats):
    """Minimum wall time of `fn(*args)` over `repeats` calls, after one warm-up call."""
    jax.block_until_ready(fn(*args))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    return float(np.min(times))


def matmul_peak(n=2048, repeats=5):
    """Achievable float64 flop rate of this process: a large matmul (2 n^3 flops)."""
    x = jnp.asarray(np.random.default_rng(0).standard_normal((n, n)))
    f = jax.jit(lambda u: u @ u)
    return 2.0 * n**3 / best_time(f, x, repeats=repeats)


def pystokes_kernels(n):
    """`(call, pack)`: PyStokes's `mobilityTT + propulsionT2s` on flat arrays, or None."""
    try:
        import pystokes
    except ImportError:
        return None
    rbm = pystokes.unbounded.Rbm(radius=A, particles=n, viscosity=ETA)
    v = np.zeros(3 * n)

    def call(rf, Ff, Sf):
        v[:] = 0.0
        rbm.mobilityTT(v, rf, Ff)
        rbm.propulsionT2s(v, rf, Sf)
        return v

    def pack(r, F, s):
        r, F, s = np.asarray(r), np.asarray(F), np.asarray(s)
        Sf = np.concatenate([s[:, 0, 0], s[:, 1, 1], s[:, 0, 1], s[:, 0, 2], s[:, 1, 2]])
        return r.T.ravel().copy(), F.T.ravel().copy(), Sf

    return call, pack


def _omp_set_num_threads(k):
    """Set the OpenMP thread count of PyStokes's libgomp in this process; False if unavailable."""
    try:
        gomp = ctypes.CDLL(ctypes.util.find_library("gomp") or "libgomp.so.1")
    except OSError:
        return False
    gomp.omp_set_num_threads(int(k))
    return True


def _time_pystokes(call, flat, repeats):
    """PyStokes on all cores and on one thread; `pystokes_s` is the faster of the two.

    On a shared machine, an OpenMP barrier whose second thread has been descheduled stalls for a
    whole time slice (~20 ms), so the one-thread run can be the faster: the baseline takes
    whichever is faster, i.e. the comparison is as favourable to PyStokes as we can make it.
    """
    out = {"pystokes_all_threads_s": best_time(call, *flat, repeats=repeats)}
    if _omp_set_num_threads(1):
        out["pystokes_1_thread_s"] = best_time(call, *flat, repeats=repeats)
        _omp_set_num_threads(os.cpu_count() or 1)
    out["pystokes_s"] = min(out.values())
    return out


def large_velocity(n, block_size):
    """One blocked `velocity_from_forces + velocity_from_stresslets` at n beads."""
    # random forces: the model's self-avoidance forces are a dense O(N^2) pair potential
    fil = jaxfil.ActiveFilament(n_beads=n, stresslet=0.3)
    r = jaxfil.straight(n, perturbation=0.5, seed=1)
    F = jnp.asarray(np.random.default_rng(1).standard_normal((n, 3)))
    s = fil.stresslets(r)
    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # Linux: KiB
    f = jax.jit(functools.partial(jaxfil_kernels, block_size=block_size))
    compiled = f.lower(r, F, s).compile()
    temp = compiled.memory_analysis().temp_size_in_bytes
    t0 = time.perf_counter()
    v = jax.block_until_ready(f(r, F, s))  # includes the compile
    t_first = time.perf_counter() - t0
    t = best_time(f, r, F, s, repeats=3)
    peak_rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # Linux: KiB
    return {
        "N": n,
        "block_size": block_size,
        "seconds": t,
        "first_call_seconds": t_first,
        "xla_temp_bytes": int(temp),
        "peak_rss_bytes": int(peak_rss),
        "rss_before_bytes": int(rss_before),
        "dense_nn33_bytes": int(n * n * 9 * 8),
        "finite": bool(np.all(np.isfinite(np.asarray(v)))),
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[32, 128, 512, 2048])
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--block", type=int, default=128, help="block_size of the blocked column")
    parser.add_argument("--large", type=int, default=0, help="also run one velocity at N beads")
    parser.add_argument("--no-pystokes", action="store_true")
    parser.add_argument("--no-einsum", action="store_true", help="skip the dense baseline")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()

    # the large run first, so that the process's peak memory is its own
    large = large_velocity(args.large, block_size=args.block) if args.large else None
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    peak = matmul_peak()
    print(
        f"jax {jax.__version__}, devices {jax.devices()}, float64, {os.cpu_count()} CPUs, "
        f"load average {load:.2f}; float64 matmul peak {peak / 1e9:.1f} GFLOP/s; "
        f"{FLOPS_PER_PAIR} flops/pair"
    )
    have_pystokes = not args.no_pystokes and pystokes_kernels(2) is not None
    if not have_pystokes:
        print("PyStokes 2.3.2 not importable (or --no-pystokes): its column is skipped.")
    header = (
        f"{'N':>6} {'pystokes':>10} {'einsum':>10} {'default':>10} {'blocked':>10} "
        f"{'x PyS(def)':>10} {'x PyS(blk)':>10} {'pairs/s':>9} {'%peak':>6} "
        f"{'fil.vel':>10} {'overhead':>8} {'ovh(blk)':>8}"
    )
    print(header)
    rows = []
    for n in args.sizes:
        rng = np.random.default_rng(n)
        fil = jaxfil.ActiveFilament(n_beads=n, stresslet=0.3)
        r = jaxfil.straight(n, perturbation=0.5, seed=n)
        F = jnp.asarray(rng.standard_normal((n, 3)))
        s = fil.stresslets(r)
        repeats = max(3, args.repeats if n <= 512 else args.repeats // 4)
        default = jax.jit(jaxfil_kernels)
        blocked = jax.jit(functools.partial(jaxfil_kernels, block_size=args.block))
        ref = default(r, F, s)
        np.testing.assert_allclose(blocked(r, F, s), ref, rtol=1e-10, atol=1e-13)
        row = {"N": n, "load_average": load, "block_size": args.block}
        if have_pystokes:
            call, pack = pystokes_kernels(n)
            flat = pack(r, F, s)
            # PyStokes 2.3.2's propulsionT2s is -1/a times ours (CONVENTIONS's sign trap)
            v_ps = call(*flat).reshape(3, n).T
            v_ours = jaxfil.velocity_from_forces(r, F, A, ETA) - A * np.asarray(v_ps)
            np.testing.assert_allclose(
                jaxfil.velocity_from_stresslets(r, s, A), v_ours, rtol=1e-9, atol=1e-12
            )
            row.update(_time_pystokes(call, flat, repeats))
        if not args.no_einsum:
            dense = jax.jit(dense_baseline)
            np.testing.assert_allclose(dense(r, F, s), ref, rtol=1e-10, atol=1e-13)
            row["einsum_s"] = best_time(dense, r, F, s, repeats=repeats)
        row["default_s"] = best_time(default, r, F, s, repeats=repeats)
        row["blocked_s"] = best_time(blocked, r, F, s, repeats=repeats)
        if have_pystokes:  # once more, interleaved, so that both see the same load
            again = _time_pystokes(call, flat, repeats)
            for key, value in again.items():
                row[key] = min(row[key], value)
        best_ours = min(row["default_s"], row["blocked_s"])
        pairs = n * (n - 1)
        row["pair_evaluations_per_s"] = pairs / best_ours
        row["fraction_of_peak"] = FLOPS_PER_PAIR * pairs / best_ours / peak
        # the full model velocity (default block size) over the bare default kernels
        vel = jax.jit(lambda rr, f=fil: f.velocity(rr))
        row["fil_velocity_s"] = best_time(vel, r, repeats=repeats)
        row["overhead"] = row["fil_velocity_s"] / row["default_s"] - 1.0
        # the same model work around the blocked kernels (what a blocked model would cost)
        vel_blocked = jax.jit(functools.partial(_model_velocity, fil, block_size=args.block))
        row["fil_velocity_blocked_s"] = best_time(vel_blocked, r, repeats=repeats)
        row["overhead_blocked"] = row["fil_velocity_blocked_s"] / row["blocked_s"] - 1.0
        if have_pystokes:
            row["speedup_vs_pystokes_default"] = row["pystokes_s"] / row["default_s"]
            row["speedup_vs_pystokes_blocked"] = row["pystokes_s"] / row["blocked_s"]
        rows.append(row)

        print(
            f"{n:>6} {_us(row, 'pystokes_s')} {_us(row, 'einsum_s')} {_us(row, 'default_s')} "
            f"{_us(row, 'blocked_s')} {_ratio(row, 'speedup_vs_pystokes_default')} "
            f"{_ratio(row, 'speedup_vs_pystokes_blocked')} "
            f"{row['pair_evaluations_per_s']:>9.3g} {100 * row['fraction_of_peak']:>5.1f}% "
            f"{_us(row, 'fil_velocity_s')} {100 * row['overhead']:>7.0f}% "
            f"{100 * row['overhead_blocked']:>7.0f}%",
            flush=True,
        )
    print(
        "x PyS: PyStokes time / jaxfil time (> 1: jaxfil faster); pairs/s and %peak for the "
        "faster jaxfil column; overhead: ActiveFilament.velocity (free filament) over the "
        "default kernels; ovh(blk): the same model work (forces, tangents, stresslets) around "
        "the blocked kernels, over the blocked kernels."
    )
    if large is not None:
        print(
            f"N = {large['N']}: one blocked velocity (block_size={large['block_size']}) "
            f"{large['seconds']:.2f} s (first call incl. compile {large['first_call_seconds']:.1f} "
            f"s); XLA temporaries {large['xla_temp_bytes'] / 2**20:.0f} MiB, process peak RSS "
            f"{large['peak_rss_bytes'] / 2**30:.2f} GiB, {large['rss_before_bytes'] / 2**30:.2f} "
            f"GiB before it (a dense N x N x 3 x 3 array would be "
            f"{large['dense_nn33_bytes'] / 2**30:.1f} GiB); finite: {large['finite']}"
        )
    if args.json:
        print(json.dumps({"peak_flops": peak, "rows": rows, "large": large}))


def _us(row, key):
    return f"{row[key] * 1e6:>8.0f}us" if key in row else f"{'-':>10}"


def _ratio(row, key):
    return f"{row[key]:>9.2f}x" if key in row else f"{'-':>10}"


def _model_velocity(fil, r, block_size):
    """What `ActiveFilament.velocity` computes for a free filament, at a given block size."""
    F = fil.forces(r)
    s = fil.stresslets(r)
    return jaxfil_kernels(r, F, s, block_size=block_size)


if __name__ == "__main__":
    main()
