"""Sketch spec -> target samples [N, d]: strokes composed into each group's samples, groups coupled. Every problem
with the spec is a UserError that names the stroke (`SketchSpec.validate` first; the shapes are in `shapes`).

Without couplings each feature group is a mixture of its additive strokes (curves, additive regions, blobs), the
spec's `samples` split between them by weight; subtractive regions carve the group's additive regions; groups are
independent of each other. A Ring makes one group follow another; an Episode builds imagined episodes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from smm_studio.common import UserError
from smm_studio.envs.groups import FeatureGroup, feature_groups
from smm_studio.sketch.shapes import sample_curve, sample_region
from smm_studio.sketch.spec import Blob, Curve, Episode, Region, Ring, SketchSpec, Stroke, stroke_label


@dataclass
class SketchSamples:
    samples: np.ndarray  # [N, d] float64
    stroke_names: tuple[str, ...] | None
    """The additive strokes, in label order (their ids, or indices where they have none); None without labels."""
    stroke_labels: np.ndarray | None
    """[N] int: the stroke each sample was drawn from. Only where that is one stroke per sample: a sketch with one
    feature group and no couplings (point-mass, Pusher Draw); None otherwise."""


def sample_sketch(spec: SketchSpec, feature_names: tuple[str, ...] | list[str],
                  rng: np.random.Generator) -> SketchSamples:
    """Samples [spec.samples, len(feature_names)] float64 for the env whose matched features are `feature_names`,
    with each sample's stroke where that is defined."""
    if not isinstance(spec, SketchSpec):
        raise UserError(f"expected a sketch spec, got {type(spec).__name__}")
    spec.validate()
    sampler = _Sampler(spec, feature_groups(feature_names), rng)
    with np.errstate(all="ignore"):
        out = sampler.run(int(spec.samples), len(feature_names))
    if not np.isfinite(out).all():
        raise UserError("the sketch produced non-finite samples; keep coordinates and sizes moderate")
    names, labels = None, None
    if len(sampler.groups) == 1 and not spec.couplings:
        (names, labels), = sampler.mixture_labels.values()
    return SketchSamples(out, names, labels)


def sketch_to_samples(spec: SketchSpec, feature_names: tuple[str, ...] | list[str],
                      rng: np.random.Generator) -> np.ndarray:
    """Samples [spec.samples, len(feature_names)] float64 for the env whose matched features are `feature_names`."""
    return sample_sketch(spec, feature_names, rng).samples


class _Sampler:
    """One validated spec on one env's feature groups."""

    def __init__(self, spec: SketchSpec, groups: list[FeatureGroup], rng: np.random.Generator):
        self.spec, self.rng = spec, rng
        self.groups = {g.name: g for g in groups}
        self.heights = {name: float(z) for name, z in spec.heights.items()}
        self.mixture_labels: dict[str, tuple[tuple[str, ...], np.ndarray]] = {}  # group -> stroke keys, labels
        self.strokes: dict[str, tuple[Stroke, FeatureGroup]] = {}  # by id (index when it has none), unique
        for i, stroke in enumerate(spec.strokes):
            if stroke.group not in self.groups:
                raise UserError(f"{stroke_label(stroke, i)} is drawn for group {stroke.group!r}, but this env's "
                                f"feature groups are {[g.label for g in groups]}")
            self.strokes[stroke.id or str(i)] = (stroke, self.groups[stroke.group])

    # --- one stroke --------------------------------------------------------------------------------------------

    def subtractions(self, group: FeatureGroup) -> list[Region]:
        """The group's subtracted regions: every additive region of the group is sampled outside them."""
        return [s for s, g in self.strokes.values() if g is group and isinstance(s, Region) and s.subtract]

    def draw(self, key: str, k: int) -> np.ndarray:
        stroke, group = self.strokes[key]
        label = f"{stroke.kind} {key}"
        if isinstance(stroke, Curve):
            return sample_curve(stroke, group, k, self.rng, label)
        if isinstance(stroke, Blob):
            mean = np.asarray(stroke.mean, float)[group.axis_index]
            return mean + stroke.std * self.rng.normal(size=(k, group.dim))
        return sample_region(stroke, self.subtractions(group), group, k, self.rng, label)

    # --- whole target ------------------------------------------------------------------------------------------

    def run(self, n: int, d: int) -> np.ndarray:
        rings = [c for c in self.spec.couplings if isinstance(c, Ring)]
        episodes = [c for c in self.spec.couplings if isinstance(c, Episode)]  # at most one (validated)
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
        counts = _split(n, weights)
        samples = np.concatenate([self.draw(k, c) for k, c in zip(keys, counts)])
        order = self.rng.permutation(n)
        self.mixture_labels[group.name] = (tuple(keys), np.repeat(np.arange(len(keys)), counts)[order])
        return samples[order]

    def _check_rings(self, rings: list[Ring]) -> set[str]:
        dependents: set[str] = set()
        for ring in rings:
            for name in (ring.group, ring.anchor):
                if name not in self.groups:
                    raise UserError(f"ring coupling names group {name!r}, not one of {list(self.groups)}")
            if ring.group in dependents:
                raise UserError(f"group {ring.group!r} is coupled by two rings")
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
        legs = list(episode.legs)  # validated: at least one, each with steps >= 1 and a known mode
        per_episode = sum(int(leg.steps) for leg in legs)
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
