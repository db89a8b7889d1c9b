"""HDF5 run files and the emps command, on a tiny dam break."""

import subprocess
import sys

import h5py
import numpy as np
import pytest

from emps_jax import cli, commands, io

TINY = [
    "numerics.l0=0.005715",
    "time.save_dt=0.01",
    "time.frames_per_chunk=2",
    "scene.tank=[0.3429, 0.1715]",
    "output.plot=false",
]


def emps(*args):
    return cli.main(list(args))


def sets(extra=()):
    out = []
    for s in TINY + list(extra):
        out += ["--set", s]
    return out


# two sensors of either kind inside the water column, sampled at every step
PROBE = [
    "output.probes=[{point = [0.02, 0.02], name = 'inside'}, "
    "{point = [0.02, 0.02], name = 'inside_fluid', kind = 'shepard'}]",
    "output.probe_dt=1e-9",
]


def test_run_file_layout_and_restart(tmp_path, capsys):
    assert (
        emps(
            "run",
            "dam_break_2d",
            "--out",
            str(tmp_path / "a"),
            "--quiet",
            *sets(["time.t_end=0.04", *PROBE]),
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "run.h5" in out and "particle-steps/s" in out
    path = tmp_path / "a" / "run.h5"
    with h5py.File(path) as f:
        assert f.attrs["dim"] == 2 and f.attrs["l0"] == pytest.approx(0.005715)
        assert "[numerics]" in f.attrs["config"]
        n = f.attrs["n_particles"]
        assert f["particles/tag"].shape == (n,)
        assert list(f["particles/tag"].attrs["names"][:3]) == ["fluid", "wall", "dummy"]
        assert f["frames/x"].shape == (5, n, 2) and f["frames/p"].shape == (5, n)
        np.testing.assert_allclose(
            f["frames/t"][:], [0, 0.01, 0.02, 0.03, 0.04], atol=1e-12
        )
        whole = f["frames/x"][-1]
    with io.Run.open(path) as run:
        probes, dt, steps = run.probes, run.dt, run.last_step
        height = run.config.scene.fluid[0].max[1]
    # every step recorded (probe_dt below dt), each at its own time
    assert probes["names"] == ["inside", "inside_fluid"] and probes["every"] == 1
    assert probes["kinds"] == ["mean", "shepard"]
    np.testing.assert_array_equal(probes["step"], np.arange(1, steps + 1))
    np.testing.assert_allclose(probes["t"], probes["step"] * dt, rtol=1e-12)
    assert probes["pressure"].shape == (steps, 2)
    # still water at first: close to rho g (H - z) at the sensors
    still = 1000.0 * 9.81 * (height - 0.02)
    for k in range(2):
        assert probes["pressure"][:10, k].mean() == pytest.approx(still, rel=0.25)
    # the two kinds weigh the particles differently: not the same reading
    assert not np.allclose(probes["pressure"][:, 0], probes["pressure"][:, 1])

    # run half, restart from the file, and land where the whole run did
    assert (
        emps(
            "run",
            "dam_break_2d",
            "--out",
            str(tmp_path / "b"),
            "--quiet",
            *sets(["time.t_end=0.02", *PROBE]),
        )
        == 0
    )
    half = tmp_path / "b" / "run.h5"
    before = half.read_bytes()
    # --restart with --out continues into a copy and leaves RUN.h5 as it was
    go_on = ["run", "--restart", str(half), "--out", str(tmp_path / "c"), "--quiet"]
    assert emps(*go_on, "--set", "time.t_end=0.04") == 0
    assert half.read_bytes() == before
    continued = tmp_path / "c" / "run.h5"
    with h5py.File(continued) as f:
        np.testing.assert_allclose(
            f["frames/t"][:], [0, 0.01, 0.02, 0.03, 0.04], atol=1e-12
        )
        np.testing.assert_allclose(f["frames/x"][-1], whole, rtol=0, atol=1e-10)
    with io.Run.open(continued) as run:  # the restart appended its probe samples
        np.testing.assert_array_equal(run.probes["step"], probes["step"])
        np.testing.assert_allclose(
            run.probes["pressure"], probes["pressure"], rtol=0, atol=1e-6
        )
    # a second --restart into the same DIR would overwrite that run: refused
    assert emps(*go_on) == 2
    assert "already exists" in capsys.readouterr().err
    capsys.readouterr()
    assert emps("info", str(continued)) == 0
    info = capsys.readouterr().out
    assert "case dam_break_2d" in info and "scheme paper" in info
    assert "frames: 5, t = 0 to 0.04 s" in info
    assert (
        f"probes: {steps} samples of 1 step(s)" in info
        and "inside_fluid (shepard)" in info
    )


def test_restart_target(tmp_path):
    """Without --out the run file itself is continued; --out names a copy."""
    run = tmp_path / "run.h5"
    run.write_bytes(b"frames")
    assert commands.continued_file(run, None) == run
    assert commands.continued_file(run, tmp_path) == run  # OUT/run.h5 is it
    copy = commands.continued_file(run, tmp_path / "d")
    assert copy == tmp_path / "d" / "run.h5" and copy.read_bytes() == b"frames"


def test_unstable_run_keeps_frames_and_exits_nonzero(tmp_path, capsys):
    code = emps(
        "run",
        "dam_break_2d",
        "--out",
        str(tmp_path),
        "--quiet",
        *sets(
            ["numerics.dt=0.002", "numerics.allow_unstable_dt=true", "time.t_end=0.3"]
        ),
    )
    assert code == 3
    err = capsys.readouterr().err
    assert "run stopped at t =" in err and "frames up to the error are kept" in err
    with h5py.File(
        tmp_path / "run.h5"
    ) as f:  # readable, with the frame before the error
        assert f["frames/t"].shape[0] >= 1
        assert np.isfinite(f["frames/x"][:]).all()


def test_cli_rejects_bad_input(tmp_path, capsys):
    assert emps("run", "dam_break_2d", "--set", "numerics.l00=1") == 2
    assert "unknown key numerics.l00" in capsys.readouterr().err
    assert emps("run", "no_such_case") == 2
    assert "built-in cases" in capsys.readouterr().err
    assert emps("run", "--restart", str(tmp_path / "missing.h5")) == 2
    assert "no such run file" in capsys.readouterr().err
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["x"] = 1
    with pytest.raises(io.RunFileError, match="not an emps-jax run"):
        io.open_run(other)
    assert emps("cases") == 0
    assert "dam_break_2d" in capsys.readouterr().out


# the command's configuration errors, in a fresh interpreter that must not
# have imported JAX by the time it answers (so it answers at once)
_NO_JAX = """
import sys
from emps_jax import cli
rc = cli.main(sys.argv[1:])
assert "jax" not in sys.modules, "JAX was imported before the error"
sys.exit(rc)
"""


@pytest.mark.parametrize(
    "argv, words",
    [
        (["run", "dam_break_2d", "--set", "numerics.bogus=1"], ["numerics.bogus"]),
        (["run", "BROKEN"], ["BROKEN", "line 2, column 5"]),
        (["run", "--restart", "MISSING"], ["no such run file", "MISSING"]),
    ],
)
def test_configuration_errors_come_before_jax(tmp_path, argv, words):
    broken = tmp_path / "broken.toml"
    broken.write_text("[scene]\nx = \n")
    subs = {"BROKEN": str(broken), "MISSING": str(tmp_path / "missing.h5")}
    argv = [subs.get(a, a) for a in argv]
    words = [subs.get(w, w) for w in words]
    done = subprocess.run(
        [sys.executable, "-c", _NO_JAX, *argv], capture_output=True, text=True
    )
    assert done.returncode == 2, done.stderr
    for w in words:
        assert w in done.stderr
