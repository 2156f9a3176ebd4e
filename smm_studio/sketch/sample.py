"""Sketch spec -> target samples [N, d]. Every problem with the spec is a UserError that names the stroke.

Without couplings each feature group is a mixture of its additive strokes (curves, additive regions, blobs), the
spec's `samples` split between them by weight; subtractive regions carve the group's additive regions; groups are
independent of each other. A Ring makes one group follow another; an Episode builds imagined episodes.
"""

from __future__ import annotations

import math

import numpy as np

from smm_studio import UserError
from smm_studio.sketch.groups import AXES, FeatureGroup, feature_groups
from smm_studio.sketch.spec import (
    LEG_MODES,
    REGION_SHAPES,
    Blob,
    Curve,
    Episode,
    Leg,
    Region,
    Ring,
    SketchSpec,
    Stroke,
)
from smm_studio.targets import MAX_SAMPLES, MIN_SAMPLES

COORD_LIMIT = 1e6  # |coordinates|, sizes and weights: far beyond any env, small enough that arithmetic stays finite
MAX_EPISODE_STEPS = 10_000
MIN_ACCEPTANCE = 1e-3  # rejection sampling below this acceptance means a degenerate or carved-away shape
CURVE_SEGMENT_POINTS = 64


def sketch_to_samples(spec: SketchSpec, feature_names: tuple[str, ...] | list[str],
                      rng: np.random.Generator) -> np.ndarray:
    """Samples [spec.samples, len(feature_names)] float64 for the env whose matched features are `feature_names`."""
    if not isinstance(spec, SketchSpec):
        raise UserError(f"expected a sketch spec, got {type(spec).__name__}")
    n = spec.samples
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not MIN_SAMPLES <= n <= MAX_SAMPLES:
        raise UserError(f"sample count must be an integer between {MIN_SAMPLES} and {MAX_SAMPLES}, got {n!r}")
    _check_containers(spec)
    with np.errstate(all="ignore"):
        out = _Sampler(spec, feature_groups(feature_names), rng).run(int(n), len(feature_names))
    if not np.isfinite(out).all():
        raise UserError("the sketch produced non-finite samples; keep coordinates and sizes moderate")
    return out


def stroke_label(stroke: Stroke, index: int) -> str:
    return f"{stroke.kind} {stroke.id or index}"


