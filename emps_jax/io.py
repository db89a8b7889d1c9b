"""Run files: one HDF5 file per run (h5py), written on the host, never under jit.

Layout (docs/run-file.md):
    /                attrs: dim, l0, dt, save_every, n_particles, config (TOML text),
                     emps_jax_version
    particles/tag    (N,) int8, attr ``names``: tag names by value
    frames/t         (F,) s          frames/step  (F,) int
    frames/x         (F, N, d) m     frames/v     (F, N, d) m/s
    frames/p         (F, N) Pa       frames/n     (F, N) number density
    frames/tag       (F, N) int8, each particle's tag in that frame (a fluid
                     particle dropped for leaving the domain is ``inactive``)
    frames/dropped   (F,) int, fluid particles dropped so far
                     (files written before these two: particles/tag, 0)
    frames/diffused  (F, N), the stabilised scheme's diffused part of n
                     (``state.Particles.diffused``; only in its runs)
    bodies/x         (F, B, 3) m centre of mass      bodies/q (F, B, 4) (w, x, y, z)
    bodies/v, omega  (F, B, 3)       bodies/force, torque (F, B, 3) eqs. (13), (14)
                     (force, torque: averaged over the steps since the previous frame)
    bodies/held      (F, B) bool, still on its bearings (16)
    bodies/load      (F, B, 3) N, the low-passed load that (16) compares
    bodies/peak_uplift, peak_horizontal (F, B) N, largest F_v, |F_h| while held so far
    bodies/failed_time (B,) s when the bearings failed (NaN: not failed), and
    bodies/failed_step (B,) (-1: not failed), rewritten with every chunk
    bodies/mass (B,) kg, bodies/inertia (B, 3, 3) body frame, bodies/density (B,)
    (bodies/* only where the scene has bodies; 2D runs keep z components zero)
    probes/t, step   (T,) s, int: the probe samples, each the mean of the
                     ``output.probe_dt`` of steps (default: one) ending at ``step``
    probes/pressure  (T, P) Pa of the ``[[output.probes]]`` sensors; attrs
                     names (P,), points (P, d) m, radii (P,) m, kinds (P,)
                     ("mean", "shepard" or "wall"), every (steps)
    probes/force, torque, pressure_force  (T, B, 3) of each body: (13), (14)
                     and the surface-integrated pressure (where there are bodies)
Frames are appended and flushed after every chunk, so a killed run leaves a
readable file with every frame written until then.

Writing: ``RunWriter`` takes ``Frame``s (or the equivalent dicts). Reading:
``Run`` (``with Run.open(path) as run:``) gives the configuration as a
``Config``, the tags, ``run.frame(k)`` as a ``Frame`` and the bodies' data;
everything that reads a run file (surfaces, pictures, XDMF) goes through it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
from pathlib import Path
from typing import Any

import h5py
import jax
import numpy as np

from . import __version__
from .config import Config, from_stored, to_toml
from .selection import check_frames
from .state import TAG_NAMES

FRAME_FIELDS = ("x", "v", "p", "n")
TAG_FIELDS = ("tag", "dropped")  # (F, N) and (F,): which particles are dropped
BODY_FIELDS = ("x", "q", "v", "omega", "force", "torque")
PER_BODY_FIELDS = ("held", "peak_uplift", "peak_horizontal")
LOAD_FIELD = "load"  # (F, B, 3) the filtered load of (16)
PROBE_BODY_FIELDS = ("force", "torque", "pressure_force")


class RunFileError(ValueError):
    """A file that is missing or is not an emps-jax run."""


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Frame:
    """The saved fields of one state (a JAX pytree; NumPy or JAX arrays).

    Shapes are those of one frame; every field may carry a leading frame axis
    F (what a chunk of the rollout returns and ``RunWriter.write`` takes).
    N particles in d dimensions, B bodies (B may be 0: arrays of size 0).
    In 2D forces are per metre of depth (N/m, torques N m/m).

    x: (N, d) position, m.  v: (N, d) velocity, m/s.  p: (N,) pressure, Pa (8).
    n: (N,) number density (9), unitless.  tag: (N,) int8 ``state.Tag`` in
    this frame.  dropped: () int, fluid particles dropped so far.
    step: () int, steps since t = 0 (t = step dt).
    error: () int ``state.Error`` flags.  error_step: () int, the first step
    with an error (-1: none). (A run file keeps only frames before an error:
    ``Run.frame`` gives 0 and -1.)
    body_x: (B, 3) centre of mass, m.  body_q: (B, 4) orientation, unit
    quaternion (w, x, y, z).  body_v: (B, 3) m/s.  body_omega: (B, 3) rad/s.
    body_force: (B, 3) N, body_torque: (B, 3) N m: eqs. (13), (14), averaged
    over the steps since the previous frame.
    body_held: (B,) bool, still on its bearings (16).
    body_failed_step: (B,) int, the step at which the bearings failed (-1: not
    failed).  body_peak_uplift, body_peak_horizontal: (B,) N, the largest
    F_v and |F_h| while held so far.  body_load: (B, 3) N, the low-passed load
    that (16) compares.
    """

    x: Any
    v: Any
    p: Any
    n: Any
    tag: Any
    dropped: Any
    step: Any
    error: Any
    error_step: Any
    body_x: Any
    body_q: Any
    body_v: Any
    body_omega: Any
    body_force: Any
    body_torque: Any
    body_held: Any
    body_failed_step: Any
    body_peak_uplift: Any
    body_peak_horizontal: Any
    body_load: Any
    diffused: Any = None

    @classmethod
    def from_dict(cls, d: dict) -> Frame:
        """A Frame of a dict with exactly the field names as keys (diffused
        may be left out: None)."""
        names = [f.name for f in dataclasses.fields(cls)]
        d = {"diffused": None} | d
        missing = [k for k in names if k not in d]
        unknown = [k for k in d if k not in names]
        if missing or unknown:
            raise ValueError(
                f"a frame needs exactly the keys {', '.join(names)}; "
                f"missing: {missing or 'none'}, unknown: {unknown or 'none'}"
            )
        return cls(**{k: d[k] for k in names})

    def x_of(self, *tags) -> Any:
        """The positions of this frame's particles whose tag (in this frame:
        a dropped particle is inactive) is one of ``tags``, (M, d) m."""
        return self.x[np.isin(self.tag, tags)]

    def as_dict(self) -> dict:
        """{field name: array}, the fields in order."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    def take(self, k: int) -> Frame:
        """The first ``k`` frames (leading axis F), e.g. those before an error."""
        return jax.tree_util.tree_map(lambda a: a[:k], self)


