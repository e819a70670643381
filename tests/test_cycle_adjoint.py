"""The two routes behind `limit_cycle`'s parameter derivatives: the flow's parameter tangents
by replaying a recorded solve (`_record`, `_replay_tangents`) and by the forced variational
equation (`_flow_parameter_tangents`) agree with forward-mode derivatives of the adaptive
solve (their transposes, the reverse passes, are checked through `limit_cycle` on the
Stuart-Landau orbit in `test_limit_cycle.py`)."""

import jax
import jax.numpy as jnp
import numpy as np

import jaxfil
from jaxfil._integrate import default_solver
from jaxfil._limit_cycle import _flow, _flow_parameter_tangents, _record, _replay_tangents

RTOL, ATOL = 1e-9, 1e-11


def test_replayed_parameter_tangents_match_forward_mode_through_the_adaptive_solve():
    n = 8
    fil = jaxfil.ActiveFilament(n_beads=n, stresslet=0.01, boundary="tethered")
    x0 = jaxfil.straight(n, perturbation=0.5, seed=1)
    horizon, grid = 300.0, (0.25, 0.5, 1.0)
    solver = default_solver()
    values = [jnp.full(n, fil.stresslet), jnp.linspace(0.3, 0.5, n)]

    def system_of(v):
        return jaxfil.with_parameters(fil, stresslet=v[0], bending_rigidity=v[1])

    record = _record(system_of(values), x0, horizon, RTOL, ATOL, 4096, solver, grid)
    rng = np.random.default_rng(0)
    d_values = [jnp.asarray(rng.normal(size=n)) * 1e-3, jnp.asarray(rng.normal(size=n)) * 0.1]

    def replay(dv):
        return _replay_tangents(system_of, values, dv, record, solver, RTOL, ATOL)

    got = replay(d_values)  # (3, N, 3)
    _, want = jax.jvp(
        lambda v: _flow(system_of(v), x0, horizon, RTOL, ATOL, 4096, solver, grid),
        (values,),
        (d_values,),
    )
    # the replay freezes the steps; forward mode also differentiates the step-size controller:
    # the same derivative to the solve's tolerance
    scale = float(jnp.max(jnp.abs(want)))
    assert scale > 1e-3
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-7 * scale)
    # the forced variational equation: the matrix dphi/dp (2N columns) on Rodas5P's steps
    sens = _flow_parameter_tangents(system_of, values, x0, horizon, RTOL, ATOL, 4096, grid)
    assert sens.shape == (3, 3 * n, 2 * n)
    flat = jnp.concatenate([d.ravel() for d in d_values])
    np.testing.assert_allclose((sens @ flat).reshape(want.shape), want, rtol=0, atol=1e-7 * scale)
