"""Rendered frames looked at by their pixels; animation, force plot; the
``emps render`` and ``emps surface`` commands and what they refuse."""

import h5py
import matplotlib
import numpy as np
import pytest
from _runs import state_run_file
from PIL import Image

from emps_jax import cli, io, render, surface
from emps_jax.state import Tag

CASE = ("dam_break_body_2d", ["numerics.l0=0.0057", "output.plot=false"])
SHIFT = 0.3  # m the body is moved downstream in frame 1


def moved(k, fr, sim):
    """Frame 1: the body SHIFT downstream, the fluid with a known speed."""
    tag = sim.particles.tag
    if k == 1:
        fr["x"][tag == Tag.RIGID, 0] += SHIFT
        fr["body_x"][:, 0] += SHIFT
    fluid = tag == Tag.FLUID
    fr["v"][fluid, 0] = 10.0 * fr["x"][fluid, 1]  # speed grows with height
    fr["body_force"][:] = [k * 3.0, -k * 1.0, 0.0]


@pytest.fixture(scope="module")
def body_run(tmp_path_factory):
    path, _ = state_run_file(
        tmp_path_factory.mktemp("render") / "run.h5", *CASE, 2, moved
    )
    return path


def pixels_at(img, painter, xy):
    """RGB of the image at the plotted positions xy (M, 2) m."""
    rc = np.rint(painter.to_pixel(xy)).astype(int)
    return img[rc[:, 0], rc[:, 1]].astype(int)


@pytest.mark.parametrize("color", ["pressure", "speed"])
def test_frame_pixels_show_fluid_walls_and_body(body_run, tmp_path, color):
    with io.open_run(body_run) as f:
        view = render.RunView(f)
        x = f["frames/x"][1]
        tag = f["particles/tag"][:]
        body_x = f["bodies/x"][1]
        extent = view.extent([1])
        vmax = view.value_limit([1], color)
        painter = render.Painter(view, extent, color, vmax)
        painter.draw(1)
        png = painter.save(tmp_path / "frame.png")
        fr = view.frame(1, color)
    img = np.asarray(Image.open(png).convert("RGB"))
    assert img.shape[:2] == (painter.fig.bbox.height, painter.fig.bbox.width)
    l0 = view.l0

    # the body: red at its centre of mass and at its particles, as frame 1 says
    rigid = x[tag == Tag.RIGID]
    assert np.abs(rigid.mean(0) - body_x[0, :2]).max() < l0
    got = pixels_at(img, painter, np.vstack([body_x[:, :2], rigid]))
    assert np.abs(got - render.BODY_RGB).max() <= 10
    # ... and not where it was in frame 0: white there now
    old = body_x[:, :2] - [SHIFT, 0]
    assert (pixels_at(img, painter, old) >= 250).all()

    # walls: grey at floor and end-wall particles away from fluid and body
    wall = x[tag == Tag.WALL]
    moving = x[(tag == Tag.FLUID) | (tag == Tag.RIGID)]
    far = np.linalg.norm(wall[:, None] - moving[None], axis=2).min(axis=1)
    pick = wall[far > 3 * l0]
    assert len(pick) > 20
    assert np.abs(pixels_at(img, painter, pick) - render.WALL_RGB).max() <= 10

    # fluid: each particle deep in the column shows its own value's colour
    fl = fr["fluid"]
    lo, hi = fl.min(0), fl.max(0)
    deep = np.all((fl > lo + 3 * l0) & (fl < hi - 3 * l0), axis=1)
    assert deep.sum() > 20
    cmap = matplotlib.colormaps[render.CMAP]
    want = np.asarray(cmap(np.clip(fr["value"][deep] / vmax, 0, 1)))[:, :3] * 255
    diff = np.abs(pixels_at(img, painter, fl[deep]) - want).max(axis=1)
    print(
        f"{color}: fluid pixel colour error, worst of {deep.sum()}: {diff.max():.0f}/255"
    )
    assert diff.max() <= 12

    # empty air above the column and between column and body: white
    air = np.array([[0.5 * (lo[0] + hi[0]), hi[1] + 8 * l0], [0.6, 0.1]])
    assert (pixels_at(img, painter, air) >= 250).all()

    # the free surface: a magenta line at the column's top, where surface.py puts it
    s = surface.reconstruct(fr["fluid_x"], l0)
    mid = 0.5 * (lo[0] + hi[0])
    ring = max(s.contours, key=len)
    near = np.abs(ring[:, 0] - mid) < l0
    top = ring[near, 1].max()
    assert abs(top - (hi[1] + l0 / 2)) < 0.5 * l0
    r, c = np.rint(painter.to_pixel([[mid, top]])[0]).astype(int)
    strip = img[r - 2 : r + 3, c].astype(int)
    magenta = (strip[:, 0] > 180) & (strip[:, 1] < 120) & (strip[:, 2] > 180)
    assert magenta.any()
    painter.close()


