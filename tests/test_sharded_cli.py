"""``emps run --slabs N``: the run file of a run across slabs equals the
one-device run's (frames, body loads, probes), to round-off."""

import os
import subprocess
import sys

import numpy as np


def _cli_run(out, *extra):
    sets = [
        "numerics.l0=0.01",
        "numerics.dtype=float64",
        "time.t_end=0.03",
        "time.save_dt=0.005",
        "output.plot=false",
        "output.probes=[{point = [0.2, 0.05], name = 'mid'}]",
    ]
    args = [sys.executable, "-m", "emps_jax.cli", "run", "floating_box_2d", "--quiet"]
    args += [a for s in sets for a in ("--set", s)] + ["--out", str(out), *extra]
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    done = subprocess.run(args, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    return done.stdout


def test_emps_run_across_slabs_writes_the_same_run_file(tmp_path):
    from emps_jax import io

    _cli_run(tmp_path / "one")
    said = _cli_run(tmp_path / "two", "--slabs", "2")
    assert "2 slabs" in said
    runs = [io.Run.open(tmp_path / d / "run.h5") for d in ("one", "two")]
    try:
        one, two = runs
        assert one.n_frames == two.n_frames == 7
        for k in (0, 3, 6):
            a, b = one.frame(k), two.frame(k)
            np.testing.assert_allclose(b.x, a.x, rtol=0, atol=1e-12)
            np.testing.assert_allclose(b.n, a.n, rtol=0, atol=1e-9)
            np.testing.assert_array_equal(b.tag, a.tag)
            np.testing.assert_allclose(b.body_x, a.body_x, rtol=0, atol=1e-12)
            np.testing.assert_allclose(b.body_force, a.body_force, rtol=1e-9, atol=1e-9)
        pa, pb = one.probes, two.probes
        np.testing.assert_array_equal(pb["step"], pa["step"])
        np.testing.assert_allclose(pb["pressure"], pa["pressure"], rtol=1e-9, atol=1e-6)
        np.testing.assert_allclose(pb["force"], pa["force"], rtol=1e-9, atol=1e-9)
    finally:
        for r in runs:
            r.close()


def test_emps_run_refuses_no_slabs(tmp_path):
    from emps_jax import cli

    assert (
        cli.main(["run", "floating_box_2d", "--slabs", "0", "--out", str(tmp_path)])
        == 2
    )
