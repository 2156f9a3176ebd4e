"""The editable sketch spec: strokes and couplings as plain dataclasses that round-trip through JSON.

Coordinates are scene coordinates (x, y, z) even for planar feature groups, so a stroke keeps where it was drawn;
sampling uses only the axes of the stroke's group. A spec describes its whole target: `samples` points in total,
shared between a group's additive strokes in proportion to their weights (see smm_studio.sketch.sample).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from typing import Any, Union

from smm_studio import UserError

SPEC_VERSION = 1
REGION_SHAPES = ("box", "sphere", "cylinder", "polygon")
LEG_MODES = ("move", "dwell")

Vec3 = tuple[float, float, float]


@dataclass
class Curve:
    """Catmull-Rom curve through control points (tension 0.5, as viser's `catmullrom` preview), thickened to a tube."""

    points: list[Vec3]
    closed: bool = False
    radius: float = 0.3
    """Noise-tube radius: samples lie uniformly within this distance of the curve."""
    weight: float = 1.0
    group: str = ""
    id: str = ""
    kind: str = "curve"


@dataclass
class Region:
    """A solid: box (centre, half-extents `size`), sphere (centre, radius size[0]), cylinder along z (centre, radius
    size[0], half-height size[2]) or a polygon (xy `vertices`) extruded over centre.z +- size[2]. Planar groups use
    its xy footprint. `subtract` carves it out of the group's additive regions."""

    shape: str
    center: Vec3
    size: Vec3
    vertices: list[tuple[float, float]] = field(default_factory=list)
    subtract: bool = False
    weight: float = 1.0
    group: str = ""
    id: str = ""
    kind: str = "region"


@dataclass
class Blob:
    """Isotropic Gaussian at `mean` with standard deviation `std` (0: a point, useful as an episode waypoint)."""

    mean: Vec3
    std: float = 1.0
    weight: float = 1.0
    group: str = ""
    id: str = ""
    kind: str = "blob"


Stroke = Union[Curve, Region, Blob]


@dataclass
class Ring:
    """Couple `group` to `anchor`: group = anchor + a uniformly random direction times a distance in [r_min, r_max]
    (e.g. the Fetch gripper on a ring around the block). The group's own strokes are ignored."""

    group: str
    anchor: str
    r_min: float
    r_max: float
    kind: str = "ring"


@dataclass
class Leg:
    """One stretch of an imagined episode. `to` maps a group to a stroke id (a point drawn from that stroke) or to
    '@<group>' (wherever that group is); unlisted groups stay put. `move`: `steps` points going linearly from the
    previous position to a point drawn once per episode. `dwell`: `steps` points, each a fresh draw."""

    steps: int
    mode: str = "move"
    to: dict[str, str] = field(default_factory=dict)


@dataclass
class Episode:
    """Per imagined episode, every group starts at `start` (same references as Leg.to) and follows the legs; the
    target is all the visited points (the paper's Pusher Push: a path from A to the object, then a dwell at C)."""

    start: dict[str, str]
    legs: list[Leg]
    kind: str = "episode"


Coupling = Union[Ring, Episode]


@dataclass
class SketchSpec:
    env: str
    samples: int = 4000
    strokes: list[Stroke] = field(default_factory=list)
    couplings: list[Coupling] = field(default_factory=list)
    heights: dict[str, float] = field(default_factory=dict)
    """Scene z of each planar group (where it is drawn, and its z when a 3-D group goes '@' it); default 0."""
    version: int = SPEC_VERSION

    def to_dict(self) -> dict:
        return asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict())

    @classmethod
    def from_json(cls, text: str) -> "SketchSpec":
        try:
            data = json.loads(text)
        except (json.JSONDecodeError, TypeError, RecursionError) as exc:
            raise UserError(f"sketch spec is not valid JSON ({exc})") from None
        return cls.from_dict(data)

    @classmethod
    def from_dict(cls, data: Any) -> "SketchSpec":
        d = _obj(data, "sketch spec")
        version = _int(d.get("version", SPEC_VERSION), "version")
        if version != SPEC_VERSION:
            raise UserError(f"sketch spec version {version} is not supported (this is version {SPEC_VERSION})")
        heights = _obj(d.get("heights", {}), "heights")
        return cls(
            env=_str(d.get("env"), "env"),
            samples=_int(d.get("samples", 4000), "samples"),
            strokes=[_stroke(s, i) for i, s in enumerate(_list(d.get("strokes", []), "strokes"))],
            couplings=[_coupling(c, i) for i, c in enumerate(_list(d.get("couplings", []), "couplings"))],
            heights={_str(k, "height group"): _num(v, f"height of {k!r}") for k, v in heights.items()},
        )


