"""Run files: one HDF5 file per run (h5py), written on the host, never under jit.

Layout (README "Run file"):
    /                attrs: dim, l0, dt, save_every, n_particles, config (TOML text),
                     emps_jax_version
    particles/tag    (N,) int8, attr ``names``: tag names by value
    frames/t         (F,) s          frames/step  (F,) int
    frames/x         (F, N, d) m     frames/v     (F, N, d) m/s
    frames/p         (F, N) Pa       frames/n     (F, N) number density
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
Frames are appended and flushed after every chunk, so a killed run leaves a
readable file with every frame written until then.
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from . import __version__
from .config import Config, to_toml
from .state import TAG_NAMES

FRAME_FIELDS = ("x", "v", "p", "n")
BODY_FIELDS = ("x", "q", "v", "omega", "force", "torque")
PER_BODY_FIELDS = ("held", "peak_uplift", "peak_horizontal")
LOAD_FIELD = "load"  # (F, B, 3) the filtered load of (16)


class RunFileError(ValueError):
    """A file that is missing or is not an emps-jax run."""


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
    ) -> RunWriter:
        """``bodies``: the initial ``rigid.Bodies`` (mass and inertia are saved),
        ``densities`` (B,) kg/m^3."""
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
        f.flush()
        return cls(f, dt)

    @classmethod
    def append(cls, path) -> RunWriter:
        f = h5py.File(path, "a")
        return cls(f, float(f.attrs["dt"]))

    def write(self, frames: dict) -> None:
        """Append frames (leading axis F) and flush."""
        g = self.f["frames"]
        k = len(frames["step"])
        f0 = g["t"].shape[0]
        for name in ("t", "step", *FRAME_FIELDS):
            g[name].resize(f0 + k, axis=0)
        g["step"][f0:] = frames["step"]
        g["t"][f0:] = np.asarray(frames["step"], float) * self.dt
        for name in FRAME_FIELDS:
            g[name][f0:] = frames[name]
        if "bodies" in self.f:
            b = self.f["bodies"]
            for name in (*BODY_FIELDS, *PER_BODY_FIELDS, LOAD_FIELD):
                b[name].resize(f0 + k, axis=0)
                b[name][f0:] = frames[f"body_{name}"]
            failed = np.asarray(frames["body_failed_step"][-1])
            b["failed_step"][:] = failed
            b["failed_time"][:] = np.where(failed >= 0, failed * self.dt, np.nan)
        self.f.flush()

    def close(self) -> None:
        self.f.close()


def open_run(path) -> h5py.File:
    """Open a run file read-only, with a clear error if it is not one."""
    path = Path(path)
    if not path.exists():
        raise RunFileError(f"no such run file: {path}")
    try:
        f = h5py.File(path, "r")
    except OSError as e:
        raise RunFileError(f"{path} is not an HDF5 file ({e})") from None
    if "config" not in f.attrs or "frames" not in f or "particles/tag" not in f:
        f.close()
        raise RunFileError(
            f"{path} is an HDF5 file but not an emps-jax run (no config, frames or particles/tag)"
        )
    return f


def read_config_text(path) -> str:
    with open_run(path) as f:
        return str(f.attrs["config"])
