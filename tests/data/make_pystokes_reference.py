"""Generate tests/data/pystokes_2_3_2_reference.npz from PyStokes 2.3.2.

This script documents how the reference data were produced.  It is NOT
imported by the test suite (the tests only load the .npz), so PyStokes need
not be installed to run the tests.

How it was run:
    python3 -m venv /work/pystokes-venv
    . /work/pystokes-venv/bin/activate
    pip install numpy scipy cython setuptools wheel
    pip install --no-build-isolation pystokes==2.3.2
    python tests/data/make_pystokes_reference.py

PyStokes conventions (read from pystokes/unbounded.pyx, 2.3.2):
  * Positions / vectors are flat length-3N arrays [x1..xN, y1..yN, z1..zN],
    i.e. flat = X.T.ravel() for X of shape (N, 3).  Field points likewise
    (length 3P, with P = Flow(gridpoints=P)).
  * The 2s tensor S is a flat length-5N array
        S[0:N]=Sxx, S[N:2N]=Syy, S[2N:3N]=Sxy, S[3N:4N]=Sxz, S[4N:5N]=Syz,
    with Szz = -(Sxx+Syy) implied (symmetric traceless);
    same packing as pystokes.utils.irreducibleTensors(2, p).
  * All methods ACCUMULATE into the output array (+=); we pass zeros.
  * Flow.flowField* skip sources closer than maskR (default 1.0, absolute
    length) to a field point; our field points are > 3 radii away.
"""
import numpy as np
import pystokes

assert pystokes.__version__ == "2.3.2", pystokes.__version__

N = 7
P = 20
SEED = 20240607


def flat(X):
    """(N,3) -> PyStokes flat [x.., y.., z..]."""
    return np.ascontiguousarray(np.asarray(X, dtype=np.float64).T.ravel())


def unflat(v):
    """PyStokes flat length-3N -> (N,3)."""
    return np.asarray(v).reshape(3, -1).T.copy()


def pack_S(S):
    """(N,3,3) symmetric traceless -> PyStokes 5N packing."""
    return np.ascontiguousarray(
        np.concatenate([S[:, 0, 0], S[:, 1, 1], S[:, 0, 1], S[:, 0, 2], S[:, 1, 2]])
    )


def random_positions(rng, n, b, min_sep, box):
    pts = []
    while len(pts) < n:
        x = rng.uniform(-box, box, size=3)
        if all(np.linalg.norm(x - p) > min_sep for p in pts):
            pts.append(x)
    return np.array(pts)


def random_field_points(rng, R, b, p, min_dist, box):
    pts = []
    while len(pts) < p:
        x = rng.uniform(-box, box, size=3)
        if np.min(np.linalg.norm(R - x, axis=1)) > min_dist:
            pts.append(x)
    return np.array(pts)


def random_sym_traceless(rng, n):
    A = rng.normal(size=(n, 3, 3))
    S = 0.5 * (A + np.swapaxes(A, 1, 2))
    tr = np.trace(S, axis1=1, axis2=2)
    S = S - tr[:, None, None] * np.eye(3) / 3.0
    return S


def run_config(rng, b, eta):
    box = 6.0 * b
    R = random_positions(rng, N, b, min_sep=3.0 * b, box=box)  # > 2.5 b as required
    F = rng.normal(size=(N, 3))
    T = rng.normal(size=(N, 3))
    S = random_sym_traceless(rng, N)
    D = rng.normal(size=(N, 3))
    RT = random_field_points(rng, R, b, P, min_dist=3.0 * b * 1.05, box=box + 3 * b)

    r, Ff, Tf, Sf, Df, rt = flat(R), flat(F), flat(T), pack_S(S), flat(D), flat(RT)
    # sanity: packing round-trips
    assert np.allclose(Sf[4 * N:], S[:, 1, 2])

    rbm = pystokes.unbounded.Rbm(radius=b, particles=N, viscosity=eta)
    flow = pystokes.unbounded.Flow(radius=b, particles=N, viscosity=eta, gridpoints=P)

    out = {}

    def call_rbm(name, arg):
        v = np.zeros(3 * N)
        getattr(rbm, name)(v, r, arg)
        out[name] = unflat(v)

    def call_flow(name, arg):
        vv = np.zeros(3 * P)
        getattr(flow, name)(vv, rt, r, arg)
        out[name] = unflat(vv)

    call_rbm("mobilityTT", Ff)
    call_rbm("mobilityTR", Tf)
    call_rbm("mobilityRT", Ff)
    call_rbm("mobilityRR", Tf)
    call_rbm("propulsionT2s", Sf)
    call_rbm("propulsionR2s", Sf)
    call_rbm("propulsionT3t", Df)
    call_flow("flowField1s", Ff)
    call_flow("flowField2a", Tf)  # extra: rotlet flow (note its sign)
    call_flow("flowField2s", Sf)
    call_flow("flowField3t", Df)

    # accumulation check: calling twice on the same array doubles it
    v = np.zeros(3 * N)
    rbm.mobilityTT(v, r, Ff)
    rbm.mobilityTT(v, r, Ff)
    assert np.allclose(unflat(v), 2 * out["mobilityTT"])

    # Flow evaluated at bead n due to all the other beads (for sign/prefactor
    # comparisons with propulsion*).  One bead at a time as a single field point.
    def flow_at_beads(name, arg_nat, packer):
        res = np.zeros((N, 3))
        for n in range(N):
            others = [m for m in range(N) if m != n]
            fl = pystokes.unbounded.Flow(radius=b, particles=N - 1, viscosity=eta, gridpoints=1)
            vv = np.zeros(3)
            getattr(fl, name)(vv, flat(R[n:n + 1]), flat(R[others]), packer(arg_nat[others]))
            res[n] = vv
        return res

    out["flowField2s_at_beads"] = flow_at_beads("flowField2s", S, pack_S)
    out["flowField3t_at_beads"] = flow_at_beads("flowField3t", D, flat)
    out["flowField1s_at_beads"] = flow_at_beads("flowField1s", F, flat)

    data = dict(
        positions=R, radius=np.float64(b), eta=np.float64(eta),
        field_points=RT,
        F=F, T=T, S=S, D=D,
        positions_flat=r, field_points_flat=rt,
        F_flat=Ff, T_flat=Tf, S_packed=Sf, D_flat=Df,
    )
    data.update(out)
    return data


