"""Run configuration: frozen dataclasses read from TOML, unknown keys rejected.

A case is a TOML file with the sections [scene], [physics], [numerics], [time]
and [output]; every key has a default here, so a case file names only what
differs. ``load`` resolves a built-in case name or a path, applies
``section.key=value`` overrides, and validates everything.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from importlib import resources
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

import tomli_w


class ConfigError(ValueError):
    """A configuration value is unknown, missing or impossible."""


@dataclasses.dataclass(frozen=True)
class Block:
    """An axis-aligned box [min, max], m; ``density`` (kg/m^3) for bodies."""

    min: tuple[float, ...]  # m, the lower corner (d numbers)
    max: tuple[float, ...]  # m, the upper corner
    density: float = 0.0  # kg/m^3 of a rigid body; unused by fluid and obstacles


@dataclasses.dataclass(frozen=True)
class Scene:
    """Geometry. The vertical axis is the last one; the tank's inner floor is at
    0 and its inner walls at 0 and ``tank[k]``; its top is open unless
    ``closed_top``. ``fluid`` blocks are water, ``obstacles`` solid walls."""

    dim: int = 2  # 2 or 3
    tank: tuple[float, ...] = (0.8, 0.2)  # m, inner size (d numbers)
    fluid: tuple[Block, ...] = ()  # water blocks {min, max}
    obstacles: tuple[Block, ...] = ()  # fixed solid boxes (wall and dummy particles)
    bodies: tuple[Block, ...] = ()  # rigid boxes {min, max, density}
    closed_top: bool = False  # a lid of wall particles on the tank
    headroom: float = (
        0.0  # m above the tank top that splashes may reach; 0: tank height
    )
    hydrostatic_start: bool = True  # start still water compressed by its weight
    # random shift of each fluid particle's start, uniform in +-jitter l0 per
    # axis: one member of an ensemble of the same scene (a single run of an
    # impact is one realisation; the spread of such members is its scatter)
    jitter: float = 0.0  # in l0, at most 0.25; 0: the lattice as built
    seed: int = 0  # of the jitter's random numbers


@dataclasses.dataclass(frozen=True)
class Physics:
    rho0: float = 1000.0  # kg/m^3
    nu: float = 1.0e-6  # m^2/s, kinematic viscosity
    g: float = 9.81  # m/s^2, along -last axis
    mach: float = 0.2  # Ma = u_max / c (eq. 10)
    u_max: float = 0.0  # m/s; 0: 2 sqrt(g H), H the tallest fluid column


@dataclasses.dataclass(frozen=True)
class Numerics:
    l0: float = 0.005  # m, particle spacing
    dtype: str = "float64"  # float32 | float64
    re_density: float = 2.1  # r_e of number density (9), in l0
    re_gradient: float = 2.1  # r_e of the pressure gradient (2), in l0
    re_laplacian: float = 2.1  # r_e of the Laplacian (3), in l0
    pressure_density: str = "rho0"  # rho dividing grad P: rho0 | local (eq. 9)
    # paper: n from (9) at every step, as Oochi et al.; stabilised: n carried
    # by the continuity counterpart of (9) with the two remedies below
    scheme: str = "paper"  # paper | stabilised
    # the pressure gradient: paper, (2) with P_i + P_j; corrected, P_j minus
    # the neighbourhood's least P (Koshizuka & Oka 1996) with the corrective
    # matrix of Khayyer & Gotoh (2011), blind to the pressure level; a held
    # deck's buoyancy no better, a still tank less still (docs/loads.md);
    # paper scheme only
    gradient: str = "paper"  # paper | corrected
    # delta of the density diffusion (Fourtakas et al. 2019, hydrostatic part
    # removed; DualSPHysics' 0.1); stabilised only, 0: off
    density_diffusion: float = 0.1
    # A of the particle shifting (Lind et al. 2012, Skillen et al. 2013;
    # DualSPHysics' 2); stabilised only, 0: off
    shifting: float = 2.0
    # div r below which a particle is at the free surface and is not shifted;
    # 0: 1.5 in 2D, 2.75 in 3D (DualSPHysics' thresholds)
    shifting_surface: float = 0.0
    # "float32": a float64 run that rounds every position it forms (r*, and
    # r^{k+1} after shifting and the bodies' move) to float32, so float32's
    # position rounding alone can be told from its arithmetic (a diagnostic,
    # docs/loads.md); "": positions kept in the run's dtype
    round_positions: str = ""
    # "float64": a float32 run that keeps positions in float64 and forms
    # each pair's x_j - x_i in float64 before rounding it to float32, the
    # rest in float32 (as DualSPHysics' double positions): float32's
    # rounding of positions, which grows as l0 falls, is gone (docs/loads.md);
    # "": positions in the run's dtype
    positions: str = ""
    dt: float = 0.0  # s; 0: from courant and the other limits
    courant: float = 0.2  # acoustic Courant number c dt / l0 when dt = 0
    max_courant: float = 0.5  # guard: larger c dt / l0 is refused
    allow_unstable_dt: bool = False  # pass the guard (stability studies only)
    wall_layers: int = 2  # wall particles with pressure, in layers
    collision_distance: float = 0.85  # in l0; 0 disables the guard
    restitution: float = 0.2  # of the collision guard: approaching pairs keep 20 %
    skin: float = 0.6  # Verlet skin, in l0
    capacity_multiplier: float = 1.3  # neighbour list head room
    neighbour_builder: str = (
        "auto"  # strips | jax-md | auto: strips from 20 000 particles
    )
    runaway_speed: float = 4.0  # in u_max: a faster particle stops the run
    # a fluid particle that leaves the domain (spray over a wall or the
    # headroom): drop, made inactive and counted while the run goes on (as
    # DualSPHysics excludes them: one droplet should not end a 3D run); stop:
    # the run stops at once with the escape message
    on_escape: str = "drop"  # drop | stop
    # the run stops anyway once more than this fraction of its fluid
    # particles has been dropped: losing that much water changes the flow
    max_dropped: float = 0.01


@dataclasses.dataclass(frozen=True)
class Time:
    t_end: float = 0.5  # s
    save_dt: float = 0.01  # s between frames
    frames_per_chunk: int = 5  # frames per jitted chunk (host checks between)
    # damped relaxation before t = 0 (bodies held): the start-up transient of a
    # lattice next to walls is damped away instead of ringing through the run
    settle: float = 0.0  # s; 0: start from the lattice as built
    settle_damping: float = 0.01  # fraction of fluid velocity removed per step


@dataclasses.dataclass(frozen=True)
class Bridge:
    """A parametric girder bridge hit by a dam-break bore (``bridge.py``).

    Axes: x is the flow direction, the last axis is vertical, and in 3D y is
    the bridge's (span) axis. The superstructure (slab and girders, composite)
    is one rigid body held by its bearings until (16) F_v > F_d; the piers are
    fixed walls. Lengths in m. Defaults: the laboratory bridge of
    ``bridge.LAB_SCALE`` (1:50 Froude scale of ``bridge.FULL_SCALE``).
    """

    enabled: bool = False  # generate the bridge, its water and its bore
    # superstructure cross-section (in the x-vertical plane)
    x: float = 1.2  # upstream edge of the deck
    deck_width: float = 0.18  # B, along the flow
    slab_thickness: float = 0.005  # at least one particle layer
    girders: int = 4  # I-girders under the slab, evenly spaced
    girder_depth: float = 0.035  # below the slab: web + bottom flange
    flange_width: float = 0.008  # bottom flange, along the flow
    flange_layers: int = 1  # bottom-flange thickness, particle layers
    web_layers: int = 1  # web thickness, particle layers
    overhang: float = 0.02  # deck edge to the outer girder's web centre
    # a plate from the slab's offshore edge down to the soffit level, one
    # particle per layer (a fairing: the overhang's chamber closed or shaded)
    fairing: bool = False
    # its horizontal run per unit drop: 0 a vertical fascia at the edge, up to
    # (overhang - flange_width / 2) / girder_depth, where it meets the flange
    # (and no plate particle on a girder's lattice cell)
    fairing_run: float = 0.0
    clearance: float = 0.04  # girder soffit above still water (or the bed if dry)
    mass_per_length: float = 4.0  # kg per m of bridge length (slab, girders, pavement)
    # along the bridge axis (3D)
    spans: int = 5
    span_length: float = 0.6  # between supports
    pier: bool = True  # piers under the supports (2D: a wall across the channel)
    pier_length: float = 0.04  # along the flow
    pier_width: float = 0.04  # along the bridge axis (3D)
    # the tsunami: a reservoir of height h0 released over still water
    reservoir_length: float = 0.6  # from the upstream tank wall to the gate
    reservoir_height: float = 0.22  # h0, the wave-height parameter
    still_water: float = 0.08  # h1 downstream of the gate (0: dry bed)
    # bearings, eq. (16), for the whole superstructure
    bearing_capacity: float = 0.5  # F_d, uplift capacity in superstructure weights
    shear_capacity: float = 0.0  # horizontal, in weights; 0: never fails in shear
    filter_time: float = 0.002  # s, low-pass of the load (16) compares; 0: raw
    # the load (16) compares: momentum, F of (13) (the bodies' momentum
    # exchange); surface, the fluid pressure integrated over the body's
    # surface plus its self-weight (quieter in a bore; docs/loads.md)
    bearing_load: str = "momentum"


@dataclasses.dataclass(frozen=True)
class Probe:
    """A pressure sensor (``[[output.probes]]``) at ``point``, Pa (0: dry).
    ``kind = "mean"``: the mean pressure of the fluid and wall particles
    within ``radius``; ``kind = "shepard"``: the fluid particles' pressure
    weighted by (1 - r^2/radius^2)^3 and normalised (a fluid-only
    interpolation, the way SPH codes sample a wall pressure); ``kind =
    "wall"``: the same interpolation of the wall particles' pressure (what a
    flush-mounted transducer reads: the pressure E-MPS gives the wall)."""

    point: tuple[float, ...]  # m, the sensor's centre (d numbers)
    radius: float = 0.0  # m; 0: 1.5 l0 ("mean") or 2 l0 ("shepard", "wall")
    name: str = ""  # "": probe<k>
    kind: str = "mean"  # "mean", "shepard" or "wall"


@dataclasses.dataclass(frozen=True)
class Output:
    dir: str = "runs/out"  # where run.h5 goes (emps run --out overrides it)
    plot: bool = True  # write snapshot.png at the end of a run
    # pressure sensors, recorded with the bodies' loads at the probe rate
    probes: tuple[Probe, ...] = ()
    # s between probe samples, each the mean of the steps since the last;
    # 0: every step (a 0.1 ms impact is not aliased by 10 ms frames)
    probe_dt: float = 0.0


@dataclasses.dataclass(frozen=True)
class Config:
    name: str = "custom"
    scene: Scene = Scene()
    physics: Physics = Physics()
    numerics: Numerics = Numerics()
    time: Time = Time()
    output: Output = Output()
    bridge: Bridge = Bridge()


SCHEMES = ("paper", "stabilised")
BEARING_LOADS = ("momentum", "surface")
GRADIENTS = ("paper", "corrected")
NEIGHBOUR_BUILDERS = ("auto", "strips", "jax-md")

# keys that earlier versions wrote into run files and that no longer exist;
# ``from_dict(..., stored=True)`` (reading a run file) passes over them
RETIRED = {"numerics": ("pair_block", "pair_layout")}

SECTIONS = {
    "scene": Scene,
    "physics": Physics,
    "numerics": Numerics,
    "time": Time,
    "output": Output,
    "bridge": Bridge,
}


def builtin_cases() -> dict[str, str]:
    """Name -> one-line description of each built-in case."""
    out = {}
    for path in sorted(resources.files("emps_jax.cases").iterdir()):
        if path.name.endswith(".toml"):
            text = path.read_text()
            first = text.splitlines()[0].lstrip("# ").strip() if text else ""
            out[path.name[:-5]] = first
    return out


BLOCK_KEYS = {
    "fluid": ("min", "max"),
    "obstacles": ("min", "max"),
    "bodies": ("min", "max", "density"),
}


PROBE_KINDS = ("mean", "shepard", "wall")


def _probes(value: Any) -> tuple[Probe, ...]:
    """[[output.probes]] tables -> Probes, refusing unknown or bad keys."""
    if not isinstance(value, list):
        raise ConfigError(
            "output.probes must be a list of tables {point = [...], radius = ..., name = ...}"
        )
    out = []
    for k, item in enumerate(value):
        where = f"output.probes[{k}]"
        if not isinstance(item, dict) or "point" not in item:
            raise ConfigError(f"{where} must be a table with a point, got {item!r}")
        unknown = set(item) - {"point", "radius", "name", "kind"}
        if unknown:
            raise ConfigError(
                f"unknown key {where}.{sorted(unknown)[0]}; known: point, radius, name, kind"
            )
        point = item["point"]
        if not isinstance(point, list) or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in point
        ):
            raise ConfigError(f"{where}.point must be a list of numbers, got {point!r}")
        radius = item.get("radius", 0.0)
        if not isinstance(radius, (int, float)) or radius < 0:
            raise ConfigError(f"{where}.radius must be a number >= 0, got {radius!r}")
        name = item.get("name", "")
        if not isinstance(name, str):
            raise ConfigError(f"{where}.name must be a string, got {name!r}")
        kind = item.get("kind", "mean")
        if kind not in PROBE_KINDS:
            raise ConfigError(
                f"{where}.kind must be one of {', '.join(PROBE_KINDS)}, got {kind!r}"
            )
        out.append(Probe(tuple(float(v) for v in point), float(radius), name, kind))
    return tuple(out)


def _coerce(section: str, field: dataclasses.Field, value: Any) -> Any:
    where = f"{section}.{field.name}"
    default = field.default
    if section == "output" and field.name == "probes":
        return _probes(value)
    if field.name in BLOCK_KEYS:
        keys = BLOCK_KEYS[field.name]
        if not isinstance(value, list):
            raise ConfigError(
                f"{where} must be a list of tables with keys {', '.join(keys)}"
            )
        blocks = []
        for k, item in enumerate(value):
            if not isinstance(item, dict) or set(item) != set(keys):
                raise ConfigError(
                    f"{where}[{k}] must have exactly the keys {', '.join(keys)}, got {item!r}"
                )
            blocks.append(
                Block(
                    tuple(float(v) for v in item["min"]),
                    tuple(float(v) for v in item["max"]),
                    float(item.get("density", 0.0)),
                )
            )
        return tuple(blocks)
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ConfigError(f"{where} must be true or false, got {value!r}")
        return value
    if isinstance(default, tuple):
        if not isinstance(value, list) or not all(
            isinstance(v, (int, float)) for v in value
        ):
            raise ConfigError(f"{where} must be a list of numbers, got {value!r}")
        return tuple(float(v) for v in value)
    if isinstance(default, int):
        if not isinstance(value, int) or isinstance(value, bool):
            raise ConfigError(f"{where} must be an integer, got {value!r}")
        return value
    if isinstance(default, float):
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            raise ConfigError(f"{where} must be a number, got {value!r}")
        return float(value)
    if not isinstance(value, str):
        raise ConfigError(f"{where} must be a string, got {value!r}")
    return value


def from_dict(data: dict, name: str = "custom", stored: bool = False) -> Config:
    """Build and validate a Config; unknown sections or keys raise ConfigError.
    stored: the configuration comes from a run file written by an earlier
    version; its ``RETIRED`` keys are passed over."""
    kwargs: dict[str, Any] = {"name": name}
    for section, values in data.items():
        if section == "name":
            kwargs["name"] = str(values)
            continue
        if section not in SECTIONS:
            raise ConfigError(
                f"unknown section [{section}]; known: {', '.join(SECTIONS)}"
            )
        cls = SECTIONS[section]
        fields = {f.name: f for f in dataclasses.fields(cls)}
        if stored:
            values = {
                k: v for k, v in values.items() if k not in RETIRED.get(section, ())
            }
        unknown = set(values) - set(fields)
        if unknown:
            raise ConfigError(
                f"unknown key {section}.{sorted(unknown)[0]}; known keys of [{section}]: "
                + ", ".join(fields)
            )
        kwargs[section] = cls(
            **{k: _coerce(section, fields[k], v) for k, v in values.items()}
        )
    cfg = Config(**kwargs)
    validate(cfg)
    return cfg


def to_dict(cfg: Config) -> dict:
    out: dict[str, Any] = {"name": cfg.name}
    for section in SECTIONS:
        values = dataclasses.asdict(getattr(cfg, section))
        out[section] = {
            k: (list(v) if isinstance(v, tuple) else v) for k, v in values.items()
        }
    for key, names in BLOCK_KEYS.items():
        out["scene"][key] = [{n: b[n] for n in names} for b in out["scene"][key]]
        for b in out["scene"][key]:
            b["min"], b["max"] = list(b["min"]), list(b["max"])
    for probe in out["output"]["probes"]:
        probe["point"] = list(probe["point"])
    return out


def to_toml(cfg: Config) -> str:
    """The full resolved configuration as TOML text (round-trips via from_dict)."""
    return tomli_w.dumps(to_dict(cfg))


def parse_override(text: str) -> tuple[str, str, Any]:
    """'section.key=value' -> (section, key, value); value parsed as TOML,
    bare words as strings."""
    if "=" not in text or "." not in text.split("=", 1)[0]:
        raise ConfigError(f"--set expects section.key=value, got {text!r}")
    path, raw = text.split("=", 1)
    section, key = path.strip().split(".", 1)
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return section, key, value


def parse_toml(text: str, source) -> dict:
    """The TOML ``text`` as a dict; ConfigError naming ``source`` (a file),
    line and column when it does not parse."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{source}: {e}") from None


