"""Paper Fig. 5 and the threshold table: linear stability of the straight active filament.

(1) Fig. 5: the largest real parts of the transverse spectrum of the straight stationary state
    against the activity number A_s = L s0 / kappa, for free and tethered filaments, with
    hydrodynamic interactions (RPY + Faxen) and with local drag only. One vmapped `jaxfil.scan`
    per curve.
(2) The threshold A_c against N (N = 32, 48, 64, 96, 128 by default) at the paper's parameters
    (a = 1, b0 = 4, k = 1, kbar = 0.4, eta = 1/6), for free, tethered and clamped filaments,
    with the kind of bifurcation (simple or Hopf), the symmetry of the unstable mode, and the
    implicit derivatives dA_c/dkbar, dA_c/db0 (`jaxfil.stability_threshold`, relative accuracy
    1e-6 in s0). Without hydrodynamics no threshold is found in the same range.

Writes `experiments/output/fig5_stability.png`, `fig5_thresholds.json` and
`fig5_thresholds.md` (the README table).

    python experiments/fig5_stability.py [--n-beads 32 48 64 96 128] [--fig-n 128]
        [--boundaries free tethered clamped] [--max-activity 1000] [--quick]
"""

import argparse
import json
import pathlib
import time

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

import jaxfil

OUT = pathlib.Path(__file__).resolve().parent / "output"
PAPER = {"a": 1.0, "b0": 4.0, "k": 1.0, "kbar": 0.4, "eta": 1.0 / 6.0}


def filament(n, boundary, hydrodynamics="full"):
    return jaxfil.ActiveFilament(
        n_beads=n,
        bead_radius=PAPER["a"],
        bond_length=PAPER["b0"],
        spring_constant=PAPER["k"],
        bending_rigidity=PAPER["kbar"],
        viscosity=PAPER["eta"],
        boundary=boundary,
        hydrodynamics=hydrodynamics,
        stresslet=0.0,
    )


def figure(n, a_max, path, n_points):
    a_s = np.linspace(0.0, a_max, n_points)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), dpi=130, sharey=False)
    curves = {}
    for ax, boundary in zip(axes, ("free", "tethered"), strict=True):
        for hydro, style in (("full", "-"), ("local", "--")):
            res = jaxfil.scan(filament(n, boundary, hydro), a_s)
            w = np.asarray(res.eigenvalues.real)
            curves[f"{boundary}/{hydro}"] = w[:, :3].tolist()
            label = "with hydrodynamics" if hydro == "full" else "local drag only"
            for k in range(3):
                ax.plot(a_s, w[:, k], style, color=f"C{k}", lw=1.3, label=label if k == 0 else None)
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_xlabel(r"$\mathcal{A}_s = L s_0 / \kappa$")
        ax.set_title(f"{boundary}, N = {n}")
        ax.legend(fontsize=8, loc="lower right")
    axes[0].set_ylabel(r"largest Re $\lambda$ of the transverse spectrum")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return a_s.tolist(), curves


def table(ns, boundaries, a_max, n_scan):
    rows = []
    for boundary in boundaries:
        for n in ns:
            t0 = time.perf_counter()
            th = jaxfil.stability_threshold(filament(n, boundary), (0.0, a_max), n_scan=n_scan)
            local = jaxfil.stability_threshold(
                filament(n, boundary, "local"), (0.0, a_max), n_scan=n_scan
            )
            row = {
                "boundary": boundary,
                "n_beads": n,
                "activity_threshold": th.activity_number,
                "stresslet_threshold": th.stresslet,
                "kind": th.kind,
                "symmetry": th.symmetry,
                "eigenvalue": [th.eigenvalue.real, th.eigenvalue.imag],
                "growth_rate_at_threshold": th.growth_rate,
                "derivatives": {k: float(v) for k, v in th.derivatives.items()},
                "A_c_times_N_minus_1": th.activity_number * (n - 1),
                "local_drag_threshold": None
                if np.isnan(local.activity_number)
                else local.activity_number,
                "local_drag_max_growth_rate": local.growth_rate,
                "seconds": time.perf_counter() - t0,
            }
            rows.append(row)
            print(
                f"{boundary:9s} N = {n:4d}  A_c = {th.activity_number:10.5f}  "
                f"{th.kind:6s} {th.symmetry:13s} Im(lambda_c) = {th.eigenvalue.imag:+.3e}  "
                f"local drag: {'none' if row['local_drag_threshold'] is None else 'FOUND'}  "
                f"({row['seconds']:.0f} s)",
                flush=True,
            )
    return rows


def markdown(rows, ns, boundaries):
    head = "| boundary | " + " | ".join(f"N = {n}" for n in ns) + " | bifurcation |"
    lines = [head, "|" + "---|" * (len(ns) + 2)]
    for boundary in boundaries:
        sel = [r for r in rows if r["boundary"] == boundary]
        kinds = sorted({r["kind"] for r in sel})
        cells = [f"{r['activity_threshold']:.2f}" for r in sel]
        lines.append(f"| {boundary} | " + " | ".join(cells) + f" | {', '.join(kinds)} |")
    return "\n".join(lines) + "\n"


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--n-beads", type=int, nargs="+", default=[32, 48, 64, 96, 128])
    p.add_argument("--fig-n", type=int, default=128, help="N of the Fig. 5 panels")
    p.add_argument("--boundaries", nargs="+", default=["free", "tethered", "clamped"])
    p.add_argument("--max-activity", type=float, default=1000.0)
    p.add_argument("--fig-max-activity", type=float, default=40.0)
    p.add_argument("--n-scan", type=int, default=41)
    p.add_argument("--quick", action="store_true", help="N = 16, 24 only (a smoke test)")
    args = p.parse_args()
    if args.quick:
        args.n_beads, args.fig_n, args.fig_max_activity = [16, 24], 24, 600.0
    OUT.mkdir(exist_ok=True)
    t0 = time.perf_counter()
    a_s, curves = figure(args.fig_n, args.fig_max_activity, OUT / "fig5_stability.png", 81)
    print(f"Fig. 5 panels (N = {args.fig_n}): {time.perf_counter() - t0:.0f} s", flush=True)
    rows = table(args.n_beads, args.boundaries, args.max_activity, args.n_scan)
    md = markdown(rows, args.n_beads, args.boundaries)
    (OUT / "fig5_thresholds.md").write_text(md)
    (OUT / "fig5_thresholds.json").write_text(
        json.dumps(
            {
                "parameters": PAPER,
                "activity_range": [0.0, args.max_activity],
                "thresholds": rows,
                "figure": {"n_beads": args.fig_n, "activity_numbers": a_s, "curves": curves},
                "jaxfil_version": jaxfil.__version__,
            },
            indent=1,
        )
    )
    print(md)
    print(f"wrote {OUT / 'fig5_stability.png'}, fig5_thresholds.json, fig5_thresholds.md")


if __name__ == "__main__":
    main()
