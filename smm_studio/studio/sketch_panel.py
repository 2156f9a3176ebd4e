"""Sketch panel: draw strokes by clicking the scene, edit them, couple feature groups, preview the target live."""

from __future__ import annotations

import dataclasses
import json
from typing import TYPE_CHECKING

import numpy as np
import trimesh
import viser

from smm_studio import UserError
from smm_studio.sketch import Blob, Curve, Region, SketchSpec, sketch_to_samples
from smm_studio.sketch.sample import stroke_label
from smm_studio.sketch.spec import REGION_SHAPES, Stroke
from smm_studio.studio.couplings_panel import CouplingsPanel
from smm_studio.studio.envview import EnvView
from smm_studio.studio.geometry import to_scene
from smm_studio.targets import MAX_SAMPLES, MIN_SAMPLES, Target

if TYPE_CHECKING:
    from smm_studio.studio.app import StudioApp

TOOLS = ("curve", "region", "blob", "off")
NO_STROKE = "(none)"
PREVIEW_SEED = 0  # a fixed seed: the preview changes only when the drawing does
STROKE_COLOR = (40, 40, 40)
SELECTED_COLOR = (255, 140, 0)
SUBTRACT_COLOR = (220, 40, 40)
PREVIEW_COLOR = (250, 160, 40)