def apply_overrides(data: dict, overrides) -> dict:
    """``data`` (a configuration dict) with each ``section.key=value`` of
    ``overrides`` set in it (in place); returns it."""
    for text in overrides:
        section, key, value = parse_override(text)
        data.setdefault(section, {})[key] = value
    return data


def load(
    case: str | None = None, overrides: list[str] | tuple[str, ...] = ()
) -> Config:
    """A built-in case name (default ``dam_break_2d``) or a path to a TOML file,
    with ``section.key=value`` overrides applied, validated."""
    case = case or "dam_break_2d"
    path = Path(case)
    if path.suffix == ".toml" or path.exists():
        if not path.exists():
            raise ConfigError(f"no such case file: {case}")
        data, name = parse_toml(path.read_text(), path), path.stem
    else:
        cases = builtin_cases()
        if case not in cases:
            raise ConfigError(
                f"unknown case {case!r}; built-in cases: {', '.join(cases)}"
            )
        text = resources.files("emps_jax.cases").joinpath(f"{case}.toml").read_text()
        data, name = parse_toml(text, f"built-in case {case}"), case
    apply_overrides(data, overrides)
    return from_dict(data, name=data.pop("name", name))


def from_stored(text: str, source, overrides=()) -> Config:
    """The configuration a run file stored (its TOML ``text``; ``source``
    names the file in errors), with ``overrides`` applied; the keys that
    earlier versions wrote and this one retired are passed over."""
    data = apply_overrides(parse_toml(text, source), overrides)
    return from_dict(data, name=data.pop("name", Path(source).stem), stored=True)


