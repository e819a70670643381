"""Paper Fig. 3: the dynamical steady states of free and tethered active filaments.

Sweeps the activity number A_s for free filaments (N = 48, 80, 128) and tethered ones (N = 64)
at the paper's parameters (a = 1, b0 = 4, k = 1, kbar = 0.4, eta = 1/6, WCA self-avoidance
eps = 1, sigma = 2a), from a straight shape with a small random transverse perturbation. All
the A_s of one (boundary, N) are integrated together: `jax.vmap` over the filament's stresslet
of one `jaxfil.simulate` (Kvaerno5, rtol 1e-6). The long-time state of each run is classified
(`jaxfil.classify_run`, last half of the frames).

Writes `experiments/output/fig3_runs.h5` (every trajectory, with its classification as
attributes), `fig3_states.json` (the state diagram data), `fig3_state_diagram.png` (the
diagram) and `fig3_conformations.png` (final conformations, one panel a run).

The duration of each (boundary, N) is set by its slowest-growing member (see `duration`).
Cost on 2 cores: a few minutes per case at N = 48-64, more at N = 80 and 128.

    python experiments/fig3_state_diagram.py [--quick] [--cases free:48 tethered:64 ...]
"""

import argparse
import json
import pathlib
import time

import equinox as eqx
import h5py
import jax
import jax.numpy as jnp
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

import jaxfil

OUT = pathlib.Path(__file__).resolve().parent / "output"
# A_s well above the thresholds (free 39.9 at N = 48, 22.5 at N = 80, 12.2 at N = 128; tethered
# 12.2 at N = 64): near threshold the growth rates are ~1e-7 and the instability needs ~1e8
# time units to saturate.
ACTIVITY = {
    ("free", 48): [240.0, 480.0, 960.0],
    ("tethered", 64): [144.0, 288.0, 576.0],
    ("free", 80): [280.0, 560.0, 1120.0],
    ("free", 128): [120.0, 240.0, 480.0],
}
QUICK = {("free", 24): [600.0, 1200.0], ("tethered", 16): [200.0, 800.0]}
MARKERS = {
    "stationary": ("s", "0.6"),
    "translating": (">", "C0"),
    "rotating": ("o", "C1"),
    "translating and rotating": ("D", "C2"),
    "oscillating": ("*", "C3"),
    "aperiodic": ("x", "k"),
}


def duration(base, activities, t_min, t_max):
    """Long enough for the slowest-growing member: 12 e-foldings of its linear instability
    (from the 0.05 perturbation to a saturated state), plus `t_min`, capped at `t_max`."""
    rate = float(np.min(np.asarray(jaxfil.scan(base, activities).eigenvalues[:, 0].real)))
    if rate <= 0:
        return t_max
    return float(min(t_min + 12.0 / rate, t_max))


