"""The sketch being edited, without viser: strokes, the selection, and undo/redo of whole-spec snapshots.

The sketch panel drives it from its controls and clicks and draws what it holds; tests drive it directly.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from smm_studio.envs import DEFAULT_ENV
from smm_studio.sketch import Blob, Curve, Region, SketchSamples, SketchSpec, sample_sketch
from smm_studio.sketch.spec import Stroke, stroke_label

NO_STROKE = "(none)"
PREVIEW_SEED = 0  # a fixed seed: the preview changes only when the drawing does


@dataclass
class StrokeSettings:
    """What a new stroke gets (the panel's controls)."""

    closed: bool = False
    radius: float = 0.3
    weight: float = 1.0
    shape: str = "box"
    size: tuple[float, float, float] = (2.0, 2.0, 1.0)
    subtract: bool = False
    std: float = 1.0


class SketchEditor:
    """One env's sketch: `spec`, the selected stroke and point, and the undo and redo stacks (JSON snapshots).

    `heights` is where each planar group sits in the scene: a stroke of such a group is shown (and picked) there."""

    def __init__(self, env: str = DEFAULT_ENV, heights: dict[str, float] | None = None):
        self.heights: dict[str, float] = dict(heights or {})
        self.spec = SketchSpec(env, heights=dict(self.heights))
        self.undo_stack: list[str] = []
        self.redo_stack: list[str] = []
        self.selected: int | None = None  # stroke index
        self.selected_point: int | None = None  # control point / vertex index within it; -1: a centre or mean

    # --- state ------------------------------------------------------------------------------------------------

    def reset(self, env: str, heights: dict[str, float], spec: SketchSpec | None = None) -> None:
        """A fresh (or the given) sketch for env `env`; history cleared."""
        self.heights = dict(heights)
        self.undo_stack.clear()
        self.redo_stack.clear()
        self.spec = SketchSpec(env, heights=dict(heights))
        self.load(spec or self.spec)

    def load(self, spec: SketchSpec) -> None:
        """Edit `spec` from now on (inside `edit` for an undoable replacement); it is made this env's."""
        spec.env = self.spec.env
        spec.heights = {**self.heights, **spec.heights}
        self.spec = spec
        self.selected = self.selected_point = None

    def current(self) -> Stroke | None:
        if self.selected is None or not 0 <= self.selected < len(self.spec.strokes):
            return None
        return self.spec.strokes[self.selected]

    def edit(self, change: Callable[[], None], continues: bool = False) -> bool:
        """Apply one user edit; True when it changed the spec. It becomes one undo step unless it `continues`
        the previous one (the rest of a drag)."""
        before = self.spec.to_json()
        change()
        changed = self.spec.to_json() != before
        if changed and not continues:
            self.undo_stack.append(before)
            self.redo_stack.clear()
        return changed

    def undo(self) -> bool:
        return self._step(self.undo_stack, self.redo_stack)

    def redo(self) -> bool:
        return self._step(self.redo_stack, self.undo_stack)

    def _step(self, source: list[str], sink: list[str]) -> bool:
        if not source:
            return False
        sink.append(self.spec.to_json())
        self.spec = SketchSpec.from_json(source.pop())
        if self.current() is None:
            self.selected = None
        self.selected_point = None
        return True

    def select(self, index: int | None, point: int | None = None) -> None:
        self.selected = index if index is not None and 0 <= index < len(self.spec.strokes) else None
        self.selected_point = point if self.selected is not None else None

    def new_id(self, prefix: str) -> str:
        taken = {s.id for s in self.spec.strokes}
        i = 1
        while f"{prefix}{i}" in taken:
            i += 1
        return f"{prefix}{i}"

    def stroke_labels(self) -> list[str]:
        """The stroke dropdown's options: `NO_STROKE`, then one per stroke in order."""
        labels = [NO_STROKE]
        for i, s in enumerate(self.spec.strokes):
            group = f" · {s.group}" if s.group else ""
            labels.append(f"{i + 1}: {s.kind} {s.id} ({_brief(s)}){group}")
        return labels

    def info(self, tool: str) -> str:
        """A line about the selection (or what a click would add)."""
        s = self.current()
        if s is None:
            return f"{len(self.spec.strokes)} strokes. Click the scene to add a {tool}."
        point = "" if self.selected_point is None else f", point {self.selected_point}"
        return f"**{stroke_label(s, self.selected)}**{point}: {_describe(s)}"

    # --- edits (call them inside `edit`) ----------------------------------------------------------------------

    def new_curve(self, group: str, settings: StrokeSettings) -> None:
        """An empty curve, selected: the next clicks add its points."""
        self.spec.strokes.append(Curve([], closed=settings.closed, radius=settings.radius, weight=settings.weight,
                                       group=group, id=self.new_id("c")))
        self.selected, self.selected_point = len(self.spec.strokes) - 1, None

    def add_at(self, tool: str, group: str, point: np.ndarray, settings: StrokeSettings) -> None:
        """A click with `tool` ("curve", "region" or "blob") at `point`: extend the selected curve (or polygon) of
        the same group, else add a new stroke there; the new point or stroke is selected."""
        p = tuple(float(x) for x in point)
        stroke = self.current()
        if tool == "curve":
            if isinstance(stroke, Curve) and stroke.group == group:
                stroke.points.append(p)
                self.selected_point = len(stroke.points) - 1
            else:
                self.spec.strokes.append(Curve([p], closed=settings.closed, radius=settings.radius,
                                               weight=settings.weight, group=group, id=self.new_id("c")))
                self.selected, self.selected_point = len(self.spec.strokes) - 1, 0
        elif tool == "region":
            shape = settings.shape
            if shape == "polygon" and isinstance(stroke, Region) and stroke.shape == "polygon" \
                    and stroke.group == group:
                stroke.vertices.append(p[:2])
                self.selected_point = len(stroke.vertices) - 1
                return
            self.spec.strokes.append(Region(
                shape, p, tuple(float(x) for x in settings.size), [p[:2]] if shape == "polygon" else [],
                subtract=settings.subtract, weight=settings.weight, group=group, id=self.new_id("r")))
            self.selected, self.selected_point = len(self.spec.strokes) - 1, 0 if shape == "polygon" else -1
        else:
            self.spec.strokes.append(Blob(p, settings.std, weight=settings.weight, group=group, id=self.new_id("b")))
            self.selected, self.selected_point = len(self.spec.strokes) - 1, -1

    def move_selected(self, position: np.ndarray) -> None:
        """Move the selected handle (the gizmo's drag)."""
        stroke = self.current()
        if stroke is None or self.selected_point is None:
            return
        p = tuple(float(x) for x in position)
        j = self.selected_point
        if isinstance(stroke, Curve) and 0 <= j < len(stroke.points):
            planar = stroke.group in self.spec.heights
            stroke.points[j] = (p[0], p[1], stroke.points[j][2]) if planar else p
        elif isinstance(stroke, Region) and stroke.shape == "polygon" and 0 <= j < len(stroke.vertices):
            stroke.vertices[j] = p[:2]
        elif isinstance(stroke, Region):
            stroke.center = p
        elif isinstance(stroke, Blob):
            stroke.mean = p

    def point_selected(self) -> bool:
        """A curve point or polygon vertex (not a centre) is selected: `delete_point` has something to delete."""
        return _point_list(self.current()) is not None and self.selected_point is not None \
            and self.selected_point >= 0

    def delete_point(self) -> None:
        points = _point_list(self.current())
        if points is not None and self.selected_point is not None and self.selected_point >= 0:
            del points[self.selected_point]
            self.selected_point = None

    def delete_stroke(self) -> None:
        if self.selected is not None:
            del self.spec.strokes[self.selected]
            self.selected = self.selected_point = None

    def clear(self) -> None:
        self.spec.strokes.clear()
        self.spec.couplings.clear()
        self.selected = self.selected_point = None

    # --- reading ----------------------------------------------------------------------------------------------

    def handles(self) -> list[tuple[int, int, np.ndarray]]:
        """(stroke, point, scene position) of every draggable point: curve points, polygon vertices, centres."""
        out = []
        for i, s in enumerate(self.spec.strokes):
            z = self.heights.get(s.group)
            if isinstance(s, Curve):
                out += [(i, j, at_height(q, z)) for j, q in enumerate(s.points)]
            elif isinstance(s, Region) and s.shape == "polygon":
                out += [(i, j, at_height((v[0], v[1], s.center[2]), z)) for j, v in enumerate(s.vertices)]
            else:
                out.append((i, -1, at_height(s.center if isinstance(s, Region) else s.mean, z)))
        return out

    def pick(self, origin: np.ndarray, direction: np.ndarray, within: float) -> tuple[int, int] | None:
        """The (stroke, point) of the handle nearest the ray, if the ray passes closer than `within` to it."""
        direction = direction / max(np.linalg.norm(direction), 1e-12)
        best, best_d = None, within
        for i, j, q in self.handles():
            rel = q - origin
            d = float(np.linalg.norm(rel - (rel @ direction) * direction))
            if d < best_d:
                best, best_d = (i, j), d
        return best

    def selected_position(self) -> np.ndarray | None:
        return next((q for i, j, q in self.handles() if i == self.selected and j == self.selected_point), None)

    def samples(self, feature_names: tuple[str, ...] | list[str]) -> np.ndarray:
        """The sketch's samples at the preview seed (raises UserError for a sketch that cannot be sampled)."""
        return self.sampled(feature_names).samples

    def sampled(self, feature_names: tuple[str, ...] | list[str]) -> SketchSamples:
        """`samples` with each sample's stroke, where the sketch defines one (see `SketchSamples`)."""
        return sample_sketch(self.spec, feature_names, np.random.default_rng(PREVIEW_SEED))


def at_height(q, z: float | None) -> np.ndarray:
    """A stroke's scene point; a planar group's strokes are shown at its height."""
    p = np.array(q, dtype=float)
    if z is not None:
        p[2] = z
    return p


def _point_list(stroke: Stroke | None) -> list | None:
    if isinstance(stroke, Curve):
        return stroke.points
    if isinstance(stroke, Region) and stroke.shape == "polygon":
        return stroke.vertices
    return None


def _brief(s: Stroke) -> str:
    if isinstance(s, Curve):
        return f"{len(s.points)} points"
    if isinstance(s, Region):
        return ("- " if s.subtract else "+ ") + s.shape
    return f"std {s.std:g}"


def _describe(s: Stroke) -> str:
    if isinstance(s, Curve):
        return f"{len(s.points)} points, {'closed' if s.closed else 'open'}, tube {s.radius:g}, weight {s.weight:g}"
    if isinstance(s, Region):
        return f"{'subtract' if s.subtract else 'add'} {s.shape} at {_fmt(s.center)} size {_fmt(s.size)}"
    return f"blob at {_fmt(s.mean)}, std {s.std:g}, weight {s.weight:g}"


def _fmt(v) -> str:
    return "(" + ", ".join(f"{x:.3g}" for x in v) + ")"
