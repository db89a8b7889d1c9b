"""XDMF files beside run files, read back by meshio's XDMF reader."""

import xml.etree.ElementTree as ET

import h5py
import jax
import meshio
import numpy as np
import pytest
from _runs import run_file, state_run_file

from emps_jax import cli, io, rollout, surface, xdmf
from emps_jax.state import Tag


def grid_geometry(xdmf_file, k):
    """Positions of grid k of the temporal collection, read through the
    HDF5 reference of its Geometry (meshio reads only the first grid's)."""
    root = ET.parse(xdmf_file).getroot()
    grid = [g for g in root.iter("Grid") if g.get("GridType") == "Uniform"][k]
    item = grid.find("Geometry/DataItem")
    name, dset = item.text.strip().split(":")
    with h5py.File(xdmf_file.parent / name) as f:
        data = f[dset][()]
    assert list(data.shape) == [int(n) for n in item.get("Dimensions").split()]
    return data


BODY_CASE = ("dam_break_body_2d", ["numerics.l0=0.0057", "output.plot=false"])


def moving(k, fr, sim):
    """Frame k: fluid and body moved by k mm and k cm, known speeds and loads."""
    fluid = sim.particles.tag == Tag.FLUID
    fr["x"][fluid, 0] += 1e-3 * k
    fr["v"][fluid] = (k + 1) * 0.1 * (fr["x"][fluid] - fr["x"][fluid].mean(0))
    fr["p"][fluid] += 10.0 * k
    fr["body_x"][:, 0] += 0.01 * k
    fr["body_force"][:] = np.array([1.0, 2.0, 0.0]) * k


def body_run(path, n_frames=3):
    return state_run_file(path, *BODY_CASE, n_frames, moving)[0]


def test_emps_run_writes_xdmf(tmp_path_factory):
    path = run_file(tmp_path_factory, "dam_break_2d")
    assert xdmf.xdmf_path(path) == path.with_suffix(".xdmf")
    assert xdmf.xdmf_path(path).exists()
    assert not xdmf.bodies_xdmf_path(path).exists()  # no bodies in this case
    with meshio.xdmf.TimeSeriesReader(xdmf.xdmf_path(path)) as r, h5py.File(path) as f:
        points, _ = r.read_points_cells()
        assert r.num_steps == f["frames/t"].shape[0]
        assert points.shape == (f.attrs["n_particles"], 2)
        _, pd, _ = r.read_data(r.num_steps - 1)
        np.testing.assert_array_equal(pd["pressure"], f["frames/p"][-1])


def test_emps_run_writes_xdmf_after_an_error_stop(tmp_path, monkeypatch, capsys):
    """The error path of emps run: a run that stops after its first frame."""

    def stopped(self, on_frames, progress=False, on_probes=None, engine=None):
        frame = rollout.frame_of(self.state)
        on_frames(jax.tree.map(lambda a: np.asarray(a)[None], frame))
        raise rollout.SimulationError("stopped by the test")

    monkeypatch.setattr(rollout.Simulation, "run", stopped)
    args = ["run", "dam_break_2d", "--out", str(tmp_path), "--quiet"]
    args += ["--set", "numerics.l0=0.0057", "--set", "output.plot=false"]
    assert cli.main(args) == 3
    assert "stopped by the test" in capsys.readouterr().err
    with meshio.xdmf.TimeSeriesReader(tmp_path / "run.xdmf") as r:
        points, _ = r.read_points_cells()
        assert r.num_steps == 1 and len(points) > 0


