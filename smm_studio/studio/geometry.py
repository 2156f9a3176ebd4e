"""Scene maths without viser: where a click lands, and where feature vectors sit in the 3-D scene."""

from __future__ import annotations

import numpy as np
import trimesh

from smm_studio.envs.groups import FeatureGroup


def ray_plane(origin: np.ndarray, direction: np.ndarray, normal: np.ndarray, offset: float) -> np.ndarray | None:
    """The point where the ray meets the plane n.x = offset, or None when it runs parallel or points away."""
    denom = float(normal @ direction)
    if abs(denom) < 1e-9:
        return None
    t = (offset - float(normal @ origin)) / denom
    return origin + t * direction if t > 0 else None


class SurfaceHits:
    """Nearest ray hit on a set of meshes: vectorised Moller-Trumbore over all triangles.

    trimesh's pure-Python intersector needs rtree for its triangle tree; this needs nothing, and a few tens of
    thousands of triangles take about a millisecond."""

    def __init__(self, meshes: list[trimesh.Trimesh]):
        meshes = [m for m in meshes if isinstance(m, trimesh.Trimesh) and len(m.faces)]
        tris = np.concatenate([m.triangles for m in meshes]) if meshes else np.zeros((0, 3, 3))
        self.v0 = tris[:, 0]
        self.e1 = tris[:, 1] - tris[:, 0]
        self.e2 = tris[:, 2] - tris[:, 0]

    def nearest(self, origin: np.ndarray, direction: np.ndarray) -> np.ndarray | None:
        if not len(self.v0):
            return None
        p = np.cross(direction, self.e2)
        det = np.einsum("ij,ij->i", self.e1, p)
        ok = np.abs(det) > 1e-12
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        s = origin - self.v0
        u = np.einsum("ij,ij->i", s, p) * inv
        q = np.cross(s, self.e1)
        v = (q @ direction) * inv
        t = np.einsum("ij,ij->i", self.e2, q) * inv
        hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-9)
        if not hit.any():
            return None
        return origin + t[hit].min() * direction


def to_scene(values: np.ndarray, group: FeatureGroup, height: float) -> np.ndarray:
    """A group's columns of feature vectors [N, d] as scene points [N, 3]; a planar group sits at `height`."""
    out = np.full((len(values), 3), height, dtype=np.float32)
    out[:, group.axis_index] = values[:, list(group.columns)]
    return out


def group_bounds(group: FeatureGroup, low: np.ndarray, high: np.ndarray,
                 height: float) -> tuple[np.ndarray, np.ndarray]:
    """The group's reachable box in the scene (a planar group's box is flat at its height)."""
    lo, hi = np.full(3, height), np.full(3, height)
    lo[group.axis_index] = low[list(group.columns)]
    hi[group.axis_index] = high[list(group.columns)]
    return lo, hi


def box_edges(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The 12 edges of an axis-aligned box as line segments [12, 2, 3] (a flat box repeats some)."""
    corners = np.array([[hi[i] if (k >> i) & 1 else lo[i] for i in range(3)] for k in range(8)], np.float32)
    pairs = [(a, a | 1 << i) for a in range(8) for i in range(3) if not (a >> i) & 1]
    return np.stack([corners[[a for a, _ in pairs]], corners[[b for _, b in pairs]]], axis=1)


def segment_prisms(segments: np.ndarray, width: float) -> tuple[np.ndarray, np.ndarray]:
    """Line segments [S, 2, 3] as one triangle mesh: a thin triangular prism (three sides) per segment.

    Vertices [6 S', 3] float32 and faces [6 S', 3] uint32, S' the segments longer than zero. One mesh is one
    draw: line segments are drawn one instance each, twice (core and anti-aliasing fringe), and software WebGL
    pays per instance, so a few hundred rollout segments cost more per frame than the whole rest of the scene."""
    segments = np.asarray(segments, np.float64).reshape(-1, 2, 3)
    a, b = segments[:, 0], segments[:, 1]
    length = np.linalg.norm(b - a, axis=1)
    keep = length > 1e-9 * max(1.0, float(np.abs(segments).max(initial=0.0)))
    a, b, length = a[keep], b[keep], length[keep]
    d = (b - a) / length[:, None] if len(a) else np.zeros((0, 3))
    # A side vector u across each segment (from z, or x for segments along z) and v across both.
    helper = np.where(np.abs(d[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    u = np.cross(d, helper)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(d, u)
    r = width / 2
    ring = np.stack([r * u, r * (-0.5 * u + 0.8660254 * v), r * (-0.5 * u - 0.8660254 * v)], axis=1)  # [S', 3, 3]
    vertices = np.concatenate([a[:, None] + ring, b[:, None] + ring], axis=1)  # [S', 6, 3]: ring at a, ring at b
    sides = np.array([(k, (k + 1) % 3, 3 + k) for k in range(3)] + [((k + 1) % 3, 3 + (k + 1) % 3, 3 + k)
                                                                       for k in range(3)])
    faces = sides[None] + 6 * np.arange(len(a))[:, None, None]
    return vertices.reshape(-1, 3).astype(np.float32), faces.reshape(-1, 3).astype(np.uint32)
