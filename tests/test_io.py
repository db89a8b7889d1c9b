"""io.Run and io.Frame: a run file written by RunWriter reads back as written."""

import dataclasses
from types import SimpleNamespace

import h5py
import jax
import numpy as np
import pytest

from emps_jax import config, io

N, D, B, F = 6, 2, 2, 3
DT, SAVE_EVERY = 1e-4, 10


def frames(rng, n_frames=F, fail_at=1) -> io.Frame:
    """``n_frames`` frames (leading axis) of random data; body 1 fails at
    frame ``fail_at`` (step fail_at * SAVE_EVERY), body 0 stays held."""
    step = np.arange(n_frames) * SAVE_EVERY
    held = np.ones((n_frames, B), bool)
    held[fail_at:, 1] = False
    failed = np.where(held, -1, fail_at * SAVE_EVERY).astype(np.int32)
    r = lambda *s: rng.normal(size=(n_frames, *s))  # noqa: E731
    q = r(B, 4)
    return io.Frame(
        x=r(N, D),
        v=r(N, D),
        p=r(N),
        n=r(N),
        tag=np.tile(np.arange(N, dtype=np.int8) % 4, (n_frames, 1)),
        dropped=np.zeros(n_frames, np.int64),
        step=step,
        error=np.zeros(n_frames, np.int32),
        error_step=np.full(n_frames, -1, np.int32),
        body_x=r(B, 3),
        body_q=q / np.linalg.norm(q, axis=-1, keepdims=True),
        body_v=r(B, 3),
        body_omega=r(B, 3),
        body_force=r(B, 3),
        body_torque=r(B, 3),
        body_held=held,
        body_failed_step=failed,
        body_peak_uplift=r(B),
        body_peak_horizontal=r(B),
        body_load=r(B, 3),
    )


def without_bodies(fr: io.Frame) -> dict:
    """The dict of ``fr`` with B = 0 (a scene without bodies)."""
    return {
        k: (v[:, :0] if k.startswith("body_") else v) for k, v in fr.as_dict().items()
    }


def write(path, cfg, frames, bodies=True):
    """A new run file of ``frames`` (a Frame or a dict); returns the tags."""
    tag = np.array([0, 0, 0, 1, 2, 3], np.int8)
    b = None
    if bodies:
        b = SimpleNamespace(
            mass=np.array([2.0, 3.0]), inertia=np.stack([np.eye(3)] * B)
        )
    w = io.RunWriter.create(
        path, cfg, tag, DT, SAVE_EVERY, "float64", b, [500.0, 600.0] if bodies else ()
    )
    w.write(frames)
    w.close()
    return tag


def test_frame_is_a_pytree_with_dict_round_trip():
    fr = frames(np.random.default_rng(0))
    leaves = jax.tree_util.tree_leaves(fr)
    assert len(leaves) == 20
    assert list(fr.as_dict()) == [
        "x", "v", "p", "n", "tag", "dropped", "step", "error", "error_step",
        "body_x", "body_q",
        "body_v", "body_omega", "body_force", "body_torque", "body_held",
        "body_failed_step", "body_peak_uplift", "body_peak_horizontal", "body_load",
        "diffused",
    ]  # fmt: skip
    assert fr.diffused is None  # a paper-scheme frame: not a leaf
    again = io.Frame.from_dict(fr.as_dict())
    assert all(
        a is b for a, b in zip(leaves, jax.tree_util.tree_leaves(again), strict=True)
    )
    first = fr.take(2)
    assert first.x.shape == (2, N, D) and first.body_q.shape == (2, B, 4)
    np.testing.assert_array_equal(first.step, fr.step[:2])
    doubled = jax.tree_util.tree_map(lambda a: 2 * a, fr)  # a pytree: jax maps it
    assert isinstance(doubled, io.Frame)
    np.testing.assert_array_equal(doubled.p, 2 * fr.p)
    with pytest.raises(ValueError, match="missing: \\['body_load'\\]"):
        io.Frame.from_dict({k: v for k, v in fr.as_dict().items() if k != "body_load"})