class _Sampler:
    def __init__(self, spec: SketchSpec, groups: list[FeatureGroup], rng: np.random.Generator):
        self.spec, self.rng = spec, rng
        self.groups = {g.name: g for g in groups}
        self.heights = {}
        for name, z in dict(spec.heights).items():
            self.heights[name] = _number(z, f"height of group {name!r}")
        self.strokes: dict[str, tuple[Stroke, FeatureGroup]] = {}
        for i, stroke in enumerate(spec.strokes):
            _check_stroke(stroke, i)
            if stroke.group not in self.groups:
                raise UserError(f"{stroke_label(stroke, i)} is drawn for group {stroke.group!r}, but this env's "
                                f"feature groups are {[g.label for g in groups]}")
            key = stroke.id or str(i)
            if key in self.strokes:
                raise UserError(f"two strokes share the id {key!r}")
            self.strokes[key] = (stroke, self.groups[stroke.group])

    # --- one stroke --------------------------------------------------------------------------------------------

    def carve(self, group: FeatureGroup) -> list[Region]:
        return [s for s, g in self.strokes.values() if g is group and isinstance(s, Region) and s.subtract]

    def draw(self, key: str, k: int) -> np.ndarray:
        stroke, group = self.strokes[key]
        label = f"{stroke.kind} {key}"
        if isinstance(stroke, Curve):
            return _sample_curve(stroke, group, k, self.rng, label)
        if isinstance(stroke, Blob):
            mean = np.asarray(stroke.mean, float)[group.axis_index]
            return mean + stroke.std * self.rng.normal(size=(k, group.dim))
        return _sample_region(stroke, self.carve(group), group, k, self.rng, label)

    # --- whole target ------------------------------------------------------------------------------------------

    def run(self, n: int, d: int) -> np.ndarray:
        rings = [c for c in self.spec.couplings if isinstance(c, Ring)]
        episodes = [c for c in self.spec.couplings if isinstance(c, Episode)]
        if len(rings) + len(episodes) != len(self.spec.couplings):
            raise UserError("couplings must be rings or episodes")
        if len(episodes) > 1:
            raise UserError("a sketch can have at most one episode coupling")
        dependents = self._check_rings(rings)
        free = [g for g in self.groups.values() if g.name not in dependents]
        values: dict[str, np.ndarray] = (
            self._episodes(episodes[0], free, n) if episodes else {g.name: self._mixture(g, n) for g in free}
        )
        for ring in _ring_order(rings):
            values[ring.group] = self._ring(ring, values[ring.anchor])
        out = np.empty((n, d))
        for name, group in self.groups.items():
            out[:, list(group.columns)] = values[name]
        return out

    def _mixture(self, group: FeatureGroup, n: int) -> np.ndarray:
        keys = [k for k, (s, g) in self.strokes.items() if g is group and not (isinstance(s, Region) and s.subtract)]
        weights = np.array([self.strokes[k][0].weight for k in keys], float)
        if not keys or weights.sum() <= 0:
            raise UserError(f"nothing is drawn for {group.label} (features {group.axes}); add a stroke with weight > 0")
        parts = [self.draw(k, c) for k, c in zip(keys, _split(n, weights))]
        samples = np.concatenate(parts)
        return samples[self.rng.permutation(n)]

    def _check_rings(self, rings: list[Ring]) -> set[str]:
        dependents: set[str] = set()
        for ring in rings:
            for name in (ring.group, ring.anchor):
                if name not in self.groups:
                    raise UserError(f"ring coupling names group {name!r}, not one of {list(self.groups)}")
            if ring.group == ring.anchor:
                raise UserError(f"ring coupling ties group {ring.group!r} to itself")
            if ring.group in dependents:
                raise UserError(f"group {ring.group!r} is coupled by two rings")
            r_min = _number(ring.r_min, "ring r_min")
            r_max = _number(ring.r_max, "ring r_max")
            if not 0 <= r_min <= r_max or r_max <= 0:
                raise UserError(f"ring radii need 0 <= r_min <= r_max and r_max > 0, got [{r_min}, {r_max}]")
            self._transfer_axes(self.groups[ring.anchor], self.groups[ring.group])
            dependents.add(ring.group)
        return dependents

    def _ring(self, ring: Ring, anchor_values: np.ndarray) -> np.ndarray:
        group, anchor = self.groups[ring.group], self.groups[ring.anchor]
        base = self._transfer(anchor_values, anchor, group)
        shared = [i for i, a in enumerate(group.axes) if a in anchor.axes]
        direction = self.rng.normal(size=(len(base), len(shared)))
        direction /= np.maximum(np.linalg.norm(direction, axis=1, keepdims=True), 1e-12)
        base[:, shared] += direction * self.rng.uniform(ring.r_min, ring.r_max, size=(len(base), 1))
        return base

    def _transfer_axes(self, src: FeatureGroup, dst: FeatureGroup) -> None:
        for axis in dst.axes:
            if axis not in src.axes and axis != "z":
                raise UserError(f"{dst.label} cannot follow {src.label}: {src.label} has no {axis} axis")

    def _transfer(self, values: np.ndarray, src: FeatureGroup, dst: FeatureGroup) -> np.ndarray:
        """Values of `src` expressed in `dst`'s axes (a planar source lends its drawing height as z)."""
        self._transfer_axes(src, dst)
        cols = [values[:, src.axes.index(a)] if a in src.axes else np.full(len(values), self.heights.get(src.name, 0.0))
                for a in dst.axes]
        return np.stack(cols, axis=1)

    # --- episodes ----------------------------------------------------------------------------------------------

    def _episodes(self, episode: Episode, free: list[FeatureGroup], n: int) -> dict[str, np.ndarray]:
        legs = list(episode.legs)
        if not legs:
            raise UserError("an episode coupling needs at least one leg")
        for j, leg in enumerate(legs):
            if not isinstance(leg, Leg):
                raise UserError(f"episode leg {j} is malformed")
            if isinstance(leg.steps, bool) or not isinstance(leg.steps, (int, np.integer)) or leg.steps < 1:
                raise UserError(f"episode leg {j} needs steps >= 1, got {leg.steps!r}")
            if leg.mode not in LEG_MODES:
                raise UserError(f"episode leg {j} mode must be one of {LEG_MODES}, got {leg.mode!r}")
        per_episode = sum(int(leg.steps) for leg in legs)
        if per_episode > MAX_EPISODE_STEPS:
            raise UserError(f"an imagined episode has {per_episode} points; the limit is {MAX_EPISODE_STEPS}")
        missing = [g.name for g in free if g.name not in episode.start]
        if missing:
            raise UserError(f"the episode coupling gives no start for groups {missing}")
        episodes = math.ceil(n / per_episode)
        position = self._resolve(dict(episode.start), {g.name for g in free}, episodes, {}, "episode start")
        paths: dict[str, list[np.ndarray]] = {g.name: [] for g in free}
        for j, leg in enumerate(legs):
            steps = int(leg.steps)
            if leg.mode == "move":
                end = self._resolve(dict(leg.to), set(paths), episodes, position, f"leg {j}")
                w = np.linspace(0.0, 1.0, steps)[None, :, None]
                for name in paths:
                    paths[name].append(position[name][:, None] + w * (end[name] - position[name])[:, None])
                position = end
            else:
                points = self._resolve(dict(leg.to), set(paths), episodes * steps,
                                       {k: np.repeat(v, steps, axis=0) for k, v in position.items()}, f"leg {j}")
                for name in paths:
                    paths[name].append(points[name].reshape(episodes, steps, -1))
                position = {k: v.reshape(episodes, steps, -1)[:, -1] for k, v in points.items()}
        return {name: np.concatenate(p, axis=1).reshape(episodes * per_episode, -1)[:n] for name, p in paths.items()}

    def _resolve(self, refs: dict[str, str], groups: set[str], k: int, held: dict[str, np.ndarray],
                 where: str) -> dict[str, np.ndarray]:
        """Each group's points: from its stroke reference, from the group it follows ('@name'), or held."""
        for name in refs:
            if name not in groups:
                raise UserError(f"{where} names group {name!r}, not one of the episode's groups {sorted(groups)}")
        out: dict[str, np.ndarray] = {}
        for name, ref in refs.items():
            if not isinstance(ref, str):
                raise UserError(f"{where}: the reference for group {name!r} must be a string")
            if ref.startswith("@"):
                continue
            if ref not in self.strokes:
                raise UserError(f"{where} refers to stroke {ref!r}, which does not exist")
            stroke, group = self.strokes[ref]
            if group.name != name:
                raise UserError(f"{where}: stroke {ref!r} is drawn for {group.label}, not for group {name!r}")
            if isinstance(stroke, Region) and stroke.subtract:
                raise UserError(f"{where}: stroke {ref!r} is a subtraction and cannot be a waypoint")
            drawn = self.draw(ref, k)
            out[name] = drawn[self.rng.permutation(k)]  # curves come out in order along the curve
        pending = {name: ref[1:] for name, ref in refs.items() if ref.startswith("@")}
        while pending:
            ready = {name: src for name, src in pending.items() if src in out or (src not in pending and src in held)}
            if not ready:
                raise UserError(f"{where}: groups {sorted(pending)} follow each other in a circle or follow an "
                                f"unknown group")
            for name, src in ready.items():
                values = out[src] if src in out else held[src]
                out[name] = self._transfer(values, self.groups[src], self.groups[name])
                del pending[name]
        for name in groups - set(out):
            if name not in held:
                raise UserError(f"{where} gives no position for group {name!r}")
            out[name] = held[name]
        return out


