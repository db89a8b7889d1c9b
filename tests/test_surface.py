"""Free-surface reconstruction: the enclosed area (2D) or volume (3D) against
the particles' own N l0^d, the surface's place, closed meshes, files."""

import h5py
import meshio
import numpy as np
import pytest
from _runs import run_file
from matplotlib.path import Path as MplPath

from emps_jax import config, surface
from emps_jax.rollout import Simulation
from emps_jax.state import Tag


def lattice(counts, l0, lo=None):
    """Particles at (i + 1/2) l0 filling a box of ``counts`` cells from ``lo``."""
    lo = np.zeros(len(counts)) if lo is None else np.asarray(lo)
    axes = [(np.arange(n) + 0.5) * l0 for n in counts]
    x = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, len(counts))
    return x + lo


def fluid_frames(path):
    with h5py.File(path) as f:
        fluid = f["particles/tag"][:] == Tag.FLUID
        return f["frames/x"][:, fluid], f["frames/t"][:], float(f.attrs["l0"])


def inside_fraction(s, x):
    """Share of the points x (M, 2) inside the 2D surface (even-odd over its
    closed contours, so holes count as outside)."""
    inside = np.zeros(len(x), bool)
    for ring in s.contours:
        inside ^= MplPath(ring).contains_points(x)
    return inside.mean()


def test_field_is_normalised_and_one_inside():
    l0 = 0.01
    x = lattice((30, 20), l0)
    f = surface.density_field(x, l0)
    integral = f.values.sum() * f.spacing**2
    print(f"integral of phi / (N l0^2) - 1 = {integral / f.particle_measure - 1:.2e}")
    # a sum over grid nodes (8 per kernel radius) of a C2 kernel: 1e-3 close
    assert integral == pytest.approx(f.particle_measure, rel=3e-3)
    # away from the edges phi is 1 to the lattice ripple of the R = 2 l0 kernel
    inner = f.nodes()
    deep = np.all((inner > 0.08) & (inner < [0.22, 0.12]), axis=-1)
    vals = f.values[deep]
    print(f"interior phi in [{vals.min():.4f}, {vals.max():.4f}]")
    assert np.all(np.abs(vals - 1) < 0.05)
    # zero on the padded grid's faces, so contours close
    assert f.values[0].max() == f.values[-1].max() == 0
    assert f.values[:, 0].max() == f.values[:, -1].max() == 0


@pytest.mark.parametrize("l0", [0.008, 0.004])
@pytest.mark.parametrize("mirrored", [False, True])
def test_still_tank_area_2d(l0, mirrored):
    """hydrostatic_2d as the solver starts it (fluid against the floor and both
    walls, squeezed by the hydrostatic start), H/l0 = 12.5 and 25, with the
    walls treated as free surfaces or mirrored."""
    cfg = config.load("hydrostatic_2d", [f"numerics.l0={l0}"])
    sim = Simulation.from_config(cfg)
    x = np.asarray(sim.state.particles.x)[sim.particles.tag == Tag.FLUID]
    tank = np.asarray(cfg.scene.tank)
    walls = surface.Walls(tuple(tank)) if mirrored else None
    s = surface.reconstruct(x, l0, walls=walls)
    err = s.measure() / (len(x) * l0**2) - 1
    how = "mirrored walls" if mirrored else "walls as free surfaces"
    print(f"still tank 2D, H/l0 = {0.1 / l0:g}, {how}: area error {100 * err:+.2f} %")
    assert abs(err) < 0.05
    assert len(s.contours) == 1  # one closed region, through the wall faces
    # its box is the particles' box grown by l0/2: the wall faces, the free surface
    lo, hi = s.points.min(0), s.points.max(0)
    np.testing.assert_allclose(lo, x.min(0) - l0 / 2, atol=0.3 * l0)
    np.testing.assert_allclose(hi, x.max(0) + l0 / 2, atol=0.3 * l0)
    np.testing.assert_allclose([lo[0], lo[1], hi[0]], [0, 0, tank[0]], atol=0.3 * l0)
    if mirrored:  # the contour meets the walls square: no rounded corners
        top = hi[1]
        corners = np.array([[0, 0], [tank[0], 0], [0, top], [tank[0], top]])
        gap = np.linalg.norm(s.points[None] - corners[:, None], axis=2).min(axis=1)
        assert gap.max() < 0.3 * l0