class SketchPanel:
    def __init__(self, app: "StudioApp"):
        self.app = app
        self.server = app.server
        self.view: EnvView | None = None
        self.spec = SketchSpec("point-mass")
        self.undo_stack: list[str] = []
        self.redo_stack: list[str] = []
        self.selected: int | None = None  # stroke index
        self.selected_point: int | None = None  # control point / vertex index within it; -1: a centre or mean
        self.preview: np.ndarray | None = None  # the last good samples
        self.preview_error: str | None = None
        self._syncing = False  # set while the panel writes its own controls, so their callbacks stay quiet
        self._drawn: dict[int, tuple[str, viser.FrameHandle]] = {}  # stroke index -> (what was drawn, its node)
        self._previews: dict[str, viser.PointCloudHandle] = {}
        self._gizmo: viser.TransformControlsHandle | None = None
        self._gizmo_moved = False
        self._dragging = False  # the gizmo shows once a handle is picked (clicked on), not for each new point
        gui = self.server.gui

        gui.add_markdown("Click the drawing plane to add points; click a point again to select it and drag its "
                         "gizmo. New strokes take the settings below; a selected stroke is edited by them.")
        self.tool = gui.add_dropdown("Click adds", TOOLS, initial_value="curve",
                                     hint="What a click in the scene adds; clicking a control point selects it.")
        self.group = gui.add_dropdown("Feature group", ("position",))
        self.samples = gui.add_number("Sample count", 4000, min=0, step=100,
                                      hint=f"Samples in the whole target, {MIN_SAMPLES}-{MAX_SAMPLES}.")
        self.status = gui.add_markdown("")
        self.use_button = gui.add_button("Use as target", icon=viser.Icon.TARGET, color="green")
        with gui.add_folder("Stroke"):
            self.stroke = gui.add_dropdown("Selected", (NO_STROKE,))
            self.info = gui.add_markdown("")
            self.new_curve = gui.add_button("New curve", icon=viser.Icon.PLUS)
            self.closed = gui.add_checkbox("Closed", False)
            self.radius = gui.add_number("Tube radius", 0.3, min=0.0, step=0.01)
            self.weight = gui.add_number("Weight", 1.0, min=0.0, step=0.1)
            self.shape = gui.add_dropdown("Region shape", REGION_SHAPES, initial_value="box")
            self.size = gui.add_vector3("Region size", (2.0, 2.0, 1.0), min=(0.0, 0.0, 0.0), step=0.01,
                                        hint="Box: half-extents; sphere: radius (x); cylinder and polygon: radius "
                                             "(x) and half-height (z).")
            self.subtract = gui.add_checkbox("Subtract", False)
            self.std = gui.add_number("Blob std", 1.0, min=0.0, step=0.01)
            with gui.add_folder("Edit", expand_by_default=False):
                self.delete_point = gui.add_button("Delete point", icon=viser.Icon.X)
                self.delete_stroke = gui.add_button("Delete stroke", icon=viser.Icon.TRASH)
        with gui.add_folder("History", expand_by_default=False):
            self.undo_button = gui.add_button("Undo", icon=viser.Icon.ARROW_BACK_UP)
            self.redo_button = gui.add_button("Redo", icon=viser.Icon.ARROW_FORWARD_UP)
            self.clear_button = gui.add_button("Clear sketch", icon=viser.Icon.ERASER)
        self.couplings = CouplingsPanel(self)
        self._wire()
        app.scene.click_listeners.append(self.on_scene_point)

    # --- wiring -----------------------------------------------------------------------------------------------

    def _wire(self) -> None:
        @self.use_button.on_click
        def _(event: viser.GuiEvent) -> None:
            self.use_as_target(event.client)

        @self.samples.on_update
        def _(event: viser.GuiEvent) -> None:
            if self._syncing:
                return
            n = int(self.samples.value)
            if not MIN_SAMPLES <= n <= MAX_SAMPLES:
                self.app.notify(event.client, "Sample count out of range",
                                f"{n} samples; the sample count must be between {MIN_SAMPLES} and {MAX_SAMPLES}")
            self.edit(lambda: setattr(self.spec, "samples", n))

        @self.group.on_update
        def _(_) -> None:
            if self._syncing or self.view is None:
                return
            group = self._group_name(self.group.value)
            if "z" not in self.view.group(group).axes:
                self.app.scene.set_plane_height(self.view.heights.get(group, 0.0))

        @self.stroke.on_update
        def _(_) -> None:
            if self._syncing:
                return
            labels = self._stroke_labels()
            self.select(labels.index(self.stroke.value) - 1 if self.stroke.value in labels else None)

        @self.new_curve.on_click
        def _(_) -> None:
            def add() -> None:
                self.spec.strokes.append(Curve([], closed=self.closed.value, radius=float(self.radius.value),
                                               weight=float(self.weight.value), group=self._current_group(),
                                               id=self._new_id("c")))
                self.selected, self.selected_point = len(self.spec.strokes) - 1, None
            self.tool.value = "curve"
            self.edit(add)

        def stroke_field(handle, kinds: tuple[type, ...], name: str, convert) -> None:
            @handle.on_update
            def _(_) -> None:
                stroke = self.current()
                if self._syncing or not isinstance(stroke, kinds):
                    return
                self.edit(lambda: setattr(stroke, name, convert(handle.value)))

        stroke_field(self.closed, (Curve,), "closed", bool)
        stroke_field(self.radius, (Curve,), "radius", float)
        stroke_field(self.weight, (Curve, Region, Blob), "weight", float)
        stroke_field(self.shape, (Region,), "shape", str)
        stroke_field(self.size, (Region,), "size", lambda v: tuple(float(x) for x in v))
        stroke_field(self.subtract, (Region,), "subtract", bool)
        stroke_field(self.std, (Blob,), "std", float)

        @self.delete_point.on_click
        def _(event: viser.GuiEvent) -> None:
            stroke = self.current()
            points = _point_list(stroke)
            if points is None or self.selected_point is None or self.selected_point < 0:
                self.app.notify(event.client, "No point selected", "click a curve point or polygon vertex first")
                return
            index = self.selected_point

            def drop() -> None:
                del points[index]
                self.selected_point = None
            self.edit(drop)

        @self.delete_stroke.on_click
        def _(event: viser.GuiEvent) -> None:
            if self.selected is None:
                self.app.notify(event.client, "No stroke selected", "choose a stroke to delete")
                return
            index = self.selected

            def drop() -> None:
                del self.spec.strokes[index]
                self.selected = self.selected_point = None
            self.edit(drop)

        @self.undo_button.on_click
        def _(_) -> None:
            self.step_history(self.undo_stack, self.redo_stack)

        @self.redo_button.on_click
        def _(_) -> None:
            self.step_history(self.redo_stack, self.undo_stack)

        @self.clear_button.on_click
        def _(_) -> None:
            def clear() -> None:
                self.spec.strokes.clear()
                self.spec.couplings.clear()
                self.selected = self.selected_point = None
            self.edit(clear)

    # --- state ------------------------------------------------------------------------------------------------

    def reset(self, view: EnvView, spec: SketchSpec | None = None) -> None:
        """A fresh (or the given) sketch for `view`'s env; history cleared."""
        if view is not self.view:
            for cloud in self._previews.values():
                cloud.remove()
            self._previews.clear()
        self.view = view
        self.undo_stack.clear()
        self.redo_stack.clear()
        labels = tuple(g.label for g in view.groups)
        self._syncing = True
        try:
            self.group.options = labels
            self.group.value = labels[0]
            self.group.visible = len(labels) > 1
            self.couplings.reset(view)
            self.radius.value = self.std.value = _round(view.scale / 200)
            half = _round(view.scale / 20)
            self.size.value = (half, half, half)
        finally:
            self._syncing = False
        self._replace(spec or SketchSpec(view.name, heights=dict(view.heights)))
        self.refresh()

    def _replace(self, spec: SketchSpec) -> None:
        assert self.view is not None
        for _, root in self._drawn.values():
            root.remove()
        self._drawn.clear()
        spec.env = self.view.name
        spec.heights = {**self.view.heights, **spec.heights}
        self.spec = spec
        self.selected = self.selected_point = None

    def current(self) -> Stroke | None:
        if self.selected is None or not 0 <= self.selected < len(self.spec.strokes):
            return None
        return self.spec.strokes[self.selected]

    def edit(self, change) -> None:
        """Apply one user edit: remember the old spec for undo, change, redraw."""
        with self.app.lock:
            before = self.spec.to_json()
            change()
            if self.spec.to_json() != before:
                self.undo_stack.append(before)
                self.redo_stack.clear()
            self.refresh()

    def step_history(self, source: list[str], sink: list[str]) -> None:
        with self.app.lock:
            if not source:
                return
            sink.append(self.spec.to_json())
            self.spec = SketchSpec.from_json(source.pop())
            if self.current() is None:
                self.selected = None
            self.selected_point = None
            self.refresh()

    def select(self, index: int | None, point: int | None = None) -> None:
        with self.app.lock:
            self.selected = index if index is not None and 0 <= index < len(self.spec.strokes) else None
            self.selected_point = point if self.selected is not None else None
            self.refresh(resample=False)

    def _new_id(self, prefix: str) -> str:
        taken = {s.id for s in self.spec.strokes}
        i = 1
        while f"{prefix}{i}" in taken:
            i += 1
        return f"{prefix}{i}"

    def _group_name(self, label: str) -> str:
        assert self.view is not None
        return next((g.name for g in self.view.groups if g.label == label), self.view.groups[0].name)

    def _current_group(self) -> str:
        return self._group_name(self.group.value)

    def _stroke_labels(self) -> list[str]:
        labels = [NO_STROKE]
        for i, s in enumerate(self.spec.strokes):
            group = f" · {s.group}" if s.group else ""
            labels.append(f"{i + 1}: {s.kind} {s.id} ({_brief(s)}){group}")
        return labels

    # --- clicks -----------------------------------------------------------------------------------------------

    def on_scene_point(self, client: viser.ClientHandle | None, point: np.ndarray, origin: np.ndarray,
                       direction: np.ndarray) -> None:
        with self.app.lock:  # click callbacks run on a thread pool; two quick clicks must not interleave
            self._on_scene_point(point, origin, direction)

    def _on_scene_point(self, point: np.ndarray, origin: np.ndarray, direction: np.ndarray) -> None:
        tool = self.tool.value
        if tool == "off" or self.view is None:
            return
        picked = self._pick(origin, direction)
        if picked is not None:
            self._dragging = True
            self.select(*picked)
            return
        self._dragging = False  # a new point gets no gizmo: it would cost every frame while one keeps clicking
        group = self._current_group()
        p = tuple(float(x) for x in point)
        stroke = self.current()

        def add() -> None:
            if tool == "curve":
                if isinstance(stroke, Curve) and stroke.group == group:
                    stroke.points.append(p)
                    self.selected_point = len(stroke.points) - 1
                else:
                    self.spec.strokes.append(Curve([p], closed=self.closed.value, radius=float(self.radius.value),
                                                   weight=float(self.weight.value), group=group,
                                                   id=self._new_id("c")))
                    self.selected, self.selected_point = len(self.spec.strokes) - 1, 0
            elif tool == "region":
                shape = self.shape.value
                if shape == "polygon" and isinstance(stroke, Region) and stroke.shape == "polygon" \
                        and stroke.group == group:
                    stroke.vertices.append(p[:2])
                    self.selected_point = len(stroke.vertices) - 1
                    return
                self.spec.strokes.append(Region(
                    shape, p, tuple(float(x) for x in self.size.value), [p[:2]] if shape == "polygon" else [],
                    subtract=self.subtract.value, weight=float(self.weight.value), group=group,
                    id=self._new_id("r")))
                self.selected, self.selected_point = len(self.spec.strokes) - 1, 0 if shape == "polygon" else -1
            else:
                self.spec.strokes.append(Blob(p, float(self.std.value), weight=float(self.weight.value),
                                              group=group, id=self._new_id("b")))
                self.selected, self.selected_point = len(self.spec.strokes) - 1, -1
        self.edit(add)

    def handles(self) -> list[tuple[int, int, np.ndarray]]:
        """(stroke, point, scene position) of every draggable point: curve points, polygon vertices, centres."""
        assert self.view is not None
        out = []
        for i, s in enumerate(self.spec.strokes):
            z = self.view.heights.get(s.group)
            if isinstance(s, Curve):
                out += [(i, j, _at_height(q, z)) for j, q in enumerate(s.points)]
            elif isinstance(s, Region) and s.shape == "polygon":
                out += [(i, j, _at_height((v[0], v[1], s.center[2]), z)) for j, v in enumerate(s.vertices)]
            else:
                out.append((i, -1, _at_height(s.center if isinstance(s, Region) else s.mean, z)))
        return out

    def _pick(self, origin: np.ndarray, direction: np.ndarray) -> tuple[int, int] | None:
        """The handle nearest the click ray, if the ray passes within a few point sizes of it."""
        assert self.view is not None
        direction = direction / max(np.linalg.norm(direction), 1e-12)
        best, best_d = None, 3 * self.view.point_size * 2
        for i, j, q in self.handles():
            rel = q - origin
            d = float(np.linalg.norm(rel - (rel @ direction) * direction))
            if d < best_d:
                best, best_d = (i, j), d
        return best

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

    # --- target -----------------------------------------------------------------------------------------------

    def samples_now(self) -> np.ndarray:
        assert self.view is not None
        return sketch_to_samples(self.spec, self.view.spec.feature_names, np.random.default_rng(PREVIEW_SEED))

    def use_as_target(self, client: viser.ClientHandle | None) -> Target | None:
        assert self.view is not None
        try:
            target = Target(self.samples_now(), self.view.spec.feature_names, self.view.name,
                            self.view.spec.default_horizon, name="sketch", sketch=self.spec.to_json())
        except UserError as exc:
            self.app.notify(client, "Cannot use the sketch as target", str(exc))
            return None
        self.app.set_target(target)
        return target

    # --- drawing ----------------------------------------------------------------------------------------------

    def refresh(self, resample: bool = True) -> None:
        """Sync controls with the spec, redraw strokes, recompute the preview cloud."""
        if self.view is None:
            return
        with self.app.lock, self.server.atomic():
            self._sync_controls()
            self._draw_strokes()
            if resample:
                self._draw_preview()
        self.server.flush()  # the edit's feedback goes out now, not at the next message window (up to 1/60 s)

    def _sync_controls(self) -> None:
        self._syncing = True
        try:
            labels = self._stroke_labels()
            if tuple(self.stroke.options) != tuple(labels):
                self.stroke.options = labels
            _set(self.stroke, labels[self.selected + 1] if self.current() is not None else NO_STROKE)
            _set(self.samples, self.spec.samples)
            s = self.current()
            if isinstance(s, (Curve, Region, Blob)):
                _set(self.weight, s.weight)
            if isinstance(s, Curve):
                _set(self.closed, s.closed)
                _set(self.radius, s.radius)
            if isinstance(s, Region):
                _set(self.shape, s.shape)
                _set(self.size, tuple(s.size))
                _set(self.subtract, s.subtract)
            if isinstance(s, Blob):
                _set(self.std, s.std)
            self.couplings.sync()
            _set(self.undo_button, not self.undo_stack, "disabled")
            _set(self.redo_button, not self.redo_stack, "disabled")
            if s is None:
                info = f"{len(self.spec.strokes)} strokes. Click the scene to add a {self.tool.value}."
            else:
                point = "" if self.selected_point is None else f", point {self.selected_point}"
                info = f"**{stroke_label(s, self.selected)}**{point}: {_describe(s)}"
            _set(self.info, info, "content")
        finally:
            self._syncing = False

    def _draw_strokes(self) -> None:
        """Redraw only the strokes that changed since the last call (a click touches one or two)."""
        assert self.view is not None
        for i in [i for i in self._drawn if i >= len(self.spec.strokes)]:
            self._drawn.pop(i)[1].remove()
        for i, s in enumerate(self.spec.strokes):
            key = json.dumps([dataclasses.asdict(s), i == self.selected])
            if i in self._drawn and self._drawn[i][0] == key:
                continue
            if i in self._drawn:
                self._drawn[i][1].remove()
            root = self.server.scene.add_frame(f"/sketch/strokes/{i}", show_axes=False)
            self._drawn[i] = (key, root)
            self._draw_stroke(i, s)
        self._place_gizmo()

    def _draw_stroke(self, i: int, s: Stroke) -> None:
        assert self.view is not None
        scene = self.server.scene
        size = self.view.point_size
        color = SELECTED_COLOR if i == self.selected else (
            SUBTRACT_COLOR if isinstance(s, Region) and s.subtract else STROKE_COLOR)
        z = self.view.heights.get(s.group)
        base = f"/sketch/strokes/{i}"
        if isinstance(s, Curve):
            pts = np.array([_at_height(q, z) for q in s.points], np.float32).reshape(-1, 3)
            if len(pts):
                scene.add_point_cloud(f"{base}/points", pts, np.array(color, np.uint8), point_size=size * 4,
                                      point_shape="circle", precision="float32")
            if len(pts) >= 2:
                scene.add_spline_catmull_rom(f"{base}/line", pts, curve_type="catmullrom", tension=0.5,
                                             closed=s.closed, thickness=size * 0.8, color=color)
        elif isinstance(s, Region):
            mesh = _region_mesh(s, z)
            if mesh is not None:
                scene.add_mesh_simple(f"{base}/shape", mesh.vertices, mesh.faces, color=color, wireframe=True)
            if s.shape == "polygon" and s.vertices:
                zz = s.center[2] if z is None else z
                pts = np.array([(v[0], v[1], zz) for v in s.vertices], np.float32)
                scene.add_point_cloud(f"{base}/points", pts, np.array(color, np.uint8), point_size=size * 4,
                                      point_shape="circle", precision="float32")
                loop = np.stack([pts, np.roll(pts, -1, axis=0)], axis=1)
                scene.add_line_segments(f"{base}/outline", loop, color, thickness=size * 0.8)
        else:
            mesh = trimesh.creation.icosphere(subdivisions=1, radius=max(2 * s.std, size * 2))
            scene.add_mesh_simple(f"{base}/shape", mesh.vertices, mesh.faces, color=color, wireframe=True,
                                  position=_at_height(s.mean, z))

    def _place_gizmo(self) -> None:
        assert self.view is not None
        position = next((q for i, j, q in self.handles() if i == self.selected and j == self.selected_point), None)
        if position is None or not self._dragging:
            if self._gizmo is not None:
                self._gizmo.remove()
                self._gizmo = None
            return
        if self._gizmo is None:
            self._gizmo = self.server.scene.add_transform_controls(
                "/sketch/gizmo", scale=self.view.scale * 0.06, disable_rotations=True, depth_test=False)

            @self._gizmo.on_update
            def _(event) -> None:
                assert self._gizmo is not None
                with self.app.lock:
                    if not self._gizmo_moved:  # one undo step per drag
                        self.undo_stack.append(self.spec.to_json())
                        self.redo_stack.clear()
                        self._gizmo_moved = True
                    self.move_selected(np.asarray(self._gizmo.position))
                    self.refresh()
                if getattr(event, "phase", "end") == "end":
                    self._gizmo_moved = False
        self._gizmo.position = tuple(float(x) for x in position)

    def _draw_preview(self) -> None:
        assert self.view is not None
        scene = self.server.scene
        try:
            samples = self.samples_now()
            self.preview, self.preview_error = samples, None
            self.status.content = f"Preview: {len(samples)} samples."
        except UserError as exc:
            self.preview, self.preview_error = None, str(exc)
            self.status.content = f"Preview: {exc}" if self.spec.strokes else "Nothing drawn yet."
        for g in self.view.groups:
            cloud = self._previews.get(g.label)
            if self.preview is None:
                if cloud is not None:
                    cloud.visible = False
                continue
            points = to_scene(self.preview, g, self.view.heights.get(g.name, 0.0))
            if cloud is not None and len(cloud.points) == len(points):
                cloud.points = points  # in place: one array message, no node churn
                cloud.visible = True
            else:
                self._previews[g.label] = scene.add_point_cloud(
                    f"/sketch/preview/{g.label}", points, np.array(PREVIEW_COLOR, np.uint8),
                    point_size=self.view.point_size, precision="float32")


# --- helpers ------------------------------------------------------------------------------------------------------

def _set(handle, value, attribute: str = "value") -> None:
    """Assign only on change: every assignment is a message to every browser."""
    if getattr(handle, attribute) != value:
        setattr(handle, attribute, value)


def _round(x: float) -> float:
    return float(f"{x:.1g}")


def _at_height(q, z: float | None) -> np.ndarray:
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


def _region_mesh(region: Region, z: float | None) -> trimesh.Trimesh | None:
    """A wireframe of an additive or subtracted solid (polygons are drawn as outlines instead)."""
    size = np.abs(np.asarray(region.size, float))
    center = _at_height(region.center, z)
    tiny = 1e-6
    if region.shape == "box":
        mesh = trimesh.creation.box(extents=np.maximum(2 * size, tiny))
    elif region.shape == "sphere":
        mesh = trimesh.creation.icosphere(subdivisions=2, radius=max(size[0], tiny))
    elif region.shape == "cylinder":
        mesh = trimesh.creation.cylinder(radius=max(size[0], tiny), height=max(2 * size[2], tiny), sections=24)
    else:
        return None
    mesh.apply_translation(center)
    return mesh
