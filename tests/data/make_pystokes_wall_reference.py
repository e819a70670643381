"""Generate tests/data/pystokes_2_3_2_wall_reference.npz from PyStokes 2.3.2 `wallBounded`.

Documents how the reference data were produced; the tests only load the .npz. Run as for
`make_pystokes_reference.py` (PyStokes 2.3.2 in its own venv), then
    python tests/data/make_pystokes_wall_reference.py

Same flat packing as `make_pystokes_reference.py` ([x..., y..., z...], the 2s tensor as
[Sxx, Syy, Sxy, Sxz, Syz]); the wall is z = 0 in PyStokes too. Spheres at heights 2.5 b to
12 b, at least 3 b apart; field points at least 3.15 b from every sphere, some on z = 0.
Keys `single_*`: every method on one sphere (b = 1.3, eta = 0.7, height 3.1), one column per
unit source (the 2s columns in the packing order): the self terms.
"""

import numpy as np
import pystokes

# the packing helpers of the unbounded reference script, beside this one
from make_pystokes_reference import flat, pack_S, random_sym_traceless, unflat

assert pystokes.__version__ == "2.3.2", pystokes.__version__

N = 7
P = 20
SEED = 20261221


def random_positions(rng, n, b, min_sep, box):
    pts = []
    while len(pts) < n:
        x = np.r_[rng.uniform(-box, box, size=2), rng.uniform(2.5 * b, 12.0 * b)]
        if all(np.linalg.norm(x - p) > min_sep for p in pts):
            pts.append(x)
    return np.array(pts)


def random_field_points(rng, R, b, p, min_dist, box):
    pts = []
    while len(pts) < p:
        z = 0.0 if len(pts) < 4 else rng.uniform(0.0, 15.0 * b)
        x = np.r_[rng.uniform(-box, box, size=2), z]
        if np.min(np.linalg.norm(R - x, axis=1)) > min_dist:
            pts.append(x)
    return np.array(pts)


def run_config(rng, b, eta):
    box = 6.0 * b
    R = random_positions(rng, N, b, 3.0 * b, box)
    F, T, D = (rng.normal(size=(N, 3)) for _ in range(3))
    S = random_sym_traceless(rng, N)
    RT = random_field_points(rng, R, b, P, 3.15 * b, box + 3 * b)
    r, rt = flat(R), flat(RT)
    rbm = pystokes.wallBounded.Rbm(radius=b, particles=N, viscosity=eta)
    flow = pystokes.wallBounded.Flow(radius=b, particles=N, viscosity=eta, gridpoints=P)
    out = {}
    for name, arg in [
        ("mobilityTT", flat(F)),
        ("mobilityTR", flat(T)),
        ("mobilityRT", flat(F)),
        ("mobilityRR", flat(T)),
        ("propulsionT2s", pack_S(S)),
        ("propulsionR2s", pack_S(S)),
        ("propulsionT3t", flat(D)),
    ]:
        v = np.zeros(3 * N)
        getattr(rbm, name)(v, r, arg)
        out[name] = unflat(v)
    for name, arg in [
        ("flowField1s", flat(F)),
        ("flowField2s", pack_S(S)),
        ("flowField3t", flat(D)),
    ]:
        vv = np.zeros(3 * P)
        getattr(flow, name)(vv, rt, r, arg)
        out[name] = unflat(vv)
    data = dict(positions=R, radius=np.float64(b), eta=np.float64(eta), field_points=RT)
    data.update(F=F, T=T, S=S, D=D)
    data.update(out)
    return data


def single_sphere(b, eta, height):
    """Every method on one sphere at `height`, for each unit source (columns): the self terms."""
    rbm = pystokes.wallBounded.Rbm(radius=b, particles=1, viscosity=eta)
    r = np.array([0.0, 0.0, height])
    out = {}
    for name, width in [
        ("mobilityTT", 3),
        ("mobilityTR", 3),
        ("mobilityRT", 3),
        ("mobilityRR", 3),
        ("propulsionT2s", 5),
        ("propulsionT3t", 3),
    ]:
        m = np.zeros((3, width))
        for j in range(width):
            e = np.zeros(width)
            e[j] = 1.0
            v = np.zeros(3)
            getattr(rbm, name)(v, r, e)
            m[:, j] = v
        out[name] = m
    return out


def main():
    import os

    rng = np.random.default_rng(SEED)
    arrays = {}
    for key, val in single_sphere(1.3, 0.7, 3.1).items():
        arrays[f"single_{key}"] = val
    arrays["single_height"] = np.float64(3.1)
    arrays["single_radius"] = np.float64(1.3)
    arrays["single_eta"] = np.float64(0.7)
    for k, (b, eta) in enumerate([(1.0, 1.0 / 6.0), (1.3, 0.7)]):
        for key, val in run_config(rng, b, eta).items():
            arrays[f"cfg{k}_{key}"] = np.asarray(val)
    arrays["pystokes_version"] = np.array(pystokes.__version__)
    path = os.path.join(
        os.path.dirname(os.path.abspath(__file__)), "pystokes_2_3_2_wall_reference.npz"
    )
    np.savez(path, **arrays)
    print("wrote", path, len(arrays), "keys")


if __name__ == "__main__":
    main()