class RunWriter:
    """Appends frames to ``path``; ``RunWriter.create`` starts a new file,
    ``RunWriter.append`` continues one (restart)."""

    def __init__(self, f: h5py.File, dt: float):
        self.f = f
        self.dt = dt

    @classmethod
    def create(
        cls,
        path,
        cfg: Config,
        tag: np.ndarray,
        dt: float,
        save_every: int,
        dtype,
        bodies=None,
        densities=(),
        probes=None,
    ) -> RunWriter:
        """``bodies``: what has the bodies' ``mass`` (B,) kg and ``inertia``
        (B, 3, 3) (both are saved; e.g. ``rigid.BodyParams``), or None;
        ``densities`` (B,) kg/m^3; ``probes``: the run's ``probes.ProbeSet``
        (None: no probes/ group)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        f = h5py.File(path, "w")
        n, d = tag.shape[0], cfg.scene.dim
        f.attrs.update(
            dim=d,
            l0=cfg.numerics.l0,
            dt=dt,
            save_every=save_every,
            n_particles=n,
            config=to_toml(cfg),
            emps_jax_version=__version__,
        )
        tags = f.create_dataset("particles/tag", data=np.asarray(tag, np.int8))
        tags.attrs["names"] = TAG_NAMES
        g = f.create_group("frames")
        g.create_dataset("t", shape=(0,), maxshape=(None,), dtype="f8")
        g.create_dataset("step", shape=(0,), maxshape=(None,), dtype="i8")
        for name, shape in (("x", (n, d)), ("v", (n, d)), ("p", (n,)), ("n", (n,))):
            g.create_dataset(
                name,
                shape=(0, *shape),
                maxshape=(None, *shape),
                dtype=dtype,
                chunks=(1, *shape),
            )
        g.create_dataset(
            "tag", shape=(0, n), maxshape=(None, n), dtype="i1", chunks=(1, n)
        )
        g.create_dataset("dropped", shape=(0,), maxshape=(None,), dtype="i8")
        nb = 0 if bodies is None else int(bodies.mass.shape[0])
        if nb:
            b = f.create_group("bodies")
            for name in (*BODY_FIELDS, LOAD_FIELD):
                shape = (nb, 4 if name == "q" else 3)
                b.create_dataset(
                    name, shape=(0, *shape), maxshape=(None, *shape), dtype="f8"
                )
            for name in PER_BODY_FIELDS:
                b.create_dataset(
                    name,
                    shape=(0, nb),
                    maxshape=(None, nb),
                    dtype=bool if name == "held" else "f8",
                )
            b["failed_step"] = np.full(nb, -1, np.int64)
            b["failed_time"] = np.full(nb, np.nan)
            b["mass"] = np.asarray(bodies.mass)
            b["inertia"] = np.asarray(bodies.inertia)
            b["density"] = np.asarray(densities, float)
        if probes is not None and (len(probes.names) or nb):
            pr = f.create_group("probes")
            pr.attrs.update(
                names=list(probes.names),
                points=probes.points,
                radii=probes.radii,
                kinds=list(probes.kinds),
                every=probes.every,
            )
            pr.create_dataset("t", shape=(0,), maxshape=(None,), dtype="f8")
            pr.create_dataset("step", shape=(0,), maxshape=(None,), dtype="i8")
            shapes = {"pressure": (len(probes.names),)} if len(probes.names) else {}
            if nb:
                shapes |= {k: (nb, 3) for k in PROBE_BODY_FIELDS}
            for name, shape in shapes.items():
                pr.create_dataset(
                    name, shape=(0, *shape), maxshape=(None, *shape), dtype="f8"
                )
        f.flush()
        return cls(f, dt)

    @classmethod
    def append(cls, path) -> RunWriter:
        f = h5py.File(path, "a")
        return cls(f, float(f.attrs["dt"]))

    def write(self, frames: Frame | dict) -> None:
        """Append frames (a ``Frame`` or its ``as_dict``, leading axis F) and flush."""
        if not isinstance(frames, Frame):
            frames = Frame.from_dict(frames)
        g = self.f["frames"]
        step = np.asarray(frames.step)
        k = len(step)
        f0 = g["t"].shape[0]
        for name in ("t", "step", *FRAME_FIELDS):
            g[name].resize(f0 + k, axis=0)
        g["step"][f0:] = step
        g["t"][f0:] = step.astype(float) * self.dt
        for name in FRAME_FIELDS:
            g[name][f0:] = getattr(frames, name)
        for name in TAG_FIELDS if "tag" in g else ():  # not in older files
            g[name].resize(f0 + k, axis=0)
            g[name][f0:] = getattr(frames, name)
        if frames.diffused is not None:  # a stabilised run
            diffused = np.asarray(frames.diffused)
            if "diffused" not in g:  # frames of a file without it: NaN
                n = diffused.shape[-1]
                g.create_dataset(
                    "diffused",
                    data=np.full((f0, n), np.nan, diffused.dtype),
                    maxshape=(None, n),
                    chunks=(1, n),
                )
            g["diffused"].resize(f0 + k, axis=0)
            g["diffused"][f0:] = diffused
        if "bodies" in self.f:
            b = self.f["bodies"]
            for name in (*BODY_FIELDS, *PER_BODY_FIELDS, LOAD_FIELD):
                b[name].resize(f0 + k, axis=0)
                b[name][f0:] = getattr(frames, f"body_{name}")
            failed = np.asarray(frames.body_failed_step[-1])
            b["failed_step"][:] = failed
            b["failed_time"][:] = np.where(failed >= 0, failed * self.dt, np.nan)
        self.f.flush()

    def write_probes(self, samples: dict) -> None:
        """Append probe samples (``probes.Sampler``'s dict) and flush; a
        file without a probes/ group ignores them."""
        if "probes" not in self.f:
            return
        g = self.f["probes"]
        step = np.asarray(samples["step"])
        k, f0 = len(step), g["t"].shape[0]
        for name in g:
            g[name].resize(f0 + k, axis=0)
        g["step"][f0:] = step
        g["t"][f0:] = step.astype(float) * self.dt
        for name in g:
            if name not in ("t", "step"):
                g[name][f0:] = samples[name]
        self.f.flush()

    def close(self) -> None:
        self.f.close()


def _check(f: h5py.File, path) -> None:
    if "config" not in f.attrs or "frames" not in f or "particles/tag" not in f:
        raise RunFileError(
            f"{path} is an HDF5 file but not an emps-jax run (no config, frames or particles/tag)"
        )


def open_run(path) -> h5py.File:
    """Open a run file read-only, with a clear error if it is not one."""
    path = Path(path)
    if not path.exists():
        raise RunFileError(f"no such run file: {path}")
    try:
        f = h5py.File(path, "r")
    except OSError as e:
        raise RunFileError(f"{path} is not an HDF5 file ({e})") from None
    try:
        _check(f, path)
    except RunFileError:
        f.close()
        raise
    return f


def _read_probes(f: h5py.File) -> dict:
    if "probes" not in f:
        return {}
    g = f["probes"]
    out = {k: v[()] for k, v in g.items()}
    n = min(len(v) for v in out.values())  # a run killed between datasets
    out = {k: v[:n] for k, v in out.items()}
    out["names"] = [str(a) for a in g.attrs["names"]]
    out |= {k: g.attrs[k] for k in ("points", "radii", "every")}
    # files written before probes had a kind hold "mean" sensors only
    out["kinds"] = [str(a) for a in g.attrs.get("kinds", ["mean"] * len(out["names"]))]
    return out


class Run:
    """A run file, open for reading: ``Run.open(path)`` or ``Run(path)``, also
    a context manager (``with Run.open(path) as run:``). ``source`` may also
    be an open ``h5py.File`` of a run, which ``close`` then leaves open.

    Attributes, read once at opening (the layout: module docstring):
    path, file (the ``h5py.File``, for what is not modelled here),
    dim, l0 (m), dt (s), save_every (steps per frame), tag (N,) int8
    ``state.Tag``, times (F,) s and steps (F,) int of the frames, n_frames
    (the frames complete in every dataset), last_step (the step of the last
    frame; None without frames), config_text (the stored TOML), bodies
    (dict: every dataset of ``bodies/*``: the per-frame x (F, B, 3), q, v,
    omega, force, torque, load, held, peak_uplift, peak_horizontal and the
    per-body mass (B,) kg, inertia (B, 3, 3), density (B,), failed_step (B,)
    (-1: not failed), failed_time (B,) s (NaN: not failed); empty without
    bodies), probes (dict: every dataset of ``probes/*``, t (T,) s, step,
    pressure (T, P) Pa, force, torque, pressure_force (T, B, 3), and the
    sensors' names, points, radii, kinds and ``every``; empty in a file
    without).
    ``config``: the run's ``Config`` (parsed on first use), ``frame(k)``:
    frame k as a ``Frame``.
    Raises ``RunFileError`` for a missing file or one that is not a run.
    """

    def __init__(self, source):
        self._owned = not isinstance(source, h5py.File)
        if self._owned:
            self.path = Path(source)
            self.file = open_run(self.path)
        else:
            self.path = Path(source.filename)
            self.file = source
            _check(source, self.path)
        f = self.file
        try:
            self.dim = int(f.attrs["dim"])
            self.l0 = float(f.attrs["l0"])
            self.dt = float(f.attrs["dt"])
            self.save_every = int(f.attrs["save_every"])
            self.config_text = str(f.attrs["config"])
            self.tag = f["particles/tag"][:]
            self.times = f["frames/t"][:]
            self.steps = f["frames/step"][:]
            self.bodies = (
                {k: v[()] for k, v in f["bodies"].items()} if "bodies" in f else {}
            )
        except KeyError as e:
            self.close()
            raise RunFileError(
                f"{self.path} is an incomplete emps-jax run ({e})"
            ) from None
        self.n_frames = len(self.times)
        for name in (*TAG_FIELDS, "diffused"):
            if name in f["frames"]:  # not in older files, diffused not in all
                self.n_frames = min(self.n_frames, f["frames"][name].shape[0])
        if self.bodies:  # a run killed between writing frames/* and bodies/*
            self.n_frames = min(self.n_frames, len(self.bodies["x"]))
        self.times = self.times[: self.n_frames]
        self.steps = self.steps[: self.n_frames]
        self.last_step = int(self.steps[-1]) if self.n_frames else None
        self.probes = _read_probes(f)

    @classmethod
    def open(cls, source) -> Run:
        return cls(source)

    @functools.cached_property
    def config(self) -> Config:
        """The run's configuration (the stored TOML through ``config.from_dict``);
        ``RunFileError`` when this version cannot load it."""
        try:
            return from_stored(self.config_text, self.path)
        except (ValueError, TypeError) as e:  # ConfigError
            raise RunFileError(
                f"{self.path}: its stored configuration does not load: {e}"
            ) from None

    @property
    def n_particles(self) -> int:
        return len(self.tag)

    def frame(self, k: int) -> Frame:
        """Frame k (negative: from the end) as a ``Frame`` of NumPy arrays
        without a leading axis; ValueError naming the valid range otherwise."""
        (k,) = check_frames([k], self.n_frames, self.path)
        g = self.file["frames"]
        step = self.steps[k]
        out = {name: g[name][k] for name in FRAME_FIELDS}
        out.update(step=step, error=np.int32(0), error_step=np.int32(-1))
        if "tag" in g:
            out.update(tag=g["tag"][k], dropped=g["dropped"][k])
        else:  # a file written before particles could be dropped
            out.update(tag=self.tag, dropped=np.int64(0))
        if "diffused" in g:  # NaN: a frame written before the run kept it
            row = g["diffused"][k]
            out["diffused"] = None if np.isnan(row[0]) else row
        b = self.bodies
        if b:
            for name in (*BODY_FIELDS, *PER_BODY_FIELDS, LOAD_FIELD):
                out[f"body_{name}"] = b[name][k]
            failed = b["failed_step"]  # as of frame k
            out["body_failed_step"] = np.where(
                (failed >= 0) & (failed <= step), failed, -1
            )
        else:
            for name in (*BODY_FIELDS, LOAD_FIELD):
                out[f"body_{name}"] = np.zeros((0, 4 if name == "q" else 3))
            for name in PER_BODY_FIELDS:
                out[f"body_{name}"] = np.zeros(0, bool if name == "held" else float)
            out["body_failed_step"] = np.zeros(0, np.int64)
        return Frame.from_dict(out)

    def close(self) -> None:
        """Close the file (not one that was handed in open)."""
        if self._owned:
            self.file.close()

    def __enter__(self) -> Run:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"<Run {self.path}: {self.dim}D, {self.n_frames} frames>"


@contextlib.contextmanager
def reading(source):
    """``with reading(source) as run:`` a ``Run`` of a path, an open
    ``h5py.File`` or a ``Run``; closes only what it opened."""
    if isinstance(source, Run):
        yield source
        return
    with Run(source) as run:
        yield run


def read_config_text(path) -> str:
    with Run(path) as run:
        return run.config_text