def test_run_writes_xdmf_read_by_meshio(tmp_path):
    path = body_run(tmp_path / "run.h5")
    out = xdmf.write_xdmf(path)
    assert out == tmp_path / "run.xdmf"
    with h5py.File(path) as f:
        x, p, v, t = (f[f"frames/{k}"][:] for k in ("x", "p", "v", "t"))
        tag = f["particles/tag"][:]
        bx, force = f["bodies/x"][:], f["bodies/force"][:]
    n_frames, n = p.shape
    with meshio.xdmf.TimeSeriesReader(out) as r:
        points, cells = r.read_points_cells()
        assert r.num_steps == n_frames
        assert points.shape == (n, 2)
        assert cells[0].type == "vertex" and len(cells[0].data) == n
        np.testing.assert_array_equal(points, x[0])
        for k in range(n_frames):
            tk, pd, _ = r.read_data(k)
            assert tk == pytest.approx(t[k])
            assert sorted(pd) == ["number_density", "pressure", "speed", "tag"]
            assert all(len(a) == n for a in pd.values())
            np.testing.assert_array_equal(pd["tag"], tag)
            np.testing.assert_array_equal(pd["pressure"], p[k])
            np.testing.assert_allclose(
                pd["speed"], np.linalg.norm(v[k], axis=1), rtol=1e-6
            )
            np.testing.assert_array_equal(grid_geometry(out, k), x[k])
    print(f"run.xdmf: {n_frames} frames of {n} points, 4 fields, read back by meshio")
    assert (tag == Tag.RIGID).any()
    bodies = xdmf.bodies_xdmf_path(path)
    with meshio.xdmf.TimeSeriesReader(bodies) as r:
        points, _ = r.read_points_cells()
        assert r.num_steps == n_frames and points.shape == (bx.shape[1], 3)
        np.testing.assert_array_equal(points, bx[0])
        _, pd, _ = r.read_data(n_frames - 1)
        assert sorted(pd) == ["angular_velocity", "body", "force", "torque", "velocity"]
        np.testing.assert_array_equal(pd["force"], force[-1])
        np.testing.assert_array_equal(grid_geometry(bodies, n_frames - 1), bx[-1])


def test_xdmf_follows_appended_frames(tmp_path):
    """A restart appends frames: the next write_xdmf covers them (speed too)."""
    path, sim = state_run_file(tmp_path / "run.h5", *BODY_CASE, 2, moving)
    xdmf.write_xdmf(path)
    n0 = 2
    fr = {
        k: np.asarray(v)[None]
        for k, v in rollout.frame_of(sim.state).as_dict().items()
        if v is not None
    }
    fr["step"] = np.array([n0 * sim.save_every])
    fr["v"] = fr["v"] + 0.5  # a known speed for the new frame
    writer = io.RunWriter.append(path)  # what emps run --restart does
    writer.write(fr)
    writer.close()
    v_last = fr["v"][0]
    xdmf.write_xdmf(path)
    with meshio.xdmf.TimeSeriesReader(tmp_path / "run.xdmf") as r:
        r.read_points_cells()
        assert r.num_steps == n0 + 1
        _, pd, _ = r.read_data(n0)
        np.testing.assert_allclose(
            pd["speed"], np.linalg.norm(v_last, axis=1), rtol=1e-6
        )
    with h5py.File(path) as f:
        assert f["frames/speed"].shape == f["frames/p"].shape


def test_surface_series_xdmf(tmp_path):
    path = body_run(tmp_path / "run.h5")
    results = surface.run_surfaces(path, [0, -1], tmp_path)
    first = meshio.read(results[0]["path"])
    with meshio.xdmf.TimeSeriesReader(tmp_path / "surfaces.xdmf") as r:
        points, cells = r.read_points_cells()
        assert r.num_steps == 2
        assert cells[0].type == "line"
        assert len(points) == len(first.points)
        assert [r.read_data(k)[0] for k in range(2)] == pytest.approx(
            [res["t"] for res in results]
        )


def test_xdmf_rejects_a_foreign_file(tmp_path):
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["x"] = 1
    with pytest.raises(io.RunFileError, match="not an emps-jax run"):
        xdmf.write_xdmf(other)
    with pytest.raises(io.RunFileError, match="no such run file"):
        xdmf.write_xdmf(tmp_path / "missing.h5")
    assert xdmf.after_run(other) is None  # the run command's hook never raises
