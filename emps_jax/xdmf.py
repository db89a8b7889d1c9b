"""XDMF (v3) files beside a run file, so that ParaView opens a run directly.

``write_xdmf(RUN.h5)`` writes, beside ``RUN.h5``:

* ``RUN.xdmf``: every particle of every frame as a Polyvertex grid in a
  temporal collection, with the attributes ``tag`` (int8, ``state.Tag``, of
  that frame: a dropped particle is inactive),
  ``pressure`` (Pa), ``speed`` (m/s) and ``number_density``;
* ``RUN_bodies.xdmf`` where the run has rigid bodies: each body's centre of
  mass as a point per frame, with ``body`` (index), ``velocity``,
  ``angular_velocity``, ``force`` and ``torque`` (3-vectors, z = 0 in 2D).

The XML holds no numbers: it references datasets of ``RUN.h5``. XDMF readers
that read only whole datasets (meshio's included) cannot take one frame out of
``frames/x`` (F, N, d), so the file gets a group ``/xdmf`` of per-frame HDF5
*virtual* datasets (``/xdmf/x/000012`` is ``frames/x[12]``, mapped inside the
same file, no copy), rebuilt at every call. ``speed`` is the only new data:
``frames/speed`` (F, N) float32 = |v|, computed frame by frame from
``frames/v`` for the frames it does not yet cover (a restarted run only adds
its new frames), 4 bytes per particle and frame: a quarter to an eighth of
``frames/v``, and the cheapest form every reader takes (an XDMF Function of
hyperslabs is not read by meshio).

``emps run`` calls ``after_run`` when a run ends (also after an error stop);
``emps surface`` writes ``surfaces.xdmf`` beside its meshes
(``write_surface_series``).
"""

from __future__ import annotations

import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import h5py
import numpy as np

from . import io

SPEED = "frames/speed"
VIEWS = "xdmf"
_BODY_VECTORS = (
    ("velocity", "v"),
    ("angular_velocity", "omega"),
    ("force", "force"),
    ("torque", "torque"),
)


def xdmf_path(run_path) -> Path:
    """``RUN.xdmf`` beside ``RUN.h5``."""
    return Path(run_path).with_suffix(".xdmf")


def bodies_xdmf_path(run_path) -> Path:
    """``RUN_bodies.xdmf`` beside ``RUN.h5``."""
    p = Path(run_path)
    return p.with_name(p.stem + "_bodies.xdmf")


def _number_type(dtype) -> tuple[str, str]:
    dt = np.dtype(dtype)
    kind = {"f": "Float", "i": "Int", "u": "UInt"}[dt.kind]
    return kind, str(dt.itemsize)


def _item(parent, h5name: str, dset: h5py.Dataset, path: str | None = None):
    kind, prec = _number_type(dset.dtype)
    e = ET.SubElement(
        parent,
        "DataItem",
        Dimensions=" ".join(str(n) for n in dset.shape),
        NumberType=kind,
        Precision=prec,
        Format="HDF",
    )
    e.text = f"{h5name}:{path or dset.name}"
    return e


def _attribute(parent, name: str, h5name, dset, kind: str = "Scalar"):
    a = ET.SubElement(parent, "Attribute", Name=name, AttributeType=kind, Center="Node")
    _item(a, h5name, dset)


def _document(grid_name: str):
    root = ET.Element("Xdmf", Version="3.0")
    domain = ET.SubElement(root, "Domain")
    coll = ET.SubElement(
        domain, "Grid", Name=grid_name, GridType="Collection", CollectionType="Temporal"
    )
    return root, coll


def _save(root, path: Path) -> Path:
    ET.indent(root)
    text = '<?xml version="1.0" ?>\n' + ET.tostring(root, encoding="unicode") + "\n"
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(text)
    tmp.replace(path)
    return path


def update_speed(f: h5py.File, block: int = 64) -> h5py.Dataset:
    """Extend ``frames/speed`` (F, N) float32 = |frames/v| to every frame of
    the open (writable) run file ``f``; returns the dataset."""
    v = f["frames/v"]
    n_frames, n = v.shape[0], v.shape[1]
    if SPEED in f and (f[SPEED].shape[1] != n or f[SPEED].shape[0] > n_frames):
        del f[SPEED]
    if SPEED not in f:
        f.create_dataset(
            SPEED,
            shape=(0, n),
            maxshape=(None, n),
            dtype="f4",
            chunks=(1, max(n, 1)),
        )
    s = f[SPEED]
    done = s.shape[0]
    s.resize(n_frames, axis=0)
    for k in range(done, n_frames, block):
        stop = min(k + block, n_frames)
        s[k:stop] = np.linalg.norm(v[k:stop], axis=-1).astype(np.float32)
    return s


def _frame_views(f: h5py.File, source: str, dest: str, n_frames: int) -> None:
    """Virtual datasets ``dest/<frame>`` = ``source[frame]`` in the same file."""
    src = f[source]
    for k in range(n_frames):
        layout = h5py.VirtualLayout(shape=src.shape[1:], dtype=src.dtype)
        layout[...] = h5py.VirtualSource(".", source, shape=src.shape)[k]
        f.create_virtual_dataset(f"{dest}/{k:06d}", layout)


def _point_grid(coll, k: int, t: float, h5name: str, vertices, points, dim: int):
    """One frame's grid in the temporal collection ``coll``: the points of
    dataset ``points`` (count, dim) as Polyvertex cells ``vertices``."""
    grid = ET.SubElement(coll, "Grid", Name=f"frame_{k:06d}", GridType="Uniform")
    ET.SubElement(grid, "Time", Value=repr(float(t)))
    topo = ET.SubElement(
        grid,
        "Topology",
        TopologyType="Polyvertex",
        NumberOfElements=str(vertices.shape[0]),
        NodesPerElement="1",
    )
    _item(topo, h5name, vertices)
    geo = ET.SubElement(grid, "Geometry", GeometryType="XY" if dim == 2 else "XYZ")
    _item(geo, h5name, points)
    return grid