def sweep(boundary, n, activities, t_min, t_max, n_saves):
    base = jaxfil.ActiveFilament(n_beads=n, boundary=boundary, stresslet=0.0)
    t_final = duration(base, np.asarray(activities), t_min, t_max)
    print(f"{boundary} N = {n}: t_final = {t_final:.3g}", flush=True)
    s0 = jnp.asarray(activities) * base.kappa / base.contour_length
    r0 = jaxfil.straight(n, 4.0, perturbation=0.05, seed=1)

    @eqx.filter_jit
    def solve(s):
        fil = eqx.tree_at(lambda f: f.stresslet, base, s)
        # under jit a failed solve raises (eqx.error_if), naming the failure
        traj = jaxfil.simulate(fil, r0, t_final, n_saves=n_saves, max_steps=200_000)
        return traj.t, traj.positions

    t, pos = jax.vmap(solve)(s0)
    out = []
    for k, a_s in enumerate(activities):
        fil = eqx.tree_at(lambda f: f.stresslet, base, s0[k])
        c = jaxfil.classify_run(fil, t[k], pos[k])
        out.append((a_s, np.asarray(t[k]), np.asarray(pos[k]), c))
    return out


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--quick", action="store_true", help="two small cases (a smoke test)")
    p.add_argument("--t-min", type=float, default=6e5, help="time after the instability grows")
    p.add_argument("--t-max", type=float, default=4e6, help="cap on the duration")
    p.add_argument("--n-saves", type=int, default=241)
    p.add_argument("--cases", nargs="*", help="boundary:N to run, e.g. free:48 tethered:64")
    args = p.parse_args()
    table = QUICK if args.quick else ACTIVITY
    if args.cases:
        keep = {(c.split(":")[0], int(c.split(":")[1])) for c in args.cases}
        table = {k: v for k, v in table.items() if k in keep}
    OUT.mkdir(exist_ok=True)
    rows = []
    runs_path = OUT / "fig3_runs.h5"
    with h5py.File(runs_path, "w") as f:
        for (boundary, n), activities in table.items():
            t0 = time.perf_counter()
            for a_s, t, pos, c in sweep(
                boundary, n, activities, args.t_min, args.t_max, args.n_saves
            ):
                g = f.create_group(f"{boundary}_N{n}_A{a_s:g}")
                g["t"], g["positions"] = t, pos
                g.attrs.update(boundary=boundary, n_beads=n, activity_number=a_s)
                record = {"boundary": boundary, "n_beads": n, "activity_number": a_s}
                record.update(c.as_dict())
                g.attrs["classification"] = json.dumps(record)
                rows.append(record)
                print(f"{boundary:9s} N = {n:4d} A_s = {a_s:7.1f}: {c.summary()}", flush=True)
            print(f"  ({time.perf_counter() - t0:.0f} s)", flush=True)
    (OUT / "fig3_states.json").write_text(json.dumps(rows, indent=1))

    cases = list(table)
    fig, ax = plt.subplots(figsize=(7, 3.8), dpi=130)
    for y, (boundary, n) in enumerate(cases):
        for r in rows:
            if (r["boundary"], r["n_beads"]) == (boundary, n):
                m, col = MARKERS.get(r["state"], ("?", "m"))
                ax.scatter(r["activity_number"], y, marker=m, color=col, s=90)
    for state, (m, col) in MARKERS.items():
        ax.scatter([], [], marker=m, color=col, label=state)
    ax.set_yticks(range(len(cases)), [f"{b}, N = {n}" for b, n in cases])
    ax.set_xscale("log")
    ax.set_xlabel(r"$\mathcal{A}_s = L s_0/\kappa$")
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
    ax.set_title("long-time states (jaxfil.classify_run)")
    fig.tight_layout()
    fig.savefig(OUT / "fig3_state_diagram.png")
    plt.close(fig)

    n_runs = len(rows)
    cols = max(len(v) for v in table.values())
    fig, axes = plt.subplots(len(cases), cols, figsize=(3 * cols, 2.6 * len(cases)), dpi=110)
    axes = np.atleast_2d(axes)
    with h5py.File(runs_path, "r") as f:
        for y, (boundary, n) in enumerate(cases):
            for x, a_s in enumerate(table[(boundary, n)]):
                g = f[f"{boundary}_N{n}_A{a_s:g}"]
                pos = g["positions"][...]
                _, _, e1, e2 = jaxfil.best_fit_plane(pos[pos.shape[0] // 2 :])
                ax = axes[y, x]
                for k in np.linspace(pos.shape[0] // 2, pos.shape[0] - 1, 6).astype(int):
                    ax.plot(pos[k] @ e1, pos[k] @ e2, "-", lw=1, alpha=0.4 + 0.1 * (k % 6))
                state = json.loads(g.attrs["classification"])["state"]
                ax.set_title(f"{boundary} N={n} A={a_s:g}\n{state}", fontsize=8)
                ax.set_aspect("equal")
                ax.set_xticks([])
                ax.set_yticks([])
    fig.tight_layout()
    fig.savefig(OUT / "fig3_conformations.png")
    plt.close(fig)
    print(
        f"{n_runs} runs; wrote {runs_path}, fig3_states.json, fig3_state_diagram.png, "
        "fig3_conformations.png"
    )


if __name__ == "__main__":
    main()
