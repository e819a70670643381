"""GPU check: jaxfil's pair kernels up to N = 2^16 (float64 and float32) and the ensemble bench.

On a CUDA machine: installs `jax[cuda12]` (same version as the installed jax) if jax sees no
GPU, re-runs itself, then times the blocked `velocity_from_forces + velocity_from_stresslets` at
N = 2^5 ... 2^16 in float64 and float32 (checking float32 against float64), and runs
`experiments/bench_ensemble.py`. Prints one table per part; `--json` adds one JSON line.

    python experiments/gpu_check.py              # full run, on a GPU machine
    python experiments/gpu_check.py --quick      # tiny sizes, any backend (CPU here): smoke test

Options: `--max-log2n 16`, `--block 2048` (rows per block; memory ~ 5 x block x N x 8 bytes),
`--repeats 5`, `--no-install`, `--skip-ensemble`.
"""

import argparse
import importlib.metadata
import json
import os
import pathlib
import shutil
import subprocess
import sys
import time

HERE = pathlib.Path(__file__).resolve().parent


def has_nvidia_gpu() -> bool:
    return shutil.which("nvidia-smi") is not None and (
        subprocess.run(["nvidia-smi", "-L"], capture_output=True).returncode == 0
    )


def jax_sees_gpu() -> bool:
    code = "import jax; print(any(d.platform == 'gpu' for d in jax.devices()))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    return out.stdout.strip().endswith("True")


def install_cuda_jax():
    """`pip install jax[cuda12]==<installed jax>`; returns whether it succeeded."""
    version = importlib.metadata.version("jax")
    cmd = [sys.executable, "-m", "pip", "install", f"jax[cuda12]=={version}"]
    print("installing:", " ".join(cmd), flush=True)
    return subprocess.run(cmd).returncode == 0


def time_kernels(sizes, dtype_name, block, repeats):
    import jax
    import jax.numpy as jnp
    import numpy as np

    import jaxfil

    dtype = jnp.float64 if dtype_name == "float64" else jnp.float32
    a, eta = 1.0, 1.0 / 6.0

    def kernels(r, F, s):
        v = jaxfil.velocity_from_forces(r, F, a, eta, block_size=block)
        return v + jaxfil.velocity_from_stresslets(r, s, a, block_size=block)

    f = jax.jit(kernels)
    rows = []
    for n in sizes:
        fil = jaxfil.ActiveFilament(n_beads=n, stresslet=0.3)
        r64 = jaxfil.straight(n, perturbation=0.5, seed=n)
        F64 = jnp.asarray(np.random.default_rng(n).standard_normal((n, 3)))
        s64 = fil.stresslets(r64)
        r, F, s = (x.astype(dtype) for x in (r64, F64, s64))
        t0 = time.perf_counter()
        out = jax.block_until_ready(f(r, F, s))
        t_first = time.perf_counter() - t0
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            jax.block_until_ready(f(r, F, s))
            times.append(time.perf_counter() - t0)
        t = float(np.min(times))
        row = {
            "dtype": dtype_name,
            "N": n,
            "seconds": t,
            "first_call_seconds": t_first,
            "pairs_per_s": n * (n - 1) / t,
            "finite": bool(np.all(np.isfinite(np.asarray(out)))),
        }
        if dtype_name == "float32" and n <= 4096:
            ref = np.asarray(jax.jit(kernels)(r64, F64, s64))
            row["max_rel_error_vs_float64"] = float(
                np.max(np.abs(np.asarray(out, np.float64) - ref)) / np.max(np.abs(ref))
            )
        rows.append(row)
        err = row.get("max_rel_error_vs_float64")
        print(
            f"{dtype_name:>8} {n:>7} {t * 1e3:>11.3f} ms {row['pairs_per_s']:>10.3g} "
            f"{t_first:>8.2f} s " + (f"{err:>9.1e}" if err is not None else f"{'-':>9}"),
            flush=True,
        )
    return rows


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="tiny sizes on any backend")
    parser.add_argument("--max-log2n", type=int, default=16)
    parser.add_argument("--block", type=int, default=2048)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--no-install", action="store_true")
    parser.add_argument("--skip-ensemble", action="store_true")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()

    if not args.quick and not args.no_install and has_nvidia_gpu() and not jax_sees_gpu():
        if install_cuda_jax():
            os.execv(sys.executable, [sys.executable, *sys.argv, "--no-install"])
        print("could not install jax[cuda12]; continuing on the available backend")

    import jax

    import jaxfil  # noqa: F401  (turns on float64)

    backend = jax.default_backend()
    print(f"jax {jax.__version__}, backend {backend}, devices {jax.devices()}")
    if not args.quick and backend != "gpu":
        print("no GPU visible to jax: running anyway on", backend, "(use --quick for a smoke test)")
    if args.quick:
        sizes, block, repeats = [32, 128, 512], 64, 2
    else:
        sizes = [2**k for k in range(5, args.max_log2n + 1)]
        block, repeats = args.block, args.repeats
    print(f"blocked kernels, block_size={block}; time = min of {repeats} calls")
    print(f"{'dtype':>8} {'N':>7} {'time':>14} {'pairs/s':>10} {'compile':>10} {'f32 err':>9}")
    kernel_rows = []
    for dtype_name in ("float64", "float32"):
        kernel_rows += time_kernels(sizes, dtype_name, block, repeats)
    ratios = {}
    for n in sizes:
        t = {r["dtype"]: r["seconds"] for r in kernel_rows if r["N"] == n}
        ratios[n] = t["float64"] / t["float32"]
    print("float64 / float32 time:", ", ".join(f"N={n}: {q:.2f}" for n, q in ratios.items()))

    ensemble = None
    if not args.skip_ensemble:
        cmd = [sys.executable, str(HERE / "bench_ensemble.py"), "--json"]
        if args.quick:
            cmd += ["--batch", "4", "--t-final", "1", "--sequential", "2"]
        if len(jax.devices()) > 1:
            cmd.append("--devices")
        print("running:", " ".join(cmd[1:]), flush=True)
        proc = subprocess.run(cmd, capture_output=True, text=True)
        lines = proc.stdout.strip().splitlines()
        print("\n".join(lines[:-1]) if lines else proc.stderr[-2000:])
        if proc.returncode == 0 and lines:
            ensemble = json.loads(lines[-1])
        else:
            print("ensemble benchmark failed:", proc.stderr[-2000:])
    if args.json:
        print(json.dumps({"backend": backend, "kernels": kernel_rows, "ensemble": ensemble}))
    if ensemble is None and not args.skip_ensemble:
        sys.exit(1)


if __name__ == "__main__":
    main()
