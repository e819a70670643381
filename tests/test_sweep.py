"""`jaxfil sweep`: members as ordinary runs on local workers or a Dask cluster, a resumable index,
continuation of unsettled members, failures kept to their member, and the state diagram."""

import hashlib
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import jaxfil

# two keys, four members: N = 5 runs of a few hundred time units (seconds each once compiled)
BASE = {
    "filament": {"n_beads": 5},
    "initial": {"perturbation": 0.05, "seed": 2},
    "run": {"t_final": 300.0, "n_saves": 21, "chunks": 4},
}
GRID = {"activity.activity_number": [0.0, 40.0], "filament.bending_rigidity": [0.4, 0.8]}


def _sweep(output, **extra):
    return {**BASE, "sweep": {"output": str(output), "grid": GRID, **extra}}


def _sha(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_sweep_files_are_checked_and_members_named():
    with pytest.raises(ValueError, match=r"needs a `\[sweep\]` table"):
        jaxfil.load_sweep(dict(BASE))
    with pytest.raises(ValueError, match="unknown key.*sweep.grdi"):
        jaxfil.load_sweep({**BASE, "sweep": {"grdi": GRID}})
    with pytest.raises(ValueError, match="no members"):
        jaxfil.load_sweep({**BASE, "sweep": {}})
    with pytest.raises(ValueError, match="unknown configuration key `filament.n_bead`"):
        jaxfil.load_sweep({**BASE, "sweep": {"grid": {"filament.n_bead": [4, 5]}}})
    with pytest.raises(ValueError, match="`sweep.grid.filament.n_beads` must be a non-empty"):
        jaxfil.load_sweep({**BASE, "sweep": {"grid": {"filament.n_beads": 5}}})
    with pytest.raises(ValueError, match="cannot be swept"):
        jaxfil.load_sweep({**BASE, "sweep": {"grid": {"output.path": ["a.h5", "b.h5"]}}})
    with pytest.raises(ValueError, match=r"`sweep.window` must be in \(0, 1\)"):
        jaxfil.load_sweep(_sweep("x", window=1.5))
    with pytest.raises(ValueError, match="`sweep.e_folds` and `sweep.t_min` together"):
        jaxfil.load_sweep(_sweep("x", e_folds=40.0))
    # a member that is not a valid run is named with its parameters
    bad = {**BASE, "sweep": {"grid": {"filament.bending_rigidity": [0.4, -1.0]}}}
    with pytest.raises(ValueError, match=r"member \(filament.bending_rigidity = -1.0\).*> 0"):
        jaxfil.sweep_members(jaxfil.load_sweep(bad))
    # names: the swept keys by default (TOML's nested tables read as dotted keys), a template
    nested = {**BASE, "sweep": {"grid": {"activity": {"activity_number": [0.0, 40.0]}}}}
    names = [m["name"] for m in jaxfil.sweep_members(jaxfil.load_sweep(nested))]
    assert names == ["activity_number-0", "activity_number-40"]
    members = jaxfil.sweep_members(
        jaxfil.load_sweep(
            _sweep(
                "x",
                name="{filament.boundary}_k{filament.bending_rigidity:g}"
                "_A{activity.activity_number:g}",
            )
        )  # fmt: skip
    )
    assert [m["name"] for m in members] == ["free_k0.4_A0", "free_k0.8_A0", "free_k0.4_A40",
                                           "free_k0.8_A40"]  # fmt: skip
    assert members[3]["config"]["filament"]["bending_rigidity"] == 0.8
    assert members[3]["config"]["activity"]["activity_number"] == 40.0
    with pytest.raises(ValueError, match="have the same name"):
        jaxfil.sweep_members(jaxfil.load_sweep(_sweep("x", name="{filament.boundary}")))


@pytest.mark.optimized
def test_a_sweep_killed_and_resumed_locally_gives_what_a_dask_cluster_gives(tmp_path):
    """A two-key sweep (activity x rigidity) by `jaxfil sweep` on local workers, SIGKILLed as
    soon as one member is complete and resumed; then the same members, a failing one and a
    longer one whose worker is killed halfway, on a `distributed.LocalCluster`."""
    distributed = pytest.importorskip("distributed")
    toml = tmp_path / "sweep.toml"
    grid = ", ".join(f'"{k}" = {json.dumps(v)}' for k, v in GRID.items())
    toml.write_text(
        "[filament]\nn_beads = 5\n[initial]\nperturbation = 0.05\nseed = 2\n"
        "[run]\nt_final = 300.0\nn_saves = 81\nchunks = 16\n"
        f'[sweep]\noutput = "{tmp_path / "local"}"\ngrid = {{ {grid} }}\n'
    )
    local = tmp_path / "local"
    index = local / "sweep.json"
    proc = subprocess.Popen(
        [sys.executable, "-m", "jaxfil", "sweep", str(toml), "--workers", "1", "-q"],
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    done = []
    deadline = time.monotonic() + 240
    while not done and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.2)
        try:
            members = json.loads(index.read_text())["members"]
        except (FileNotFoundError, json.JSONDecodeError):
            continue
        done = [m["name"] for m in members if m["status"] == "complete"]
    assert proc.poll() is None, proc.stderr.read().decode()
    os.kill(proc.pid, signal.SIGKILL)  # the sweep only: its worker must notice and exit
    proc.wait()
    for _ in range(100):
        try:
            os.killpg(proc.pid, 0)  # any process of the sweep's group still alive?
        except ProcessLookupError:
            break
        time.sleep(0.1)
    else:
        os.killpg(proc.pid, signal.SIGKILL)
        raise AssertionError("a worker outlived the killed sweep")
    assert done, "no member finished before the deadline"
    hashes = {name: _sha(local / f"{name}.h5") for name in done}
    before = {m["name"]: m for m in json.loads(index.read_text())["members"]}
    assert sum(m["status"] == "complete" for m in before.values()) < 4  # killed mid-sweep
    with pytest.raises(ValueError, match="already holds a sweep"):
        jaxfil.sweep(toml, workers=1)
    result = subprocess.run(
        [sys.executable, "-m", "jaxfil", "sweep", str(toml), "--resume", "--workers", "2",
         "--plot"],
        capture_output=True,
        text=True,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert "members already complete" in result.stderr
    after = jaxfil.read_sweep(local)
    assert after["keys"] == ["activity.activity_number", "filament.bending_rigidity"]
    assert all(m["status"] == "complete" and m["settled"] for m in after["members"])
    assert {m["state"] for m in after["members"]} <= set(jaxfil.STATES)
    for name, digest in hashes.items():
        assert _sha(local / f"{name}.h5") == digest  # not run again
        assert next(m for m in after["members"] if m["name"] == name) == before[name]
    for png in ("state_diagram.png", "conformations.png"):
        assert (local / png).stat().st_size > 10_000

    # the cluster: the same members, one that fails (its initial file is missing: recorded,
    # the others go on) and one whose worker dies after 20 of its 81 frames (the scheduler
    # starts it again on another worker, where it resumes from the chunks on disk)
    failing = {"activity.activity_number": 10.0, "initial.positions_file": str(tmp_path / "no.npy")}
    slow = {"run.t_final": 6000.0, "run.n_saves": 81, "run.chunks": 40}
    base = {**BASE, "run": {"t_final": 300.0, "n_saves": 81, "chunks": 16}}
    source = {**base, "sweep": {"output": str(tmp_path / "dask"), "grid": GRID,
                                "points": [failing, slow]}}  # fmt: skip
    lines = []
    marker = tmp_path / "killed"

    def kill_this_worker_after_20_frames_of_the_slow_member():
        # run in each worker process: the chunk writer kills its own process once the slow
        # member has more than 20 frames on disk, the first time only (`marker`); a worker lost
        # at a known point of the member, not a race between a watcher and a fast solve
        import jaxfil._run

        write = jaxfil._run.append

        def append(path, *args, **kwargs):
            write(path, *args, **kwargs)
            if "t_final-6000" in str(path) and not marker.exists():
                if len(jaxfil.read_run(path).t) > 20:
                    marker.write_text(str(os.getpid()))
                    os.kill(os.getpid(), signal.SIGKILL)

        jaxfil._run.append = append
        return os.getpid()

    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        with distributed.Client(cluster.scheduler_address) as client:
            pids = set(client.run(kill_this_worker_after_20_frames_of_the_slow_member).values())
            remote = jaxfil.sweep(source, scheduler=cluster.scheduler_address, log=lines.append)
            assert marker.exists(), "the slow member's worker was not killed"
            killed = int(marker.read_text())
            assert killed in pids and killed not in set(client.run(os.getpid).values())
    assert len(lines) == 6
    by_name = {m["name"]: m for m in remote["members"]}
    bad = by_name.pop("activity_number-10_positions_file-no.npy")
    assert bad["status"] == "failed" and "no.npy" in bad["error"]
    again = by_name.pop("t_final-6000_n_saves-81_chunks-40")
    assert again["status"] == "complete" and again["t_final"] == 6000.0
    assert again["resumed"] and again["resumed"][0]["frames_on_disk"] > 20
    assert jaxfil.read_sweep(tmp_path / "dask")["members"] == remote["members"]
    for m in after["members"]:
        assert by_name[m["name"]]["status"] == "complete"
        assert by_name[m["name"]]["state"] == m["state"]
        t_a, r_a, _ = jaxfil.read_member(local, m["name"])
        t_b, r_b, _ = jaxfil.read_member(tmp_path / "dask", m["name"])
        np.testing.assert_array_equal(t_a, t_b)
        np.testing.assert_allclose(r_a, r_b, rtol=0, atol=1e-12)


def test_an_unsettled_member_is_continued_from_its_last_frame(tmp_path):
    """A passive filament relaxing from an arc is still changing shape (aperiodic) at its end:
    it is continued, as long again, up to `t_max`, each continuation its own run file that
    starts at its parent's last frame."""
    source = {
        "filament": {"n_beads": 5},
        "initial": {"shape": "arc", "radius": 12.0},
        "run": {"t_final": 150.0, "n_saves": 21, "chunks": 4},
        "sweep": {"output": str(tmp_path), "t_max": 300.0, "points": [{"filament.n_beads": 5}]},
    }
    (m,) = jaxfil.sweep(source, workers=1)["members"]
    assert m["status"] == "complete", m["error"]
    assert m["segments"] == 2 and m["t_final"] == 300.0
    first = jaxfil.read_run(tmp_path / "n_beads-5.h5")
    cont = jaxfil.read_run(tmp_path / "n_beads-5.cont1.h5")
    np.testing.assert_array_equal(cont.positions[0], first.positions[-1])
    t, r, totals = jaxfil.read_member(tmp_path, "n_beads-5")
    assert np.all(np.diff(t) > 0) and t[-1] == 300.0 and len(t) == 41 and totals["segments"] == 2
    np.testing.assert_array_equal(r[20:], cont.positions)


def test_the_sweep_command_reports_bad_input(tmp_path, capsys):
    from jaxfil._cli import main

    assert main(["sweep", str(tmp_path / "none.toml")]) == 2
    assert "sweep file" in capsys.readouterr().err
    toml = tmp_path / "s.toml"
    toml.write_text(
        f'[sweep]\noutput = "{tmp_path / "out"}"\ngrid = {{ "filament.n_beads" = [5] }}\n'
    )
    assert main(["sweep", str(toml), "--workers", "0"]) == 2
    assert "--workers must be >= 1" in capsys.readouterr().err
    assert main(["sweep", str(toml), "--plot-only"]) == 2
    assert "no sweep index" in capsys.readouterr().err
