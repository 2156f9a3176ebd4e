"""Shape primitives of a sketch: Catmull-Rom curves thickened to tubes, and solid regions (box, sphere, cylinder,
extruded polygon) sampled by rejection, less any subtracted regions. Each works in one feature group's axes."""

from __future__ import annotations

import numpy as np

from smm_studio.common import UserError
from smm_studio.envs.groups import AXES, FeatureGroup
from smm_studio.sketch.spec import Curve, Region

MIN_ACCEPTANCE = 1e-3  # rejection sampling below this acceptance means a degenerate or carved-away shape
CURVE_SEGMENT_POINTS = 64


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


def sample_curve(curve: Curve, group: FeatureGroup, k: int, rng: np.random.Generator, label: str) -> np.ndarray:
    """k points uniformly along the curve's arc length (stratified), each moved uniformly within its tube radius."""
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


def sample_region(region: Region, subtract: list[Region], group: FeatureGroup, k: int, rng: np.random.Generator,
                  label: str) -> np.ndarray:
    """k points uniformly inside `region` and outside every region of `subtract` (in the group's axes)."""
    _region_extent(region, group, label)
    for other in subtract:
        _region_extent(other, group, f"subtracted region {other.id or ''}".strip())
    low, high = _bounding_box(region, group)

    def accept(points: np.ndarray) -> np.ndarray:
        keep = _inside(region, points, group)
        for other in subtract:
            keep &= ~_inside(other, points, group)
        return keep

    # Rejection from the bounding box: one pass estimates the acceptance, so degenerate shapes fail fast.
    batch = max(4 * k, 4096)
    first = rng.uniform(low, high, size=(batch, group.dim))
    keep = accept(first)
    rate = keep.mean()
    if rate == 0:
        cause = "the subtracted regions cover it entirely" if subtract else "it encloses no volume"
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