@pytest.mark.parametrize("mirrored", [False, True])
def test_dam_break_mid_run_area_2d(tmp_path_factory, mirrored):
    path = run_file(tmp_path_factory, "dam_break_2d")
    xs, t, l0 = fluid_frames(path)
    with h5py.File(path) as f:
        walls = surface.Walls.from_run(f)
    assert walls is not None  # found in the run's configuration and particles
    walls = walls if mirrored else None
    front = xs[:, :, 0].max(axis=1)
    assert front[-1] > 2.5 * front[0]  # the surge has travelled: a mid-run frame
    bounds = surface.grid_bounds(xs.reshape(-1, 2), l0)
    for k in (len(t) // 2, len(t) - 1):
        s = surface.reconstruct(xs[k], l0, bounds=bounds, walls=walls)
        target = len(xs[k]) * l0**2
        err = s.measure() / target - 1
        share = inside_fraction(s, xs[k])
        print(
            f"dam break 2D t = {t[k]:.2f} s (front at x = {front[k]:.3f} m), "
            f"{'mirrored walls' if mirrored else 'walls as free surfaces'}: area error "
            f"{100 * err:+.2f} %, {100 * share:.1f} % of the particles inside"
        )
        assert abs(err) < 0.05
        assert share > 0.98  # the surface is where the particles are


def test_level_for_volume():
    l0 = 0.01
    rng = np.random.default_rng(0)
    x = lattice((25, 15), l0) + rng.uniform(-0.15, 0.15, (375, 2)) * l0
    s = surface.reconstruct(x, l0, level="volume")
    err = s.measure() / (len(x) * l0**2) - 1
    print(f"level for N l0^2: {s.level:.4f}, area error {err:+.2e}")
    assert abs(err) < 1e-3
    assert 0.35 < s.level < 0.65  # the 1/2 of the module docstring, nearly


@pytest.mark.parametrize("jitter", [0.0, 0.15])
def test_still_block_volume_3d(tmp_path, jitter):
    """A free block (every face a free surface), on the lattice and jittered."""
    l0 = 0.01
    rng = np.random.default_rng(1)
    x = lattice((16, 10, 12), l0)
    x = x + rng.uniform(-jitter, jitter, x.shape) * l0
    s = surface.reconstruct(x, l0)
    err = s.measure() / (len(x) * l0**3) - 1
    print(f"still block 3D, jitter {jitter} l0: volume error {100 * err:+.2f} %")
    assert abs(err) < 0.05
    # closed and consistently oriented: every directed edge meets its reverse once
    c = s.cells
    edges = np.concatenate([c[:, [0, 1]], c[:, [1, 2]], c[:, [2, 0]]])
    fwd = {tuple(e) for e in edges}
    assert len(fwd) == len(edges)
    assert all((b, a) in fwd for a, b in edges)
    # PLY with meshio, read back
    path = s.write(tmp_path / "block.ply")
    mesh = meshio.read(path)
    assert len(mesh.points) == len(s.points)
    assert mesh.cells_dict["triangle"].shape == s.cells.shape


def test_still_tank_volume_3d():
    """Still water 8 l0 deep filling a 12 x 6 l0 tank: five faces against walls."""
    l0 = 0.01
    rng = np.random.default_rng(2)
    x = lattice((12, 6, 8), l0) + rng.uniform(-0.1, 0.1, (576, 3)) * l0
    target = len(x) * l0**3
    free = surface.reconstruct(x, l0).measure() / target - 1
    walls = surface.Walls((0.12, 0.06, 0.14))
    s = surface.reconstruct(x, l0, walls=walls)
    mirrored = s.measure() / target - 1
    print(
        f"still tank 3D (12 x 6 x 8 l0): volume error {100 * free:+.2f} % with the "
        f"walls as free surfaces, {100 * mirrored:+.2f} % mirrored"
    )
    assert abs(free) < 0.05 and abs(mirrored) < 0.05
    assert abs(mirrored) < abs(free) / 3  # the wall edges are no longer rounded
    lo, hi = s.points.min(0), s.points.max(0)
    np.testing.assert_allclose(lo, [0, 0, 0], atol=0.3 * l0)
    np.testing.assert_allclose(hi, [0.12, 0.06, 0.08], atol=0.3 * l0)


def test_run_surfaces_writes_meshes(tmp_path_factory, tmp_path):
    path = run_file(tmp_path_factory, "dam_break_2d")
    results = surface.run_surfaces(path, [0, -1], tmp_path)
    assert [r["frame"] for r in results] == [0, 10]
    for r in results:
        mesh = meshio.read(r["path"])
        assert "line" in mesh.cells_dict
        print(
            f"frame {r['frame']}: area error {100 * (r['measure'] / r['particle_measure'] - 1):+.2f} %"
        )
        assert abs(r["measure"] / r["particle_measure"] - 1) < 0.05
    assert (tmp_path / "surfaces.xdmf").exists()
    with pytest.raises(ValueError, match="frame 11 is out of range.*0 to 10"):
        surface.run_surfaces(path, [11], tmp_path)
