"""A parametric I-girder bridge and the dam-break bore that hits it.

The ``[bridge]`` section of a case (``config.Bridge``) becomes boxes on the
particle lattice: the superstructure (slab over ``girders`` I-girders, each a
web and a bottom flange; the top flange is merged into the slab) as one rigid
body, the piers as fixed walls, and the water as a reservoir of height h0
released over still water of depth h1. Axes: x along the flow, the last axis
vertical, y (3D) along the bridge. Thicknesses snap to whole particle layers
(the slab to at least one), every box face to a lattice face, so that the
particle count of a design is fixed by its layer counts and spacing.

Default numbers (``FULL_SCALE``): a two-lane continuous steel I-girder bridge
of the kind the 2011 Tohoku tsunami washed away, with typical proportions
rather than one particular bridge: 5 spans of 30 m; deck 9 m wide with a
0.25 m reinforced-concrete slab on 4 girders 1.75 m deep (span / 17), 1 m
overhangs; soffit 2 m above still water 4 m deep; superstructure mass
10 t per metre of bridge (slab 5.6 t, pavement 1.5 t, steel 2.5 t, railings
and the rest); piers 2 m thick. ``LAB_SCALE`` is that bridge at 1:50 Froude
scale (lengths / 50, mass per length / 50^2, forces per length / 50^2, times
/ sqrt(50)), which ``config.Bridge`` uses as its defaults.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .config import Block, Bridge, Config, ConfigError, validate_scene

FULL_SCALE = {
    "deck_width": 9.0,
    "slab_thickness": 0.25,
    "girders": 4,
    "girder_depth": 1.75,
    "flange_width": 0.4,
    "overhang": 1.0,
    "clearance": 2.0,
    "still_water": 4.0,
    "mass_per_length": 10000.0,
    "spans": 5,
    "span_length": 30.0,
    "pier_length": 2.0,
    "pier_width": 2.0,
}


def froude_scaled(full: dict, scale: float) -> dict:
    """Lengths / scale, mass per length / scale^2 (Froude similarity)."""
    out = {}
    for key, value in full.items():
        if key in ("girders", "spans"):
            out[key] = value
        elif key == "mass_per_length":
            out[key] = value / scale**2
        else:
            out[key] = value / scale
    return out


LAB_SCALE = froude_scaled(FULL_SCALE, 50.0)

# Overrides of the bridge_section_2d case for studies that must run small
# (tests, notebooks, design experiments), in ``config.load``'s form:
# SMALL_VARIANT, l0 = 12 mm, a 0.5 m channel, the deck 12 mm downstream of a
# 0.2 m reservoir and 12 mm above the water (about 1000 particles);
# DESIGN_VARIANT, l0 = 8 mm, a 0.8 m channel, the deck 0.15 m downstream of
# a 0.3 m reservoir (about 2400 particles; experiments/design).
SMALL_VARIANT = (
    "numerics.l0=0.012",
    "scene.tank=[0.5, 0.3]",
    "bridge.reservoir_length=0.2",
    "bridge.x=0.212",
    "bridge.clearance=0.012",
)
DESIGN_VARIANT = (
    "numerics.l0=0.008",
    "scene.tank=[0.8, 0.3]",
    "bridge.reservoir_length=0.3",
    "bridge.x=0.45",
)


def face(z: float, l0: float) -> float:
    """The lattice face (a multiple of l0) nearest to z."""
    return round(z / l0) * l0


def _centred(x: float, layers: int, centre: float, l0: float) -> float:
    """Lower face of a box ``layers`` l0 wide centred as near to x as the
    lattice allows, placed mirror-symmetrically about ``centre`` (a lattice
    face or cell centre) so that a symmetric design stays symmetric."""
    e = (round(2.0 * (centre - 0.5 * layers * l0) / l0) % 2) / 2.0  # 0 or 1/2
    s = round((x - centre) / l0, 9)  # exact ties fall the same way on both sides
    d = math.copysign(math.floor(abs(s) + e + 0.5) - e, s if s != 0 else 1.0)
    return centre + d * l0 - 0.5 * layers * l0


def _layers(thickness: float, l0: float) -> int:
    return max(1, round(thickness / l0))


def _wing_layers(b: Bridge, l0: float) -> int:
    """Whole layers by which the bottom flange overhangs its web on each
    side (0: the flange is as wide as the web)."""
    return max(0, round((b.flange_width - b.web_layers * l0) / (2 * l0)))


def soffit(b: Bridge, l0: float) -> float:
    """Height of the girders' underside above the bed, m, on a lattice face."""
    return face(b.still_water + b.clearance, l0)