def write_xdmf(run_path) -> Path:
    """Write ``RUN.xdmf`` (and ``RUN_bodies.xdmf`` where there are bodies)
    beside the run file ``run_path``; adds ``frames/speed`` and the ``/xdmf``
    views to the run file (module docstring). Returns the path of ``RUN.xdmf``.
    Raises ``io.RunFileError`` for a file that is not a run."""
    with io.Run(run_path) as run:  # the clear error for a missing or foreign file
        n_frames, n, dim, t = run.n_frames, run.n_particles, run.dim, run.times
    run_path = Path(run_path)
    h5name = run_path.name
    with h5py.File(run_path, "a") as f:
        update_speed(f)
        if VIEWS in f:
            del f[VIEWS]
        g = f.create_group(VIEWS)
        g.attrs["about"] = (
            "per-frame virtual views of frames/* and bodies/* for the XDMF files; "
            "rebuilt by emps_jax.xdmf.write_xdmf"
        )
        g.create_dataset("vertices", data=np.arange(n, dtype=np.int32).reshape(n, 1))
        # each frame's tags where the file has them (a dropped particle is
        # inactive from its frame on), else the particles' tags
        per_frame_tag = "frames/tag" in f
        for name in ("x", "p", "n", *(("tag",) if per_frame_tag else ())):
            _frame_views(f, f"frames/{name}", f"{VIEWS}/{name}", n_frames)
        _frame_views(f, SPEED, f"{VIEWS}/speed", n_frames)
        root, coll = _document("particles")
        for k in range(n_frames):
            grid = _point_grid(
                coll, k, t[k], h5name, g["vertices"], g[f"x/{k:06d}"], dim
            )
            tag = g[f"tag/{k:06d}"] if per_frame_tag else f["particles/tag"]
            _attribute(grid, "tag", h5name, tag)
            for label, name in (
                ("pressure", "p"),
                ("speed", "speed"),
                ("number_density", "n"),
            ):
                _attribute(grid, label, h5name, g[f"{name}/{k:06d}"])
        out = _save(root, xdmf_path(run_path))

        if "bodies" in f:
            b = f["bodies"]
            nb = b["x"].shape[1]
            g.create_dataset(
                "bodies/vertices", data=np.arange(nb, dtype=np.int32).reshape(nb, 1)
            )
            g.create_dataset("bodies/index", data=np.arange(nb, dtype=np.int32))
            for name in ("x", *(s for _, s in _BODY_VECTORS)):
                _frame_views(f, f"bodies/{name}", f"{VIEWS}/bodies/{name}", n_frames)
            root, coll = _document("bodies")
            for k in range(n_frames):
                grid = _point_grid(
                    coll,
                    k,
                    t[k],
                    h5name,
                    g["bodies/vertices"],
                    g[f"bodies/x/{k:06d}"],
                    3,
                )
                _attribute(grid, "body", h5name, g["bodies/index"])
                for label, name in _BODY_VECTORS:
                    _attribute(
                        grid, label, h5name, g[f"bodies/{name}/{k:06d}"], "Vector"
                    )
            _save(root, bodies_xdmf_path(run_path))
        else:
            bodies_xdmf_path(run_path).unlink(missing_ok=True)
    return out


def after_run(run_path) -> Path | None:
    """What ``emps run`` calls once its writer is closed (after success or an
    error stop): write the XDMF files and say where. Never raises: a run's
    result does not depend on its ParaView files; a failure is reported on
    stderr and gives None."""
    try:
        path = write_xdmf(run_path)
    except (OSError, ValueError, KeyError, RuntimeError) as e:
        print(
            f"emps: warning: no XDMF file written for {run_path}: {e}", file=sys.stderr
        )
        return None
    extra = bodies_xdmf_path(run_path)
    also = f" and {extra}" if extra.exists() else ""
    print(f"emps: ParaView: {path}{also}")
    return path


def write_surface_series(out_dir, series, name: str = "surfaces") -> Path:
    """Surfaces of several frames in one XDMF temporal collection.

    series: (frame, t (s), ``surface.Surface``) triples. Writes
    ``out_dir/<name>.h5`` (``frame_<k>/points`` (M, d) m, ``frame_<k>/cells``
    (K, 3) triangles or (K, 2) segments) and ``out_dir/<name>.xdmf``; frames
    whose surface is empty are left out. Returns the XDMF path.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    h5 = out_dir / f"{name}.h5"
    root, coll = _document(name)
    with h5py.File(h5, "w") as f:
        for k, t, s in series:
            if len(s.cells) == 0:
                continue
            g = f.create_group(f"frame_{k:06d}")
            pts = g.create_dataset("points", data=np.asarray(s.points, np.float64))
            cells = g.create_dataset("cells", data=np.asarray(s.cells, np.int64))
            grid = ET.SubElement(
                coll, "Grid", Name=f"frame_{k:06d}", GridType="Uniform"
            )
            ET.SubElement(grid, "Time", Value=repr(float(t)))
            kind = "Triangle" if s.dim == 3 else "Polyline"
            attrs = dict(TopologyType=kind, NumberOfElements=str(len(s.cells)))
            if s.dim == 2:
                attrs["NodesPerElement"] = "2"
            topo = ET.SubElement(grid, "Topology", **attrs)
            _item(topo, h5.name, cells)
            geo = ET.SubElement(
                grid, "Geometry", GeometryType="XY" if s.dim == 2 else "XYZ"
            )
            _item(geo, h5.name, pts)
    return _save(root, out_dir / f"{name}.xdmf")