def _one_of(key: str, value, allowed) -> None:
    """Reject a ``value`` of ``key`` that is not one of ``allowed``."""
    if value not in allowed:
        names = ", ".join(repr(a) for a in allowed)
        raise ConfigError(f"{key} must be one of {names}, got {value!r}")


def _positive(where: str, value: float) -> None:
    if not value > 0:
        raise ConfigError(f"{where} must be positive, got {value}")


def validate_scene(cfg: Config) -> None:
    """Reject impossible blocks of ``cfg.scene`` (for a bridge: of the scene
    that ``bridge.expand`` makes), naming the key and value."""
    s, l0 = cfg.scene, cfg.numerics.l0
    if not s.fluid:
        raise ConfigError(
            "scene.fluid is empty: give at least one {min = [...], max = [...]} block"
        )
    for key in BLOCK_KEYS:
        for k, b in enumerate(getattr(s, key)):
            if len(b.min) != s.dim or len(b.max) != s.dim:
                raise ConfigError(
                    f"scene.{key}[{k}] needs {s.dim} coordinates in min and max"
                )
            for a in range(s.dim):
                if not b.max[a] > b.min[a]:
                    raise ConfigError(
                        f"scene.{key}[{k}] has max[{a}] = {b.max[a]} <= min[{a}] = {b.min[a]} (negative size)"
                    )
    for k, b in enumerate(s.bodies):
        if not b.density > 0:
            raise ConfigError(
                f"scene.bodies[{k}].density must be positive, got {b.density}"
            )
    eps = 1e-9
    for k, b in enumerate(s.fluid):
        for a in range(s.dim):
            if b.min[a] < -eps or b.max[a] > s.tank[a] + eps:
                raise ConfigError(
                    f"scene.fluid[{k}] reaches {b.min[a]}..{b.max[a]} on axis {a}, outside the "
                    f"tank 0..{s.tank[a]}: move the block or enlarge scene.tank"
                )
    smallest = min(min(b.max[a] - b.min[a] for a in range(s.dim)) for b in s.fluid)
    if smallest < l0:
        raise ConfigError(
            f"numerics.l0 = {l0} m is larger than the thinnest fluid block ({smallest} m): lower l0"
        )