def girder_centres(b: Bridge) -> list[float]:
    """x of each girder's web centre, m: the outer ones ``overhang`` in from
    the deck edges, the rest evenly between."""
    if b.girders == 1:
        return [b.x + 0.5 * b.deck_width]
    inner = b.deck_width - 2.0 * b.overhang
    return [b.x + b.overhang + k * inner / (b.girders - 1) for k in range(b.girders)]


def deck_span(cfg: Config) -> tuple[float, float]:
    """(y_start, y_end) of the superstructure along the bridge axis (3D), m:
    the bridge centred in the channel, one particle spacing clear of the side
    walls (an expansion joint) when it spans wall to wall."""
    b, l0 = cfg.bridge, cfg.numerics.l0
    width = cfg.scene.tank[1]
    length = b.spans * b.span_length
    y0 = face(0.5 * (width - length), l0)
    return max(y0, l0), min(y0 + face(length, l0), width - l0)


def _box(lo: list[float], hi: list[float], density: float = 0.0) -> Block:
    return Block(tuple(lo), tuple(hi), density)


def superstructure(cfg: Config) -> list[Block]:
    """The slab and girders as boxes (their union is one rigid body)."""
    b, l0, dim = cfg.bridge, cfg.numerics.l0, cfg.scene.dim
    z_s = soffit(b, l0)
    z_slab = z_s + face(b.girder_depth, l0)
    z_top = z_slab + _layers(b.slab_thickness, l0) * l0
    across = [deck_span(cfg)] if dim == 3 else []

    def box(x0, x1, z0, z1):
        lo = [x0] + [a for a, _ in across] + [z0]
        hi = [x1] + [c for _, c in across] + [z1]
        return _box(lo, hi)

    x0, x1 = face(b.x, l0), face(b.x + b.deck_width, l0)
    boxes = [box(x0, x1, z_slab, z_top)]
    web = b.web_layers * l0
    # the flange overhangs the web by whole layers on both sides
    wing = _wing_layers(b, l0) * l0
    z_flange = z_s + b.flange_layers * l0
    for xc in girder_centres(b):
        left = _centred(xc, b.web_layers, 0.5 * (x0 + x1), l0)
        boxes.append(box(left, left + web, z_flange, z_slab))
        boxes.append(box(left - wing, left + web + wing, z_s, z_flange))
    for lo, hi in fairing_cells(cfg):
        boxes.append(box(lo[0], hi[0], lo[1], hi[1]))
    return boxes


def fairing_room(overhang, flange_width):
    """How far in from the deck edge the fairing's foot may reach: to the
    first girder's flange, overhang - flange_width / 2 (m; floats or
    arrays, as ``bridge.validate`` and ``design`` use it)."""
    return overhang - 0.5 * flange_width


def fairing_cells(cfg: Config) -> list[tuple[tuple[float, float], tuple[float, float]]]:
    """((x_lo, z_lo), (x_hi, z_hi)) of the fairing's lattice cells, one per
    layer from the soffit to the slab's underside, each at the cell nearest
    the plate x = x_edge + (z_slab - z) * fairing_run (x_edge: the deck's
    offshore edge, the first cell inside it); [] without a fairing. The
    superstructure is the union of its boxes, so a cell that a girder
    already holds adds nothing."""
    b, l0 = cfg.bridge, cfg.numerics.l0
    if not b.fairing:
        return []
    z_s = soffit(b, l0)
    z_slab = z_s + face(b.girder_depth, l0)
    x_edge = face(b.x, l0)
    out = []
    for j in range(round((z_slab - z_s) / l0)):
        z = z_s + (j + 0.5) * l0
        x = x_edge + 0.5 * l0 + (z_slab - z) * b.fairing_run
        lo = x_edge + math.floor((x - x_edge) / l0) * l0
        out.append(((lo, z_s + j * l0), (lo + l0, z_s + (j + 1) * l0)))
    return out