def test_frames_round_trip_through_run_file(tmp_path):
    cfg = config.load("dam_break_body_2d", ["numerics.l0=0.0057"])
    fr = frames(np.random.default_rng(1))
    path = tmp_path / "run.h5"
    tag = write(path, cfg, fr.take(2))  # a Frame of two frames
    w = io.RunWriter.append(path)  # then the third as a dict (a restart)
    w.write({k: v[2:] for k, v in fr.as_dict().items() if v is not None})
    w.close()
    with io.Run.open(path) as run:
        assert run.config == cfg and isinstance(run.config, config.Config)
        assert run.config_text == config.to_toml(cfg)
        assert (run.dim, run.l0, run.dt, run.save_every) == (2, cfg.numerics.l0, DT, 10)
        np.testing.assert_array_equal(run.tag, tag)
        assert run.tag.dtype == np.int8 and run.n_particles == N
        assert run.n_frames == F and run.last_step == (F - 1) * SAVE_EVERY
        np.testing.assert_allclose(run.times, fr.step * DT)
        assert run.probes == {}
        np.testing.assert_array_equal(run.bodies["mass"], [2.0, 3.0])
        np.testing.assert_array_equal(run.bodies["density"], [500.0, 600.0])
        assert run.bodies["inertia"].shape == (B, 3, 3)
        np.testing.assert_array_equal(run.bodies["failed_step"], [-1, SAVE_EVERY])
        np.testing.assert_allclose(run.bodies["failed_time"], [np.nan, SAVE_EVERY * DT])
        np.testing.assert_array_equal(run.bodies["force"], fr.body_force)
        for k in range(F):
            got = run.frame(k)
            assert isinstance(got, io.Frame)
            want = jax.tree_util.tree_map(lambda a, k=k: a[k], fr)
            for name, value in want.as_dict().items():
                np.testing.assert_array_equal(getattr(got, name), value, err_msg=name)
        np.testing.assert_array_equal(run.frame(-1).x, fr.x[-1])
        with pytest.raises(ValueError, match="valid frames are 0 to 2"):
            run.frame(F)
    assert not run.file.id.valid  # closed by the with block


def test_a_stabilised_runs_diffused_part_round_trips(tmp_path):
    cfg = config.load("dam_break_body_2d", ["numerics.l0=0.0057"])
    rng = np.random.default_rng(4)
    fr = dataclasses.replace(frames(rng), diffused=rng.normal(size=(F, N)))
    path = tmp_path / "run.h5"
    write(path, cfg, fr.take(2))
    w = io.RunWriter.append(path)
    w.write({k: v[2:] for k, v in fr.as_dict().items() if v is not None})
    w.close()
    with io.Run.open(path) as run:
        for k in range(F):
            np.testing.assert_array_equal(run.frame(k).diffused, fr.diffused[k])
    paper = tmp_path / "paper.h5"
    write(paper, cfg, frames(rng))
    with io.Run.open(paper) as run:
        assert "diffused" not in run.file["frames"] and run.frame(0).diffused is None


def test_run_without_bodies(tmp_path):
    cfg = config.load("dam_break_2d", ["numerics.l0=0.0057"])
    fr = frames(np.random.default_rng(2), n_frames=1)
    write(tmp_path / "run.h5", cfg, without_bodies(fr), bodies=False)
    run = io.Run(tmp_path / "run.h5")
    try:
        assert run.bodies == {} and run.n_frames == 1 and run.last_step == 0
        got = run.frame(0)
        assert got.body_x.shape == (0, 3) and got.body_q.shape == (0, 4)
        assert got.body_held.shape == (0,) and got.body_held.dtype == bool
        np.testing.assert_array_equal(got.x, fr.x[0])
    finally:
        run.close()