def test_render_run_writes_snapshots_animation_forces(body_run, tmp_path):
    out = render.render_run(body_run, tmp_path, [0, 1], color="speed")
    assert [p.name for p in out["snapshots"]] == [
        "frame_000000.png",
        "frame_000001.png",
    ]
    gif = Image.open(out["animation"])
    assert gif.n_frames == 2
    assert out["forces"].exists()
    with h5py.File(body_run) as f:
        assert "bodies/force" in f
    sizes = [p.stat().st_size for p in [*out["snapshots"], out["forces"]]]
    print(f"PNG sizes {sizes} bytes, GIF {out['animation'].stat().st_size} bytes")


def test_no_force_plot_without_bodies(tmp_path):
    path, _ = state_run_file(
        tmp_path / "run.h5", "dam_break_2d", ["numerics.l0=0.0057"], 2
    )
    out = render.render_run(path, tmp_path / "r", animation=False)
    assert out["forces"] is None and out["animation"] is None
    assert len(out["snapshots"]) == 2  # default: spread over the run, each once


def emps(*args):
    return cli.main([str(a) for a in args])


@pytest.mark.parametrize("command", ["render", "surface"])
def test_commands_work_and_refuse_bad_input(body_run, tmp_path, capsys, command):
    out = tmp_path / "out"
    assert emps(command, body_run, "--frames", "-1", "--out", out, "--quiet") == 0
    assert any(out.iterdir())
    capsys.readouterr()

    missing = tmp_path / "missing.h5"
    assert emps(command, missing) == 2
    err = capsys.readouterr().err
    assert "no such run file" in err and str(missing) in err

    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["x"] = 1
    assert emps(command, other) == 2
    assert "not an emps-jax run" in capsys.readouterr().err

    text = tmp_path / "text.h5"
    text.write_text("not hdf5")
    assert emps(command, text) == 2
    assert "is not an HDF5 file" in capsys.readouterr().err

    for bad, said in [
        ("2", "frame 2 is out of range"),
        ("-3", "frame -3 is out of range"),
        ("0,7", "frame 7 is out of range"),
        ("0:5", "frame 5 is out of range"),
    ]:
        assert emps(command, body_run, "--frames", bad, "--quiet") == 2
        err = capsys.readouterr().err
        assert said in err and "has 2 frames, valid frames are 0 to 1" in err, err
        assert str(body_run) in err
    assert emps(command, body_run, "--frames", "first") == 2
    assert "'first' is not an integer" in capsys.readouterr().err
    if command == "render":
        with pytest.raises(SystemExit) as e:
            emps(command, body_run, "--color", "vorticity")
        assert e.value.code == 2
        assert "invalid choice: 'vorticity'" in capsys.readouterr().err


@pytest.fixture(scope="module")
def run_3d(tmp_path_factory):
    path, _ = state_run_file(
        tmp_path_factory.mktemp("render3d") / "run.h5",
        "dam_break_body_3d",
        ["output.plot=false"],
        1,
    )
    return path


def test_3d_frames_are_shaded_surfaces_of_fluid_solids_and_bodies(run_3d, tmp_path):
    """The 3D picture: the water column blue, the floor grey, the box red
    at the pixels where the camera sees them, the background white."""
    from emps_jax import render_surface

    out = render.render_run(run_3d, tmp_path, [0], animation=False)
    img = np.asarray(Image.open(out["snapshots"][0]).convert("RGB")).astype(int)
    with io.Run.open(run_3d) as run:
        view = render.RunView(run)
        fr = run.frame(0)
        extent = render_surface.extent_3d(view, [0])
        w, h = render_surface.picture_size(extent, 900)
        painter = render_surface.SurfacePainter(view, extent, w, h)
        painter.draw(0)
        assert painter.rgb().shape == img.shape
        fluid = fr.x[fr.tag == Tag.FLUID]
        body = fr.x[fr.tag == Tag.RIGID]
        floor = fr.x[fr.tag == Tag.WALL]
        lo, hi = fluid.min(0), fluid.max(0)
        top = [(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, hi[2] + view.l0 / 2]
        box = [*body[:, :2].mean(0), body[:, 2].max() + view.l0 / 2]
        far = floor[(floor[:, 2] < 0) & (floor[:, 0] > 0.8 * floor[:, 0].max())]
        bed = [far[:, 0].mean(), body[:, 1].mean(), 0.0]
        rc = np.rint(painter.to_pixel([top, box, bed])).astype(int)
        painter.close()

    def around(r, c):  # the 5 x 5 pixels around (r, c)
        return img[r - 2 : r + 3, c - 2 : c + 3].reshape(-1, 3)

    water, red, grey = (around(r, c) for r, c in rc)
    white = img[-5:, :5].reshape(-1, 3)  # the background, below the scene
    print("water", water.mean(0), "box", red.mean(0), "bed", grey.mean(0))
    # blue (shaded, translucent over the floor)
    assert (water[:, 2] > water[:, 0] + 40).all() and (
        water[:, 2] > water[:, 1] + 20
    ).all()
    assert (red[:, 0] > red[:, 2] + 60).any()  # the box's top is small: any
    assert (np.ptp(grey, axis=1) < 30).all() and (grey.max(1) < 235).all()
    assert (white >= 250).all()