def _ring_order(rings: list[Ring]) -> list[Ring]:
    """Rings whose anchor is itself a ring's group go after that ring; a cycle is an error."""
    order: list[Ring] = []
    done = {r.anchor for r in rings} - {r.group for r in rings}
    todo = list(rings)
    while todo:
        ready = [r for r in todo if r.anchor in done]
        if not ready:
            raise UserError(f"ring couplings form a cycle: {[(r.group, r.anchor) for r in todo]}")
        for r in ready:
            order.append(r)
            done.add(r.group)
            todo.remove(r)
    return order


def _split(n: int, weights: np.ndarray) -> list[int]:
    """n split in proportion to weights, largest remainders first, summing exactly to n."""
    share = n * weights / weights.sum()
    counts = np.floor(share).astype(int)
    counts[np.argsort(counts - share)[: n - counts.sum()]] += 1
    return counts.tolist()


# --- validation ----------------------------------------------------------------------------------------------------

def _number(v, what: str, low: float = -COORD_LIMIT, high: float = COORD_LIMIT) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise UserError(f"{what} must be a number, got {type(v).__name__}")
    x = float(v)
    if not low <= x <= high:  # also rejects NaN
        raise UserError(f"{what} must be between {low:g} and {high:g}, got {v}")
    return x