def test_run_of_a_non_run_file_names_it(tmp_path):
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["x"] = 1
    with pytest.raises(io.RunFileError, match=f"{other}.*not an emps-jax run"):
        io.Run.open(other)
    text = tmp_path / "notes.h5"
    text.write_text("not HDF5")
    with pytest.raises(io.RunFileError, match=f"{text} is not an HDF5 file"):
        io.Run(text)
    with pytest.raises(io.RunFileError, match="no such run file: .*missing.h5"):
        io.Run(tmp_path / "missing.h5")
    with h5py.File(other) as f, pytest.raises(io.RunFileError, match="not an emps-jax"):
        io.Run(f)  # an open file is checked too


def test_unloadable_config_is_a_run_file_error(tmp_path):
    cfg = config.load("dam_break_2d", ["numerics.l0=0.0057"])
    fr = frames(np.random.default_rng(3), n_frames=1)
    path = tmp_path / "run.h5"
    write(path, cfg, without_bodies(fr), bodies=False)
    with h5py.File(path, "a") as f:
        f.attrs["config"] = "[numerics]\nno_such_key = 1\n"
    with io.Run(path) as run:
        assert run.n_frames == 1  # the frames still read
        with pytest.raises(io.RunFileError, match=f"{path}.*no_such_key"):
            _ = run.config


def test_probe_sampler_averages_blocks_across_chunks():
    from emps_jax.probes import Sampler

    sampler = Sampler(every=3)
    steps = np.arange(1, 11)  # two chunks of (frames, save_every) = (1, 4) + (2, 3)
    values = steps.astype(float) ** 2
    a = sampler({"step": steps[:4].reshape(1, 4), "p": values[:4].reshape(1, 4)})
    b = sampler({"step": steps[4:].reshape(2, 3), "p": values[4:].reshape(2, 3)})
    np.testing.assert_array_equal(np.concatenate([a["step"], b["step"]]), [3, 6, 9])
    np.testing.assert_allclose(
        np.concatenate([a["p"], b["p"]]),
        [values[0:3].mean(), values[3:6].mean(), values[6:9].mean()],
    )


def test_sensor_pressure_is_the_mean_over_wet_particles_in_reach():
    import jax.numpy as jnp

    from emps_jax.probes import sensor_pressures
    from emps_jax.state import Tag

    x = jnp.asarray([[0.0, 0.0], [0.01, 0.0], [0.0, 0.01], [0.5, 0.5]])
    tag = jnp.asarray([Tag.FLUID, Tag.WALL, Tag.DUMMY, Tag.FLUID], jnp.int8)
    p = jnp.asarray([100.0, 300.0, 1e6, 7.0])
    points = jnp.asarray([[0.0, 0.0], [0.5, 0.5], [0.9, 0.9]])
    got = sensor_pressures(x, tag, p, points, jnp.asarray([0.015, 0.001, 0.01]))
    # the dummy is never a sensor's particle; a dry sensor reads 0
    np.testing.assert_allclose(np.asarray(got), [200.0, 7.0, 0.0])


def test_file_without_frame_tags_reads_its_particle_tags(tmp_path):
    """Run files written before particles could be dropped have no
    frames/tag or frames/dropped: every frame has the particles' tags."""
    cfg = config.load("dam_break_body_2d", ["numerics.l0=0.0057"])
    fr = frames(np.random.default_rng(3))
    tag = write(tmp_path / "run.h5", cfg, fr)
    with h5py.File(tmp_path / "run.h5", "a") as f:
        del f["frames/tag"], f["frames/dropped"]
    with io.Run.open(tmp_path / "run.h5") as run:
        assert run.n_frames == F
        np.testing.assert_array_equal(run.frame(1).tag, tag)
        assert run.frame(1).dropped == 0