NOTES = """PyStokes 2.3.2 (pystokes.unbounded) reference data, generated by
tests/data/make_pystokes_reference.py (numpy seed %d).
Keys cfgK_* for K in {0,1}: cfg0 radius=1.0 eta=1/6; cfg1 radius=1.3 eta=0.7. N=%d beads, P=%d field points.
Natural inputs: positions (N,3), F (N,3), T (N,3), S (N,3,3) symmetric traceless, D (N,3), field_points (P,3).
Flat inputs actually passed: *_flat = X.T.ravel() = [x1..xN, y1..yN, z1..zN] (length 3N / 3P).
S_packed (length 5N): [Sxx(1..N), Syy(1..N), Sxy(1..N), Sxz(1..N), Syz(1..N)]; Szz = -(Sxx+Syy) implied.
  i.e. S_packed = concat(S[:,0,0], S[:,1,1], S[:,0,1], S[:,0,2], S[:,1,2]).
Outputs (N,3) or (P,3), unflattened: Rbm.mobilityTT(v,r,F), mobilityTR(v,r,T), mobilityRT(o,r,F),
  mobilityRR(o,r,T), propulsionT2s(v,r,S), propulsionR2s(o,r,S), propulsionT3t(v,r,D);
  Flow.flowField1s(vv,rt,r,F), flowField2a(vv,rt,r,T), flowField2s(vv,rt,r,S), flowField3t(vv,rt,r,D).
All methods accumulate (+=) into the output; zeros were passed. Self terms: mobilityTT adds F/(6 pi eta b),
  mobilityRR adds T/(8 pi eta b^3); others have no self term.
flowFieldXX_at_beads (N,3): Flow evaluated at bead n's centre from the other N-1 beads only.
Prefactors in source (PI=3.14159265359 literal, r = r_i - r_j):
  propulsionT2s: -(28 b^2/24) * [3 r (r.S.r)/r^5 (1 - (8b^2/3)/r^2) + (6/5)(8b^2/3) (S.r)/r^5]   (no eta)
  flowField2s:   +(28 b^3/24) * [3 r (r.S.r)/r^5 (1 - b^2/r^2)      + (6/5) b^2 (S.r)/r^5]        (no eta)
  propulsionR2s: -(28 b^2/24) * 3 ((S.r) x r)/r^5   (no eta)
  propulsionT3t: -(b^3/5)  * (D - 3 (D.rhat) rhat)/r^3   (no eta)
  flowField3t:   -(b^5/10) * (D - 3 (D.rhat) rhat)/r^3   (no eta)
  mobilityTR: +(T x r)/(8 pi eta r^3); flowField2a: +(r x T)/(8 pi eta r^3) (opposite sign!).
  mobilityTT: RPY, (1/(8 pi eta r))[(1+2b^2/(3r^2)) I + (1-2b^2/r^2) rhat rhat]; flowField1s uses b^2/3 in place of 2b^2/3.
  mobilityRT: (F x r)/(8 pi eta r^3); mobilityRR: (3 rhat rhat - I).T/(16 pi eta r^3).
Observed: flowField2s has the OPPOSITE sign of propulsionT2s and b^3 instead of b^2 (Faxen factor b^2/10 vs 4b^2/15);
  flowField3t_at_beads = propulsionT3t * (b^2/2)  (factor 1/2 at b=1).
""" % (SEED, N, P)


def main():
    import os
    rng = np.random.default_rng(SEED)
    np.random.seed(SEED)
    arrays = {}
    for k, (b, eta) in enumerate([(1.0, 1.0 / 6.0), (1.3, 0.7)]):
        d = run_config(rng, b, eta)
        for key, val in d.items():
            arrays["cfg%d_%s" % (k, key)] = np.asarray(val)
    arrays["notes"] = np.array(NOTES)
    arrays["pystokes_version"] = np.array(pystokes.__version__)
    here = os.path.dirname(os.path.abspath(__file__))
    path = os.path.join(here, "pystokes_2_3_2_reference.npz")
    np.savez(path, **arrays)
    print("wrote", path, len(arrays), "keys")


if __name__ == "__main__":
    main()