def _vector(v, n: int, what: str) -> np.ndarray:
    try:
        arr = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise UserError(f"{what} must be {n} numbers") from None
    if arr.shape != (n,):
        raise UserError(f"{what} must be {n} numbers, got shape {arr.shape}")
    if not (np.abs(arr) <= COORD_LIMIT).all():
        raise UserError(f"{what} must be finite and within +-{COORD_LIMIT:g}, got {arr.tolist()}")
    return arr


def _check_containers(spec: SketchSpec) -> None:
    if not isinstance(spec.strokes, list) or not isinstance(spec.couplings, list):
        raise UserError("sketch strokes and couplings must be lists")
    if not isinstance(spec.heights, dict):
        raise UserError("sketch heights must map group names to numbers")
    for c in spec.couplings:
        if not isinstance(c, Episode):
            continue
        if not isinstance(c.legs, list):
            raise UserError("episode legs must be a list")
        refs = [c.start] + [leg.to for leg in c.legs if isinstance(leg, Leg)]
        if not all(isinstance(r, dict) for r in refs):
            raise UserError("episode start and leg targets must map group names to references")


def _check_stroke(stroke: Stroke, i: int) -> None:
    if not isinstance(stroke, (Curve, Region, Blob)):
        raise UserError(f"stroke {i} is not a curve, region or blob")
    label = stroke_label(stroke, i)
    if not isinstance(stroke.group, str) or not isinstance(stroke.id, str):
        raise UserError(f"{label}: group and id must be strings")
    _number(stroke.weight, f"{label} weight", 0.0)
    if isinstance(stroke, Curve):
        if not isinstance(stroke.points, (list, tuple)):
            raise UserError(f"{label}: points must be a list")
        for p in stroke.points:
            _vector(p, 3, f"{label} point")
        if not isinstance(stroke.closed, bool):
            raise UserError(f"{label}: closed must be true or false")
        _number(stroke.radius, f"{label} tube radius", 0.0)
    elif isinstance(stroke, Blob):
        _vector(stroke.mean, 3, f"{label} mean")
        _number(stroke.std, f"{label} std", 0.0)
    else:
        if stroke.shape not in REGION_SHAPES:
            raise UserError(f"{label}: shape must be one of {REGION_SHAPES}, got {stroke.shape!r}")
        _vector(stroke.center, 3, f"{label} center")
        _vector(stroke.size, 3, f"{label} size")
        if not isinstance(stroke.subtract, bool):
            raise UserError(f"{label}: subtract must be true or false")
        if not isinstance(stroke.vertices, (list, tuple)):
            raise UserError(f"{label}: vertices must be a list")
        for v in stroke.vertices:
            _vector(v, 2, f"{label} vertex")