def _fairing_clear_of_girders(cfg: Config) -> None:
    """Refuse a fairing whose lattice cell is also a girder's: the union of
    the boxes would merge the two into one particle, so the plate would lack
    it (and a design that slides the plate would open a hole at its foot)."""
    b, l0 = cfg.bridge, cfg.numerics.l0
    girders = superstructure(cfg)[1 : 1 + 2 * b.girders]  # web, flange each
    for layer, (lo, hi) in enumerate(fairing_cells(cfg)):
        # boxes on lattice faces share a particle where one holds the
        # other's cell centre (the section's plane: x and the vertical)
        centre = 0.5 * (np.asarray(lo) + np.asarray(hi))
        for k, g in enumerate(girders):
            g_lo, g_hi = np.asarray(g.min)[[0, -1]], np.asarray(g.max)[[0, -1]]
            if np.all((centre > g_lo) & (centre < g_hi)):
                part = "web" if k % 2 == 0 else "flange"
                raise ConfigError(
                    f"bridge.fairing_run = {b.fairing_run} puts the fairing's particle "
                    f"{layer + 1} above the soffit on girder {k // 2 + 1}'s {part} "
                    f"at l0 = {l0} m, where the two would be one particle: lower "
                    "bridge.fairing_run, narrow bridge.flange_width or widen "
                    "bridge.overhang"
                )


def piers(cfg: Config) -> list[Block]:
    """Fixed wall boxes from the bed to the soffit under the deck centre: in
    3D one at each interior support and, when the bridge does not reach the
    side walls, at both ends (else the walls are its abutments); in 2D one
    wall across the channel."""
    b, l0, dim = cfg.bridge, cfg.numerics.l0, cfg.scene.dim
    if not b.pier:
        return []
    xc = 0.5 * (face(b.x, l0) + face(b.x + b.deck_width, l0))
    x0 = _centred(xc, _layers(b.pier_length, l0), xc, l0)
    x1 = x0 + _layers(b.pier_length, l0) * l0
    top = soffit(b, l0)
    if dim == 2:
        return [_box([x0, -l0], [x1, top])]
    y_start, y_end = deck_span(cfg)
    supports = [y_start + k * b.span_length for k in range(1, b.spans)]
    width = cfg.scene.tank[1]
    if y_start > 2 * l0:
        supports = [y_start + 0.5 * b.pier_width, *supports]
    if y_end < width - 2 * l0:
        supports = [*supports, y_end - 0.5 * b.pier_width]
    out = []
    for yc in supports:
        y0 = face(yc - 0.5 * b.pier_width, l0)
        out.append(_box([x0, y0, -l0], [x1, y0 + face(b.pier_width, l0), top]))
    return out


def water(cfg: Config) -> list[Block]:
    """The reservoir [0, reservoir_length] x [0, h0] and the still water
    downstream of it (depth h1, omitted on a dry bed)."""
    b, s = cfg.bridge, cfg.scene
    across_lo = [0.0] * (s.dim - 2)
    across_hi = list(s.tank[1:-1])
    out = []
    if b.reservoir_length > 0 and b.reservoir_height > 0:
        out.append(
            _box(
                [0.0, *across_lo, 0.0],
                [b.reservoir_length, *across_hi, b.reservoir_height],
            )
        )
    if b.still_water > 0:
        out.append(
            _box(
                [b.reservoir_length, *across_lo, 0.0],
                [s.tank[0], *across_hi, b.still_water],
            )
        )
    return out


def expand(cfg: Config) -> Config:
    """The configuration with the bridge's water added to ``scene.fluid`` and
    its piers to ``scene.obstacles`` (the superstructure is added by
    ``scene.build`` as the last body). Unchanged when the bridge is off."""
    if not cfg.bridge.enabled:
        return cfg
    s = cfg.scene
    scene = dataclasses.replace(
        s,
        fluid=(*s.fluid, *water(cfg)),
        obstacles=(*s.obstacles, *piers(cfg)),
    )
    return dataclasses.replace(cfg, scene=scene)