def validate(cfg: Config) -> None:
    """Reject impossible values with a message that names key and value.
    The ``[bridge]`` section is checked by ``bridge.validate`` (the bridge
    builds on the configuration, not the reverse); ``build.build`` and
    ``emps run`` call it."""
    s, ph, nu, tm = cfg.scene, cfg.physics, cfg.numerics, cfg.time
    if s.dim not in (2, 3):
        raise ConfigError(f"scene.dim must be 2 or 3, got {s.dim}")
    if len(s.tank) != s.dim:
        raise ConfigError(
            f"scene.tank must have {s.dim} sizes for dim = {s.dim}, got {list(s.tank)}"
        )
    for k, size in enumerate(s.tank):
        _positive(f"scene.tank[{k}]", size)
    if s.headroom < 0:
        raise ConfigError(f"scene.headroom must be >= 0, got {s.headroom}")
    if not 0 <= s.jitter <= 0.25:
        raise ConfigError(
            f"scene.jitter must be in [0, 0.25] (l0), got {s.jitter}: at most "
            "0.25 keeps every pair of particles at least l0/2 apart"
        )
    if not cfg.bridge.enabled:  # a bridge's scene is checked by bridge.validate
        validate_scene(cfg)
    for key in ("rho0", "g", "mach"):
        _positive(f"physics.{key}", getattr(ph, key))
    if ph.nu < 0 or ph.u_max < 0:
        raise ConfigError(
            f"physics.nu and physics.u_max must be >= 0, got {ph.nu}, {ph.u_max}"
        )
    for key in (
        "l0",
        "re_density",
        "re_gradient",
        "re_laplacian",
        "courant",
        "max_courant",
        "skin",
        "capacity_multiplier",
        "runaway_speed",
    ):
        _positive(f"numerics.{key}", getattr(nu, key))
    choices = (
        ("numerics.dtype", nu.dtype, ("float32", "float64")),
        ("numerics.round_positions", nu.round_positions, ("", "float32")),
        ("numerics.positions", nu.positions, ("", "float64")),
        ("numerics.neighbour_builder", nu.neighbour_builder, NEIGHBOUR_BUILDERS),
        ("numerics.scheme", nu.scheme, SCHEMES),
        ("numerics.gradient", nu.gradient, GRADIENTS),
        ("numerics.on_escape", nu.on_escape, ("drop", "stop")),
        ("numerics.pressure_density", nu.pressure_density, ("rho0", "local")),
        ("bridge.bearing_load", cfg.bridge.bearing_load, BEARING_LOADS),
    )
    for key, value, allowed in choices:
        _one_of(key, value, allowed)
    # each precision setting changes the other dtype only
    for key, value, dtype, why in (
        ("round_positions", nu.round_positions, "float64", "rounds them already"),
        ("positions", nu.positions, "float32", "keeps them in float64 already"),
    ):
        if value and nu.dtype != dtype:
            raise ConfigError(
                f"numerics.{key} = {value!r} is for {dtype} runs (a {nu.dtype} run "
                f"{why}), got numerics.dtype = {nu.dtype!r}: set numerics.{key} = ''"
            )
    if nu.gradient == "corrected" and nu.scheme != "paper":
        raise ConfigError(
            "numerics.gradient = 'corrected' is built for numerics.scheme = 'paper' "
            f"only, got scheme {nu.scheme!r}: set numerics.gradient = 'paper' or "
            "numerics.scheme = 'paper'"
        )
    for key in ("density_diffusion", "shifting", "shifting_surface"):
        if getattr(nu, key) < 0:
            raise ConfigError(
                f"numerics.{key} must be >= 0 (0 switches it off), got {getattr(nu, key)}"
            )
    if not 0 <= nu.max_dropped < 1:
        raise ConfigError(
            f"numerics.max_dropped must lie in [0, 1) (a fraction of the fluid "
            f"particles), got {nu.max_dropped}"
        )
    for key in ("re_density", "re_gradient", "re_laplacian"):
        if getattr(nu, key) <= 1.0:
            raise ConfigError(
                f"numerics.{key} = {getattr(nu, key)} l0 reaches no neighbour: use > 1 (2.1 is usual)"
            )
    if nu.dt < 0 or nu.collision_distance < 0 or not 0 <= nu.restitution <= 1:
        raise ConfigError(
            "numerics.dt and collision_distance must be >= 0 and restitution in [0, 1]"
        )
    if nu.wall_layers < 1:
        raise ConfigError(f"numerics.wall_layers must be >= 1, got {nu.wall_layers}")
    if nu.capacity_multiplier < 1:
        raise ConfigError(
            f"numerics.capacity_multiplier must be >= 1, got {nu.capacity_multiplier}"
        )
    if cfg.output.probe_dt < 0:
        raise ConfigError(f"output.probe_dt must be >= 0, got {cfg.output.probe_dt}")
    for k, probe in enumerate(cfg.output.probes):
        if len(probe.point) != s.dim:
            raise ConfigError(
                f"output.probes[{k}].point needs {s.dim} coordinates, got {list(probe.point)}"
            )
    _positive("time.t_end", tm.t_end)
    _positive("time.save_dt", tm.save_dt)
    if tm.settle < 0 or not 0 < tm.settle_damping < 1:
        raise ConfigError(
            f"time.settle must be >= 0 and time.settle_damping in (0, 1), got "
            f"{tm.settle}, {tm.settle_damping}"
        )
    if tm.frames_per_chunk < 1:
        raise ConfigError(
            f"time.frames_per_chunk must be >= 1, got {tm.frames_per_chunk}"
        )
    if tm.save_dt > tm.t_end:
        raise ConfigError(
            f"time.save_dt = {tm.save_dt} s is longer than time.t_end = {tm.t_end} s"
        )
    if math.isnan(nu.l0):  # pragma: no cover
        raise ConfigError("numerics.l0 is NaN")