# --- curves --------------------------------------------------------------------------------------------------------

def catmull_rom(points: np.ndarray, closed: bool, per_segment: int = CURVE_SEGMENT_POINTS) -> np.ndarray:
    """Dense polyline through `points` [m, k]: the uniform Catmull-Rom spline with tension 0.5 (three.js's
    'catmullrom'; open ends reflect their neighbour)."""
    p = np.asarray(points, float)
    if closed:
        ext = np.concatenate([p[-1:], p, p[:2]])
    else:
        ext = np.concatenate([2 * p[:1] - p[1:2], p, 2 * p[-1:] - p[-2:-1]])
    p0, p1, p2, p3 = ext[:-3], ext[1:-2], ext[2:-1], ext[3:]
    m1, m2 = 0.5 * (p2 - p0), 0.5 * (p3 - p1)
    t = np.linspace(0.0, 1.0, per_segment, endpoint=False)[None, :, None]
    h00, h10, h01, h11 = 2 * t**3 - 3 * t**2 + 1, t**3 - 2 * t**2 + t, -2 * t**3 + 3 * t**2, t**3 - t**2
    seg = h00 * p1[:, None] + h10 * m1[:, None] + h01 * p2[:, None] + h11 * m2[:, None]
    end = p[:1] if closed else p[-1:]
    return np.concatenate([seg.reshape(-1, p.shape[1]), end])