def superstructure_mass(cfg: Config) -> float:
    """Mass of the superstructure, kg (per metre of bridge in 2D)."""
    b = cfg.bridge
    if cfg.scene.dim == 2:
        return b.mass_per_length
    y0, y1 = deck_span(cfg)
    return b.mass_per_length * (y1 - y0)


def _reach(cfg: Config) -> float:
    """r_e of the number-density and gradient sums (eqs. (2)(9)), in l0."""
    return max(cfg.numerics.re_density, cfg.numerics.re_gradient)


def layers_to_separate(cfg: Config) -> int:
    """The fewest particle layers a plate needs so that the number-density and
    gradient sums (radius r_e, eqs. (2)(9)) of the fluid on one side do not
    reach the fluid on the other: those particles lie (layers + 1) l0 apart
    straight across, so it takes (layers + 1) l0 >= r_e."""
    return max(1, math.ceil(_reach(cfg) - 1e-9) - 1)


def thin_members(cfg: Config) -> dict[str, int]:
    """The members of the deck built thinner than ``layers_to_separate``:
    {name: particle layers as built}, in the order slab, webs, flange wings,
    fairing (the flanges only where they overhang the web)."""
    b, l0 = cfg.bridge, cfg.numerics.l0
    if not b.enabled:
        return {}
    built = {"slab": _layers(b.slab_thickness, l0), "webs": b.web_layers}
    if _wing_layers(b, l0) > 0:
        built["flange wings"] = b.flange_layers
    if b.fairing:
        built["fairing"] = 1
    need = layers_to_separate(cfg)
    return {name: n for name, n in built.items() if n < need}


def section_notes(cfg: Config) -> list[str]:
    """One line naming the deck members that the kernel reaches across
    (``thin_members``), for the run's log: their load depends on how many
    layers the lattice gives them, so it does not converge as l0 falls (at
    l0 = 4 mm the default section's one-layer slab took twice the overshoot
    impulse of a two-layer one, docs/loads.md)."""
    thin = thin_members(cfg)
    if not thin:
        return []
    need, l0 = layers_to_separate(cfg), cfg.numerics.l0
    names = [f"{name} ({n} layer{'s' * (n != 1)})" for name, n in thin.items()]
    mend = {
        "slab": f"bridge.slab_thickness >= {need * l0:.4g} m",
        "webs": f"bridge.web_layers = {need}",
        "flange wings": f"bridge.flange_layers = {need}",
    }
    fixes = [mend[name] for name in thin if name in mend]
    fairing = " (the fairing is always one layer)" if "fairing" in thin else ""
    return [
        f"bridge: at l0 = {l0:g} m the deck's "
        + (", ".join(names[:-1]) + " and " if len(names) > 1 else "")
        + f"{names[-1]} "
        f"{'is' if len(thin) == 1 else 'are'} thinner than {need} layers, and "
        f"r_e = {_reach(cfg):g} l0 reaches across, so the water on the two sides "
        "interacts through the member (on the slab, measured: its layer count, "
        "not l0, set the deck's overshoot impulse; docs/loads.md, the drop at "
        "3 mm). For loads that compare across l0, set " + ", ".join(fixes) + fairing
    ]


def scene_of(cfg: Config):
    """(the configuration with the bridge's water and piers in its scene,
    the scene's particles with the deck as the last body): the bridge as a
    scene generator, validated and expanded once. Without a bridge:
    (cfg, ``scene.build(cfg)``)."""
    from . import scene  # scene does not know the bridge

    if not cfg.bridge.enabled:
        return cfg, scene.build(cfg)
    validate(cfg)
    expanded = expand(cfg)
    sp = scene.build(expanded, [superstructure(cfg)], [superstructure_mass(cfg)])
    return expanded, sp


