"""The editable sketch spec: strokes and couplings as plain dataclasses that round-trip through JSON, and validation.

Coordinates are scene coordinates (x, y, z) even for planar feature groups, so a stroke keeps where it was drawn;
sampling uses only the axes of the stroke's group. A spec describes its whole target: `samples` points in total,
shared between a group's additive strokes in proportion to their weights (see smm_studio.sketch.sample).
`SketchSpec.from_json` reads a spec strictly; `SketchSpec.validate` checks one however it was made, with the same
readers. What needs the env's feature groups (a stroke's group exists, say) is checked when sampling.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from typing import Any, Union

import numpy as np

from smm_studio.common import UserError
from smm_studio.targets import MAX_SAMPLES, MIN_SAMPLES

SPEC_VERSION = 1
REGION_SHAPES = ("box", "sphere", "cylinder", "polygon")
LEG_MODES = ("move", "dwell")
COORD_LIMIT = 1e6  # |coordinates|, sizes and weights: far beyond any env, small enough that arithmetic stays finite
MAX_EPISODE_STEPS = 10_000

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

    def validate(self) -> None:
        """Raise a UserError naming the first problem of a spec built in Python (or read from JSON): field types,
        sample count, coordinates and sizes within +-COORD_LIMIT, stroke ids, couplings and episode legs."""
        n = self.samples
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not MIN_SAMPLES <= n <= MAX_SAMPLES:
            raise UserError(f"sample count must be an integer between {MIN_SAMPLES} and {MAX_SAMPLES}, got {n!r}")
        if not isinstance(self.strokes, list) or not isinstance(self.couplings, list):
            raise UserError("sketch strokes and couplings must be lists")
        if not isinstance(self.heights, dict):
            raise UserError("sketch heights must map group names to numbers")
        for name, z in self.heights.items():
            _coord(z, f"height of group {name!r}")
        ids: set[str] = set()
        for i, stroke in enumerate(self.strokes):
            _check_stroke(stroke, i)
            key = stroke.id or str(i)
            if key in ids:
                raise UserError(f"two strokes share the id {key!r}")
            ids.add(key)
        if not all(isinstance(c, (Ring, Episode)) for c in self.couplings):
            raise UserError("couplings must be rings or episodes")
        episodes = [c for c in self.couplings if isinstance(c, Episode)]
        if len(episodes) > 1:
            raise UserError("a sketch can have at most one episode coupling")
        for c in self.couplings:
            if isinstance(c, Ring):
                _check_ring(c)
            else:
                _check_episode(c)


def stroke_label(stroke: Stroke, index: int) -> str:
    """How errors and the studio name a stroke: its kind and id (its index when it has none)."""
    return f"{stroke.kind} {stroke.id or index}"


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


def _num(v: Any, what: str, low: float = -math.inf, high: float = math.inf) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise UserError(f"{what} must be a number, got {type(v).__name__}")
    try:
        x = float(v)
    except OverflowError:
        raise UserError(f"{what} is too large") from None
    if not math.isfinite(x):
        raise UserError(f"{what} must be finite, got {v}")
    if not low <= x <= high:
        raise UserError(f"{what} must be between {low:g} and {high:g}, got {v}")
    return x


def _coord(v: Any, what: str, low: float = -COORD_LIMIT) -> float:
    """A coordinate, size or weight (`low` 0 for the last two)."""
    return _num(v, what, low, COORD_LIMIT)


def _int(v: Any, what: str) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
        raise UserError(f"{what} must be an integer, got {type(v).__name__}")
    return int(v)


def _vec(v: Any, n: int, what: str, limit: float = math.inf) -> tuple:
    """n numbers from a list (JSON), or a tuple or array (a spec built in Python), each within +-limit."""
    if not isinstance(v, (list, tuple, np.ndarray)):
        raise UserError(f"{what} must be a list, got {type(v).__name__}")
    items = list(v)
    if len(items) != n:
        raise UserError(f"{what} must have {n} numbers, got {len(items)}")
    return tuple(_num(x, what, -limit, limit) for x in items)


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


# --- validation of a spec however it was made (the same readers) -------------------------------------------------

def _check_stroke(stroke: Any, i: int) -> None:
    if not isinstance(stroke, (Curve, Region, Blob)):
        raise UserError(f"stroke {i} is not a curve, region or blob")
    label = stroke_label(stroke, i)
    if not isinstance(stroke.group, str) or not isinstance(stroke.id, str):
        raise UserError(f"{label}: group and id must be strings")
    _coord(stroke.weight, f"{label} weight", 0.0)
    if isinstance(stroke, Curve):
        if not isinstance(stroke.points, (list, tuple)):
            raise UserError(f"{label}: points must be a list")
        for p in stroke.points:
            _vec(p, 3, f"{label} point", COORD_LIMIT)
        _bool(stroke.closed, f"{label}: closed")
        _coord(stroke.radius, f"{label} tube radius", 0.0)
    elif isinstance(stroke, Blob):
        _vec(stroke.mean, 3, f"{label} mean", COORD_LIMIT)
        _coord(stroke.std, f"{label} std", 0.0)
    else:
        if stroke.shape not in REGION_SHAPES:
            raise UserError(f"{label}: shape must be one of {REGION_SHAPES}, got {stroke.shape!r}")
        _vec(stroke.center, 3, f"{label} center", COORD_LIMIT)
        _vec(stroke.size, 3, f"{label} size", COORD_LIMIT)
        _bool(stroke.subtract, f"{label}: subtract")
        if not isinstance(stroke.vertices, (list, tuple)):
            raise UserError(f"{label}: vertices must be a list")
        for v in stroke.vertices:
            _vec(v, 2, f"{label} vertex", COORD_LIMIT)


def _check_ring(ring: Ring) -> None:
    for name in (ring.group, ring.anchor):
        _str(name, "ring coupling group")
    if ring.group == ring.anchor:
        raise UserError(f"ring coupling ties group {ring.group!r} to itself")
    r_min, r_max = _coord(ring.r_min, "ring r_min"), _coord(ring.r_max, "ring r_max")
    if not 0 <= r_min <= r_max or r_max <= 0:
        raise UserError(f"ring radii need 0 <= r_min <= r_max and r_max > 0, got [{r_min}, {r_max}]")


def _check_episode(episode: Episode) -> None:
    if not isinstance(episode.legs, list):
        raise UserError("episode legs must be a list")
    if not episode.legs:
        raise UserError("an episode coupling needs at least one leg")
    for j, leg in enumerate(episode.legs):
        if not isinstance(leg, Leg):
            raise UserError(f"episode leg {j} is malformed")
        if _int(leg.steps, f"episode leg {j} steps") < 1:
            raise UserError(f"episode leg {j} needs steps >= 1, got {leg.steps!r}")
        if leg.mode not in LEG_MODES:
            raise UserError(f"episode leg {j} mode must be one of {LEG_MODES}, got {leg.mode!r}")
    refs = [episode.start] + [leg.to for leg in episode.legs]
    if not all(isinstance(r, dict) for r in refs):
        raise UserError("episode start and leg targets must map group names to references")
    for r in refs:
        for name, ref in r.items():
            if not isinstance(ref, str):
                raise UserError(f"episode: the reference for group {name!r} must be a string")
    per_episode = sum(int(leg.steps) for leg in episode.legs)
    if per_episode > MAX_EPISODE_STEPS:
        raise UserError(f"an imagined episode has {per_episode} points; the limit is {MAX_EPISODE_STEPS}")