def _sample_curve(curve: Curve, group: FeatureGroup, k: int, rng: np.random.Generator, label: str) -> np.ndarray:
    if len(curve.points) < 2:
        raise UserError(f"{label} has {len(curve.points)} control point(s); a curve needs at least 2")
    control = np.asarray(curve.points, float)[:, group.axis_index]
    line = catmull_rom(control, curve.closed)
    seg = np.linalg.norm(np.diff(line, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    if not cum[-1] > 0:
        raise UserError(f"{label} has zero length in {group.label} (its control points coincide)")
    s = (np.arange(k) + rng.uniform(size=k)) / max(k, 1) * cum[-1]  # stratified along the arc length
    idx = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
    frac = ((s - cum[idx]) / np.maximum(seg[idx], 1e-300))[:, None]
    points = line[idx] + frac * (line[idx + 1] - line[idx])
    return points + curve.radius * _unit_ball(k, group.dim, rng)


def _unit_ball(k: int, dim: int, rng: np.random.Generator) -> np.ndarray:
    direction = rng.normal(size=(k, dim))
    direction /= np.maximum(np.linalg.norm(direction, axis=1, keepdims=True), 1e-12)
    return direction * rng.uniform(size=(k, 1)) ** (1.0 / dim)


# --- regions -------------------------------------------------------------------------------------------------------

def _region_extent(region: Region, group: FeatureGroup, label: str) -> None:
    """Raise unless the region has volume in the group's axes."""
    size = np.asarray(region.size, float)
    planar = [a for a in group.axes if a in "xy"]
    if region.shape == "box":
        flat = [a for a in group.axes if not size[AXES.index(a)] > 0]
        if flat:
            raise UserError(f"{label} has zero volume: its size along {', '.join(flat)} is not positive")
    elif region.shape == "sphere":
        if not size[0] > 0:
            raise UserError(f"{label} has zero volume: its radius is not positive")
    else:
        if planar and region.shape == "cylinder" and not size[0] > 0:
            raise UserError(f"{label} has zero volume: its radius is not positive")
        if region.shape == "polygon":
            if len(planar) < 2:
                raise UserError(f"{label}: a polygon needs a group with both x and y axes")
            if len(region.vertices) < 3:
                raise UserError(f"{label} has {len(region.vertices)} vertices; a polygon needs at least 3")
        if "z" in group.axes and not size[2] > 0:
            raise UserError(f"{label} has zero volume: its half-height is not positive")


def _inside(region: Region, points: np.ndarray, group: FeatureGroup) -> np.ndarray:
    """Which of `points` (in the group's axes) lie inside the region, judged on those axes only."""
    center = np.asarray(region.center, float)[group.axis_index]
    size = np.asarray(region.size, float)
    rel = points - center
    planar = [i for i, a in enumerate(group.axes) if a in "xy"]
    z = [i for i, a in enumerate(group.axes) if a == "z"]
    if region.shape == "box":
        return (np.abs(rel) <= size[group.axis_index]).all(axis=1)
    if region.shape == "sphere":
        return np.linalg.norm(rel, axis=1) <= size[0]
    inside = np.abs(rel[:, z[0]]) <= size[2] if z else np.ones(len(points), bool)
    if region.shape == "cylinder":
        return inside & (np.linalg.norm(rel[:, planar], axis=1) <= size[0])
    xy = points[:, [group.axes.index("x"), group.axes.index("y")]]
    return inside & _in_polygon(xy, np.asarray(region.vertices, float))


def _in_polygon(xy: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """Even-odd rule, vectorised over points."""
    x, y = xy[:, :1], xy[:, 1:]
    x0, y0 = vertices[:, 0], vertices[:, 1]
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    crosses = (y0 > y) != (y1 > y)
    x_at = x0 + (y - y0) * (x1 - x0) / np.where(y1 == y0, 1.0, y1 - y0)
    return (crosses & (x < x_at)).sum(axis=1) % 2 == 1


def _bounding_box(region: Region, group: FeatureGroup) -> tuple[np.ndarray, np.ndarray]:
    center = np.asarray(region.center, float)
    size = np.asarray(region.size, float)
    if region.shape == "box":
        half = np.abs(size)
    elif region.shape == "sphere":
        half = np.full(3, abs(size[0]))
    elif region.shape == "cylinder":
        half = np.array([abs(size[0]), abs(size[0]), abs(size[2])])
    else:
        v = np.asarray(region.vertices, float)
        lo, hi = v.min(axis=0), v.max(axis=0)
        center = np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, center[2]])
        half = np.array([(hi[0] - lo[0]) / 2, (hi[1] - lo[1]) / 2, abs(size[2])])
    idx = group.axis_index
    return center[idx] - half[idx], center[idx] + half[idx]


def _sample_region(region: Region, carve: list[Region], group: FeatureGroup, k: int, rng: np.random.Generator,
                   label: str) -> np.ndarray:
    _region_extent(region, group, label)
    for other in carve:
        _region_extent(other, group, f"subtracted region {other.id or ''}".strip())
    low, high = _bounding_box(region, group)

    def accept(points: np.ndarray) -> np.ndarray:
        keep = _inside(region, points, group)
        for other in carve:
            keep &= ~_inside(other, points, group)
        return keep

    # Rejection from the bounding box: one pass estimates the acceptance, so degenerate shapes fail fast.
    batch = max(4 * k, 4096)
    first = rng.uniform(low, high, size=(batch, group.dim))
    keep = accept(first)
    rate = keep.mean()
    if rate == 0:
        cause = "the subtracted regions cover it entirely" if carve else "it encloses no volume"
        raise UserError(f"nothing is left of {label}: {cause}")
    if rate < MIN_ACCEPTANCE:
        raise UserError(f"{label} keeps only {rate:.2%} of its bounding box; it is too thin or nearly carved away")
    found = [first[keep]]
    count = int(keep.sum())
    while count < k:
        more = rng.uniform(low, high, size=(int(1.5 * (k - count) / rate) + 64, group.dim))
        more = more[accept(more)]
        found.append(more)
        count += len(more)
    return np.concatenate(found)[:k]