def validate(cfg: Config) -> None:
    """Reject a bridge that cannot be built, naming the key and value (and
    the scene it makes, ``config.validate_scene``)."""
    b, s, l0 = cfg.bridge, cfg.scene, cfg.numerics.l0
    if not b.enabled:
        return
    if not l0 > 0:
        raise ConfigError(f"numerics.l0 must be positive, got {l0}")
    for key in (
        "deck_width",
        "slab_thickness",
        "girder_depth",
        "flange_width",
        "span_length",
        "pier_length",
        "pier_width",
        "mass_per_length",
    ):
        if not getattr(b, key) > 0:
            raise ConfigError(f"bridge.{key} must be positive, got {getattr(b, key)}")
    for key in ("girders", "flange_layers", "web_layers", "spans"):
        if getattr(b, key) < 1:
            raise ConfigError(f"bridge.{key} must be >= 1, got {getattr(b, key)}")
    for key in (
        "reservoir_length",
        "reservoir_height",
        "still_water",
        "bearing_capacity",
        "shear_capacity",
        "filter_time",
    ):
        if getattr(b, key) < 0:
            raise ConfigError(f"bridge.{key} must be >= 0, got {getattr(b, key)}")
    if not 0 <= b.overhang < 0.5 * b.deck_width:
        raise ConfigError(
            f"bridge.overhang = {b.overhang} m must be in [0, deck_width / 2 = "
            f"{0.5 * b.deck_width} m)"
        )
    if b.x < b.reservoir_length or b.x + b.deck_width > s.tank[0]:
        raise ConfigError(
            f"bridge.x = {b.x} m puts the deck ({b.x}..{b.x + b.deck_width} m) "
            "outside the channel downstream of the reservoir "
            f"({b.reservoir_length}..{s.tank[0]} m): "
            "move it or lengthen scene.tank[0]"
        )
    if b.reservoir_length >= s.tank[0]:
        raise ConfigError(
            f"bridge.reservoir_length = {b.reservoir_length} m fills the tank "
            f"(scene.tank[0] = {s.tank[0]} m)"
        )
    z_s = soffit(b, l0)
    if z_s < l0:
        raise ConfigError(
            f"bridge soffit at {z_s} m (still_water + clearance) is below the bed: "
            "raise bridge.clearance"
        )
    if b.girder_depth < (b.flange_layers + 1) * l0:
        raise ConfigError(
            f"bridge.girder_depth = {b.girder_depth} m leaves no web above "
            f"{b.flange_layers} flange layer(s) at l0 = {l0} m: "
            "deepen the girder or lower l0"
        )
    top = z_s + face(b.girder_depth, l0) + _layers(b.slab_thickness, l0) * l0
    # the particle lattice ends at the tank's top (the headroom is empty
    # space for splashes), so a deck reaching above it would lose layers
    if top > s.tank[-1] + 1e-9:
        raise ConfigError(
            f"the deck top at {top:.4g} m is above the tank ({s.tank[-1]} m), "
            "where no particles are placed: raise scene.tank[-1] or lower "
            "bridge.clearance"
        )
    reach = b.fairing_run * b.girder_depth
    room = fairing_room(b.overhang, b.flange_width)
    if b.fairing and not 0 <= reach <= room + 1e-12:
        raise ConfigError(
            f"bridge.fairing_run = {b.fairing_run} puts the fairing's foot "
            f"{reach:.4g} m in from the deck edge, outside "
            "[0, overhang - flange_width / 2 = "
            f"{room:.4g} m]: lower it or widen bridge.overhang"
        )
    if b.fairing:
        _fairing_clear_of_girders(cfg)
    if b.deck_width - 2 * b.overhang < b.girders * b.web_layers * l0 and b.girders > 1:
        raise ConfigError(
            f"bridge: {b.girders} girders do not fit between the overhangs "
            f"at l0 = {l0} m"
        )
    if s.dim == 3:
        length = b.spans * b.span_length
        if length > s.tank[1] + 1e-9:
            raise ConfigError(
                f"bridge: {b.spans} spans of {b.span_length} m = {length} m do not "
                f"fit the channel width scene.tank[1] = {s.tank[1]} m"
            )
    validate_scene(expand(cfg))