# --- strict JSON readers: every malformed field is a UserError naming it -----------------------------------------

def _obj(v: Any, what: str) -> dict:
    if not isinstance(v, dict):
        raise UserError(f"{what} must be a JSON object, got {type(v).__name__}")
    return v


def _list(v: Any, what: str) -> list:
    if not isinstance(v, list):
        raise UserError(f"{what} must be a list, got {type(v).__name__}")
    return v


def _str(v: Any, what: str) -> str:
    if not isinstance(v, str):
        raise UserError(f"{what} must be a string, got {type(v).__name__}")
    return v


def _bool(v: Any, what: str) -> bool:
    if not isinstance(v, bool):
        raise UserError(f"{what} must be true or false, got {type(v).__name__}")
    return v


def _num(v: Any, what: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise UserError(f"{what} must be a number, got {type(v).__name__}")
    try:
        x = float(v)
    except OverflowError:
        raise UserError(f"{what} is too large") from None
    if not math.isfinite(x):
        raise UserError(f"{what} must be finite, got {v}")
    return x


def _int(v: Any, what: str) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise UserError(f"{what} must be an integer, got {type(v).__name__}")
    return v


def _vec(v: Any, n: int, what: str) -> tuple:
    items = _list(v, what)
    if len(items) != n:
        raise UserError(f"{what} must have {n} numbers, got {len(items)}")
    return tuple(_num(x, what) for x in items)


def _refs(v: Any, what: str) -> dict[str, str]:
    return {_str(k, f"{what} group"): _str(r, f"{what} reference") for k, r in _obj(v, what).items()}


def _stroke(data: Any, i: int) -> Stroke:
    d = _obj(data, f"stroke {i}")
    kind = d.get("kind")
    common = dict(
        weight=_num(d.get("weight", 1.0), f"stroke {i} weight"),
        group=_str(d.get("group", ""), f"stroke {i} group"),
        id=_str(d.get("id", ""), f"stroke {i} id"),
    )
    if kind == "curve":
        points = [_vec(p, 3, f"stroke {i} point") for p in _list(d.get("points"), f"stroke {i} points")]
        return Curve(points=points, closed=_bool(d.get("closed", False), f"stroke {i} closed"),
                     radius=_num(d.get("radius", 0.3), f"stroke {i} radius"), **common)
    if kind == "region":
        vertices = [_vec(p, 2, f"stroke {i} vertex") for p in _list(d.get("vertices", []), f"stroke {i} vertices")]
        return Region(shape=_str(d.get("shape"), f"stroke {i} shape"),
                      center=_vec(d.get("center"), 3, f"stroke {i} center"),
                      size=_vec(d.get("size"), 3, f"stroke {i} size"), vertices=vertices,
                      subtract=_bool(d.get("subtract", False), f"stroke {i} subtract"), **common)
    if kind == "blob":
        return Blob(mean=_vec(d.get("mean"), 3, f"stroke {i} mean"),
                    std=_num(d.get("std", 1.0), f"stroke {i} std"), **common)
    raise UserError(f"stroke {i} has unknown kind {kind!r}; expected curve, region or blob")


def _coupling(data: Any, i: int) -> Coupling:
    d = _obj(data, f"coupling {i}")
    kind = d.get("kind")
    if kind == "ring":
        return Ring(group=_str(d.get("group"), f"coupling {i} group"),
                    anchor=_str(d.get("anchor"), f"coupling {i} anchor"),
                    r_min=_num(d.get("r_min"), f"coupling {i} r_min"),
                    r_max=_num(d.get("r_max"), f"coupling {i} r_max"))
    if kind == "episode":
        legs = []
        for j, leg in enumerate(_list(d.get("legs"), f"coupling {i} legs")):
            leg = _obj(leg, f"coupling {i} leg {j}")
            legs.append(Leg(steps=_int(leg.get("steps"), f"leg {j} steps"),
                            mode=_str(leg.get("mode", "move"), f"leg {j} mode"),
                            to=_refs(leg.get("to", {}), f"leg {j} to")))
        return Episode(start=_refs(d.get("start"), f"coupling {i} start"), legs=legs)
    raise UserError(f"coupling {i} has unknown kind {kind!r}; expected ring or episode")
