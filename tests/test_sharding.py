"""Ensemble members sharded over several devices give the unsharded result.

Runs in a subprocess with `XLA_FLAGS=--xla_force_host_platform_device_count=2`, so that this
process's single CPU device is untouched.
"""

import os
import subprocess
import sys
import textwrap

SCRIPT = textwrap.dedent(
    """
    import diffrax
    import equinox as eqx
    import jax
    import numpy as np

    import jaxfil
    from jaxfil import _ensemble

    devices = jax.devices()
    assert len(devices) == 2, devices
    n = 6
    fils = [jaxfil.ActiveFilament(n_beads=n, stresslet=s0) for s0 in (0.0, 0.25, 0.5)]
    r0 = jaxfil.straight(n, perturbation=0.05, seed=1)
    kwargs = dict(n_saves=3, solver=diffrax.Tsit5(), rtol=1e-8, atol=1e-10)

    # 3 members over 2 devices: padded to 4, padding dropped
    plain = jaxfil.simulate_ensemble(fils, r0, 1.0, **kwargs)
    sharded = jaxfil.simulate_ensemble(fils, r0, 1.0, devices=devices, **kwargs)
    assert sharded.positions.shape == plain.positions.shape == (3, 3, n, 3)
    np.testing.assert_allclose(sharded.positions, plain.positions, rtol=0, atol=1e-13)

    # the work really is split: the batched output lives on both devices
    dynamic, static = eqx.partition(jaxfil.stack_filaments(fils + fils[-1:]), eqx.is_array)
    y0 = np.broadcast_to(np.asarray(r0), (4, n, 3))
    options = tuple(sorted(kwargs.items()))
    out = _ensemble._run_batch(static, 1.0, options, tuple(devices), dynamic, y0, None)
    assert len(out[1].sharding.device_set) == 2, out[1].sharding
    print("SHARDING-OK")
    """
)


def test_sharded_ensemble_equals_unsharded_on_two_cpu_devices():
    env = dict(os.environ)
    env["XLA_FLAGS"] = (
        env.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2"
    ).strip()
    env["JAX_PLATFORMS"] = "cpu"
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, timeout=600
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "SHARDING-OK" in proc.stdout
