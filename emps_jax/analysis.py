"""Measurements on saved frames (NumPy, host side): surge front, pressures;
the published data of the repository's ``data/`` folder."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from .state import Tag


def surge_front(
    x: np.ndarray, tag: np.ndarray, l0: float, min_neighbours: int = 2
) -> float:
    """Leading edge of the fluid along axis 0, m: the largest x of a fluid
    particle that has at least ``min_neighbours`` fluid neighbours within
    2.1 l0 (so that a lone droplet ahead of the front does not count).
    In 3D, the front is averaged across the width (axis 1) in strips of 2 l0."""
    fl = x[tag == Tag.FLUID]
    counts = cKDTree(fl).query_ball_point(fl, 2.1 * l0, return_length=True) - 1
    fl = fl[counts >= min_neighbours]
    if fl.shape[1] == 2:
        return float(fl[:, 0].max())
    strips = np.floor(fl[:, 1] / (2 * l0)).astype(int)
    fronts = [fl[strips == s, 0].max() for s in np.unique(strips)]
    return float(np.mean(fronts))


def rms_with_shift(
    t_sim: np.ndarray,
    z_sim: np.ndarray,
    t_exp: np.ndarray,
    z_exp: np.ndarray,
    max_shift: float,
) -> tuple[float, float, float]:
    """RMS of z_sim(t - s) - z_exp(t) over the experiment's t: with s = 0, and
    with the s in [0, max_shift] that minimises it (the experiment lags because
    its gate takes time to open). Returns (rms_no_shift, rms_best, best_s)."""

    def rms(s):
        return float(
            np.sqrt(np.mean((np.interp(t_exp - s, t_sim, z_sim) - z_exp) ** 2))
        )

    shifts = np.linspace(0.0, max_shift, int(round(max_shift / 0.005)) + 1)
    values = [rms(s) for s in shifts]
    k = int(np.argmin(values))
    return rms(0.0), values[k], float(shifts[k])


DATA_DIR = Path(__file__).resolve().parents[1] / "data"


def data_path(name: str) -> Path:
    """Path of the file ``name`` of the repository's ``data/`` folder (the
    published measurements the validation compares against; ``data/README.md``
    describes them). Raises FileNotFoundError naming the path if absent."""
    path = DATA_DIR / name
    if not path.is_file():
        raise FileNotFoundError(
            f"validation data file {path} not found (expected in {DATA_DIR})"
        )
    return path


def load_dataset(name: str) -> dict[str, np.ndarray]:
    """The columns of the data file ``name`` of ``data/`` (``load_csv``)."""
    return load_csv(data_path(name))


def load_csv(path) -> dict[str, np.ndarray]:
    """A data file like those of ``data/``: '#' header lines, then a line of
    comma-separated column names, then rows of numbers. {name: (rows,)}."""
    lines = [
        ln
        for ln in Path(path).read_text().splitlines()
        if ln and not ln.startswith("#")
    ]
    names = lines[0].split(",")
    rows = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])
    return {n: rows[:, k] for k, n in enumerate(names)}


def floor_pressure(
    x: np.ndarray, tag: np.ndarray, p: np.ndarray, l0: float, inner=None
):
    """Pressures at the tank floor (vertical coordinate 0), Pa: the mean over
    the bottom fluid row (centres at +l0/2), the mean over the first wall layer
    (-l0/2), and their mean, the linear interpolation to the face between them.
    ``inner``: optional (N,) bool that restricts the particles (for example
    away from side walls). Returns (fluid_row, wall_layer, floor)."""
    keep = np.ones(len(tag), bool) if inner is None else inner
    z = x[:, -1]
    fluid_row = keep & (tag == Tag.FLUID) & (np.abs(z - 0.5 * l0) < 0.5 * l0)
    wall_row = keep & (tag == Tag.WALL) & (np.abs(z + 0.5 * l0) < 0.25 * l0)
    pf, pw = float(p[fluid_row].mean()), float(p[wall_row].mean())
    return pf, pw, 0.5 * (pf + pw)


def dam_break_bore(h0: float, h1: float, g: float = 9.81) -> dict[str, float]:
    """Shallow-water dam break of depth h0 onto still water h1 > 0 (Stoker
    1957): the depth h_m and speed u_m behind the bore and the bore's speed U,
    from the rarefaction u_m = 2 (sqrt(g h0) - sqrt(g h_m)) and the bore
    relations U = sqrt(g h_m (h_m + h1) / (2 h1)), u_m = U (1 - h1 / h_m).
    On a dry bed (h1 = 0) the Ritter front speed 2 sqrt(g h0). m, m/s."""
    if h1 <= 0:
        return {"h_m": 0.0, "u_m": 2 * np.sqrt(g * h0), "U": 2 * np.sqrt(g * h0)}

    def mismatch(hm):
        u_bore = np.sqrt(g * hm * (hm + h1) / (2 * h1)) * (1 - h1 / hm)
        return 2 * (np.sqrt(g * h0) - np.sqrt(g * hm)) - u_bore

    lo, hi = h1, h0
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if mismatch(mid) > 0 else (lo, mid)
    hm = 0.5 * (lo + hi)
    big_u = float(np.sqrt(g * hm * (hm + h1) / (2 * h1)))
    return {"h_m": float(hm), "u_m": big_u * (1 - h1 / hm), "U": big_u}


def gauge(
    x: np.ndarray, v: np.ndarray, tag: np.ndarray, x_gauge: float, l0: float
) -> tuple[float, float]:
    """Flow depth (m) and depth-averaged horizontal velocity (m/s) at x_gauge,
    from the fluid particles within l0 of it in x: depth = highest particle
    centre + l0/2 (0 and 0 where the bed is dry). 2D frames."""
    near = (tag == Tag.FLUID) & (np.abs(x[:, 0] - x_gauge) < l0)
    if not near.any():
        return 0.0, 0.0
    return float(x[near, -1].max() + 0.5 * l0), float(v[near, 0].mean())


def drag_coefficient_jra(width: float, depth: float) -> float:
    """C_d of a bridge deck in a current, Japanese Specifications for Highway
    Bridges: 2.1 - 0.1 B/D for 1 <= B/D < 8, 1.3 for B/D >= 8 (B the deck
    width along the flow, D its depth)."""
    ratio = width / depth
    if ratio < 1:
        raise ValueError(f"B/D = {ratio:.3g} < 1 is outside the rule's range")
    return 2.1 - 0.1 * ratio if ratio < 8 else 1.3


def hydrostatic_push(
    h_up: float, h_down: float, z0: float, z1: float, rho: float, g: float
) -> float:
    """Net horizontal push, N per m, of still water standing at h_up on one
    side of a face spanning z0..z1 (m, z0 < z1) and at h_down on the other:
    rho g int_z0^z1 [(h_up - z)+ - (h_down - z)+] dz."""

    def head_area(h):  # int_z0^top (h - z) dz, top = the wetted part's top
        top = np.clip(h, z0, z1)
        return h * (top - z0) - 0.5 * (top * top - z0 * z0)

    return float(rho * g * (head_area(h_up) - head_area(h_down)))


def probe_pressure(
    x: np.ndarray, tag: np.ndarray, p: np.ndarray, point, radius: float
) -> float:
    """A pressure sensor at ``point`` (d,) m: the mean pressure of the fluid
    and wall particles within ``radius`` m of it, Pa (0 if none: the sensor is
    dry). x (N, d), tag (N,), p (N,) of one frame."""
    near = (tag == Tag.FLUID) | (tag == Tag.WALL)
    near &= np.sum((x - np.asarray(point)) ** 2, axis=1) < radius**2
    return float(p[near].mean()) if near.any() else 0.0


def running_mean(y: np.ndarray, width: int) -> np.ndarray:
    """Centred running mean of ``width`` samples (shorter at the ends)."""
    if width <= 1:
        return np.asarray(y, float)
    kernel = np.ones(width)
    return np.convolve(y, kernel, "same") / np.convolve(np.ones(len(y)), kernel, "same")


def rotation_angle_deg(q: np.ndarray) -> np.ndarray:
    """Size of the rotation of unit quaternions q (..., 4) (w, x, y, z), about
    whatever axis, in degrees (0 to 180): 2 arcsin |(x, y, z)|."""
    vector = np.linalg.norm(np.asarray(q)[..., 1:], axis=-1)
    return np.degrees(2 * np.arcsin(np.clip(vector, 0.0, 1.0)))
