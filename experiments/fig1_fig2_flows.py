"""Paper Figs. 1 and 2: flows around single active spheres and around minimally active filaments.

(1) Fig. 1: streamlines of the three irreducible flows of a single sphere, over log10|v|:
    (a) a sphere pulled by a force, F0 G . F; (b) the minimal stresslet of a non-motile active
    sphere, F1 grad G : s; (c) the degenerate quadrupole of a motile sphere, lap G . q.
(2) Fig. 2: the flow (paper Eq. 22: potential forces plus active stresslets) around a free
    filament in three conformations, straight, symmetrically curved (a C-shaped circular arc)
    and antisymmetrically curved (an S: beads on y = A sin(2 pi x / lambda), consecutive beads
    exactly b0 apart, point-symmetric about the midpoint), for a contractile (s0 < 0, top row)
    and an extensile (s0 > 0, bottom row) filament, at the paper's parameters (a = 1, b0 = 4,
    k = 1, kbar = 0.4, eta = 1/6).

Writes `experiments/output/fig1_modes.png` and `experiments/output/fig2_filament_flows.png`.

    python experiments/fig1_fig2_flows.py [--n-beads 32] [--s0 0.3] [--grid 150] [--quick]
"""

import argparse
import pathlib
import time

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

import jaxfil
from jaxfil import plot_filament_flow, plot_single_sphere_modes

OUT = pathlib.Path(__file__).resolve().parent / "output"
PAPER = {"a": 1.0, "b0": 4.0, "k": 1.0, "kbar": 0.4, "eta": 1.0 / 6.0}


def level(positions):
    """The conformation centred on its bounding box, end-to-end vector along +x (rigid motion)."""
    r = np.asarray(positions, dtype=np.float64)
    end_to_end = r[-1] - r[0]
    angle = np.arctan2(end_to_end[1], end_to_end[0])
    c, s = np.cos(angle), np.sin(angle)
    r = r @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return r - 0.5 * (r.min(axis=0) + r.max(axis=0))


def s_shape(n, b0, wavelength, amplitude):
    """`n` beads on y = A sin(2 pi x / lambda), consecutive beads exactly `b0` apart.

    The curve is odd about the origin, and so is the chain: the middle bead sits at the origin
    (odd `n`) or the middle bond is centred on it (even `n`), and the other half is the mirror
    image through the origin of the half walked out along +x.
    """

    def curve(x):
        return np.array([x, amplitude * np.sin(2.0 * np.pi * x / wavelength), 0.0])

    def step(p, x_lo, distance):
        # |curve(x) - p| grows from below `distance` at x_lo to at least it at x_lo + distance.
        lo, hi = x_lo, x_lo + distance
        for _ in range(80):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if np.linalg.norm(curve(mid) - p) < distance else (lo, mid)
        return 0.5 * (lo + hi)

    x = 0.0 if n % 2 else step(np.zeros(3), 0.0, 0.5 * b0)
    half = [curve(x)]
    while len(half) < (n + 1) // 2:
        x = step(half[-1], x, b0)
        half.append(curve(x))
    half = np.array(half)
    rest = half[1:] if n % 2 else half
    return np.concatenate([-rest[::-1], half])


def conformations(n, b0):
    """Straight, C-shaped and S-shaped conformations of `n` beads, levelled and centred."""
    length = (n - 1) * b0
    wavelength = 0.88 * length  # one wavelength over the contour
    return {
        "straight": level(jaxfil.straight(n, b0)),
        "symmetric (C)": level(jaxfil.arc(n, b0, radius=length / 1.6)),
        "antisymmetric (S)": level(s_shape(n, b0, wavelength, 0.1 * wavelength)),
    }


def filament(n, s0):
    return jaxfil.ActiveFilament(
        n_beads=n,
        bead_radius=PAPER["a"],
        bond_length=PAPER["b0"],
        spring_constant=PAPER["k"],
        bending_rigidity=PAPER["kbar"],
        viscosity=PAPER["eta"],
        stresslet=s0,
    )


def figure_2(n, s0, grid, path):
    shapes = conformations(n, PAPER["b0"])
    extent = 1.3 * ((n - 1) * PAPER["b0"] + 2.0 * PAPER["a"])  # one square for all panels
    fig, axes = plt.subplots(2, 3, figsize=(16.0, 9.0), dpi=100)
    for row, (kind, sign) in zip(axes, (("contractile", -1.0), ("extensile", 1.0)), strict=True):
        model = filament(n, sign * s0)
        for ax, (name, positions) in zip(row, shapes.items(), strict=True):
            plot_filament_flow(
                model,
                positions,
                plane="xy",
                extent=extent,
                n=grid,
                ax=ax,
                title=f"{kind} (s0 = {sign * s0:+g}), {name}",
            )
    fig.suptitle(f"Flow around a free minimally active filament, N = {n} (paper Fig. 2)")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-beads", type=int, default=32, help="beads per filament (Fig. 2)")
    parser.add_argument("--s0", type=float, default=0.3, help="|s0| of the stresslet (Fig. 2)")
    parser.add_argument("--grid", type=int, default=150, help="grid points per side")
    parser.add_argument("--quick", action="store_true", help="coarse grid (60 per side)")
    parser.add_argument("--out", type=pathlib.Path, default=OUT, help="output folder")
    args = parser.parse_args(argv)
    grid = 60 if args.quick else args.grid
    args.out.mkdir(parents=True, exist_ok=True)

    start = time.perf_counter()
    fig = plot_single_sphere_modes(PAPER["a"], PAPER["eta"], n=grid)
    fig.savefig(args.out / "fig1_modes.png", dpi=100)
    plt.close(fig)
    print(f"fig1_modes.png written ({time.perf_counter() - start:.1f} s)")

    start = time.perf_counter()
    figure_2(args.n_beads, args.s0, grid, args.out / "fig2_filament_flows.png")
    print(f"fig2_filament_flows.png written ({time.perf_counter() - start:.1f} s)")


if __name__ == "__main__":
    main()
