"""Compile time against run time under the XLA:CPU settings that the test suite uses.

The suite (`tests/conftest.py`) is bound by compilation: thousands of distinct programs, most
of them run for milliseconds. This measures, for three programs typical of it, the XLA compile
time and the run time of the compiled program under

- `default`: XLA's defaults (what users get);
- `no-fusion-emitters`: `XLA_FLAGS=--xla_cpu_use_fusion_emitters=false`;
- `fast-compile`: that, plus `jax_disable_most_optimizations` (LLVM at -O0), as the suite
  compiles every test not marked `optimized`.

Each setting runs in its own process (XLA reads its flags once, when the backend starts), one
after the other, so the ratios printed against `default` come from the same machine minutes
apart. Usage: `python experiments/bench_test_compile.py [--repeats 3] [--large]`.
"""

import argparse
import json
import os
import subprocess
import sys

SETTINGS = {
    "default": ({}, False),
    "no-fusion-emitters": ({"XLA_FLAGS": "--xla_cpu_use_fusion_emitters=false"}, False),
    "fast-compile": ({"XLA_FLAGS": "--xla_cpu_use_fusion_emitters=false"}, True),
}

_CHILD = r"""
import json, sys, time
import jax, jax.numpy as jnp
jax.config.update("jax_enable_x64", True)
jax.config.update("jax_disable_most_optimizations", bool(int(sys.argv[1])))
repeats = int(sys.argv[2])
import jaxfil
jax.config.update("jax_enable_compilation_cache", False)  # compile afresh

def program_gradient():
    fil = jaxfil.ActiveFilament.from_activity_number(400.0, n_beads=10, boundary="tethered")
    y0 = jaxfil.straight(10, perturbation=0.1, seed=3)
    def loss(s):
        f = jaxfil.with_parameters(fil, stresslet=s)
        return jnp.sum(jaxfil.simulate(f, y0, t_final=50.0, n_saves=3).positions[-1] ** 2)
    return jax.jit(jax.grad(loss)), (fil.stresslet,)

def program_solve():
    fil = jaxfil.ActiveFilament.from_activity_number(400.0, n_beads=16, boundary="tethered")
    y0 = jaxfil.straight(16, perturbation=0.1, seed=3)
    f = jax.jit(lambda s: jaxfil.simulate(
        jaxfil.with_parameters(fil, stresslet=s), y0, t_final=2000.0, n_saves=5).positions)
    return f, (fil.stresslet,)

def program_jacobian():
    fil = jaxfil.ActiveFilament(n_beads=32, stresslet=0.3, boundary="clamped")
    r = jaxfil.straight(32, perturbation=0.5, seed=1)
    return jax.jit(lambda q: jnp.linalg.eigvals(fil.velocity_jacobian(q).reshape(96, 96))), (r,)

def program_free(n):
    def make():
        fil = jaxfil.ActiveFilament(n_beads=n, stresslet=0.3)
        y0 = jaxfil.straight(n, perturbation=0.1, seed=3)
        f = jax.jit(lambda s: jaxfil.simulate(
            jaxfil.with_parameters(fil, stresslet=s), y0, t_final=2000.0, n_saves=5).positions)
        return f, (fil.stresslet,)
    return make

programs = [("gradient of a solve (N=10)", program_gradient),
            ("forward solve (N=16, t=2000)", program_solve),
            ("Jacobian + eigenvalues (N=32)", program_jacobian)]
if bool(int(sys.argv[3])):
    programs += [(f"free forward solve (N={n}, t=2000)", program_free(n)) for n in (32, 64)]
out = {}
for name, make in programs:
    fn, args = make()
    lowered = fn.lower(*args)
    t0 = time.perf_counter()
    compiled = lowered.compile()
    compile_s = time.perf_counter() - t0
    jax.block_until_ready(compiled(*args))
    t0 = time.perf_counter()
    for _ in range(repeats):
        jax.block_until_ready(compiled(*args))
    out[name] = (compile_s, (time.perf_counter() - t0) / repeats)
print(json.dumps(out))
"""


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--large", action="store_true", help="also free N = 32 and 64 solves (the run time at size)"
    )
    args = parser.parse_args()
    results = {}
    for setting, (env, low) in SETTINGS.items():
        child_env = {**os.environ, **env}
        if "XLA_FLAGS" not in env:
            child_env.pop("XLA_FLAGS", None)
        proc = subprocess.run(
            [sys.executable, "-c", _CHILD, str(int(low)), str(args.repeats), str(int(args.large))],
            env=child_env,
            capture_output=True,
            text=True,
            check=True,
        )
        results[setting] = json.loads(proc.stdout.strip().splitlines()[-1])
    base = results["default"]
    head = ("program", "setting", "compile s", "ratio", "run s", "ratio")
    print("{:32s} {:20s} {:>9s} {:>6s} {:>9s} {:>6s}".format(*head))
    for name in base:
        for setting, res in results.items():
            c, r = res[name]
            print(
                f"{name:32s} {setting:20s} {c:9.2f} {c / base[name][0]:6.2f} "
                f"{r:9.4f} {r / base[name][1]:6.2f}"
            )


if __name__ == "__main__":
    main()