def test_shepard_sensor_weights_fluid_alone_and_reads_a_linear_field_at_its_centre():
    """A "shepard" sensor leaves wall particles out and, on a lattice
    symmetric about its point, reads a linear pressure field exactly at the
    point (the weights are even in r); a "mean" sensor beside it averages
    the wall in; a "wall" sensor reads the wall particles alone (here a
    symmetric ring of them, so again the field at the centre)."""
    import jax.numpy as jnp

    from emps_jax.probes import sensor_pressures
    from emps_jax.state import Tag

    l0 = 0.01
    g = (np.arange(-3, 4) * l0).astype(float)
    x = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    p = 1000.0 + 2e4 * x[:, 0] - 5e3 * x[:, 1]
    tag = np.full(len(x), Tag.FLUID, np.int8)
    wall = np.isclose(x[:, 0], 0.0) & np.isclose(x[:, 1], 0.0)
    tag[wall] = Tag.WALL  # a wall particle at the centre, reading far off
    p[wall] = 1e6
    ring = np.isclose(np.abs(x).max(axis=1), 3 * l0)  # the lattice's rim
    tag[ring] = Tag.WALL
    kinds = jnp.asarray([1, 0, 2])  # shepard, mean, wall (config.PROBE_KINDS)
    got = sensor_pressures(
        jnp.asarray(x),
        jnp.asarray(tag),
        jnp.asarray(p),
        jnp.asarray([[0.0, 0.0], [0.0, 0.0], [3 * l0, 0.0]]),
        jnp.asarray([2.5 * l0, 1.5 * l0, 2.5 * l0]),
        kinds,
    )
    np.testing.assert_allclose(float(got[0]), 1000.0, rtol=1e-12)
    reach = np.sum(x**2, axis=1) < (1.5 * l0) ** 2
    np.testing.assert_allclose(float(got[1]), p[reach].mean(), rtol=1e-12)
    assert float(got[1]) > 1e5  # the mean took the wall in
    # on the rim x = 3 l0, the wall particles in reach lie symmetric in y
    # about the point and share its x: the linear field at the point
    np.testing.assert_allclose(float(got[2]), 1000.0 + 2e4 * 3 * l0, rtol=1e-12)


def test_probe_kind_is_checked_by_name():
    with pytest.raises(config.ConfigError, match=r"output.probes\[0\].kind"):
        config.load(
            "lobovsky_2d", ["output.probes=[{point = [1.61, 0.003], kind = 'kernel'}]"]
        )


def test_probe_defaults_and_a_file_without_kinds(tmp_path):
    """Radius 0 means 1.5 l0 for a mean sensor and 2 l0 for a Shepard or a
    wall one;
    a run file written before probes had a kind reads as mean sensors."""
    from emps_jax.probes import ProbeSet

    cfg = config.load(
        "dam_break_2d",
        [
            "output.probes=[{point = [0.02, 0.02]}, "
            "{point = [0.02, 0.02], kind = 'shepard'}, "
            "{point = [0.02, 0.02], kind = 'shepard', radius = 0.03}, "
            "{point = [0.02, 0.02], kind = 'wall'}]"
        ],
    )
    ps = ProbeSet.of(cfg, 1e-4)
    l0 = cfg.numerics.l0
    np.testing.assert_allclose(ps.radii, [1.5 * l0, 2 * l0, 0.03, 2 * l0])
    assert ps.kinds == ("mean", "shepard", "shepard", "wall")
    assert ps.codes.tolist() == [0, 1, 1, 2]
    with h5py.File(tmp_path / "old.h5", "w") as f:
        g = f.create_group("probes")
        g.attrs.update(
            names=["a", "b"], points=np.zeros((2, 2)), radii=[0.01, 0.01], every=1
        )
        g.create_dataset("t", data=np.zeros(3))
        g.create_dataset("step", data=np.arange(3))
        g.create_dataset("pressure", data=np.zeros((3, 2)))
        assert io._read_probes(f)["kinds"] == ["mean", "mean"]
