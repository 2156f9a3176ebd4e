"""Sketch panel: the controls that draw strokes by clicking the scene, edit them and preview the target live,
marking the samples the env cannot reach.

The sketch itself is a `SketchEditor` (no viser); `SketchScene` draws it; this module wires controls to both.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import viser

from smm_studio.common import UserError
from smm_studio.sketch import Blob, Curve, Region, SketchSpec
from smm_studio.sketch.spec import REGION_SHAPES
from smm_studio.studio.context import StudioContext
from smm_studio.studio.controls import assign
from smm_studio.studio.couplings_panel import CouplingsPanel
from smm_studio.studio.envview import EnvView
from smm_studio.studio.sketch_editor import NO_STROKE, SketchEditor, StrokeSettings
from smm_studio.studio.sketch_scene import SketchScene
from smm_studio.targets import MAX_SAMPLES, MIN_SAMPLES, Target, reach_report

TOOLS = ("curve", "region", "blob", "off")
PICK_POINT_SIZES = 6  # a click this many point sizes from a handle picks it


class SketchPanel:
    """`set_plane_height(z)` puts the drawing plane where a planar feature group lives (the scene panel's job)."""

    def __init__(self, ctx: StudioContext, set_plane_height: Callable[[float], None]):
        self.ctx = ctx
        self.server = ctx.server
        self.set_plane_height = set_plane_height
        self.view: EnvView | None = None
        self.editor = SketchEditor()
        self.drawing = SketchScene(self.server, self._on_drag)
        self.preview: np.ndarray | None = None  # the last good samples
        self.preview_error: str | None = None
        self._syncing = False  # set while the panel writes its own controls, so their callbacks stay quiet
        self._gizmo_moved = False  # the current drag has changed the sketch (and made its one undo step)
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
        self.couplings = CouplingsPanel(ctx, self.editor, self.edit)
        self._wire()

    @property
    def spec(self) -> SketchSpec:
        """The sketch being edited."""
        return self.editor.spec

    # --- wiring -----------------------------------------------------------------------------------------------

    def _wire(self) -> None:
        editor = self.editor

        @self.use_button.on_click
        def _(event: viser.GuiEvent) -> None:
            self.use_as_target(event.client)

        @self.samples.on_update
        def _(event: viser.GuiEvent) -> None:
            if self._syncing:
                return
            n = int(self.samples.value)
            if not MIN_SAMPLES <= n <= MAX_SAMPLES:
                self.ctx.notify(event.client, "Sample count out of range",
                                f"{n} samples; the sample count must be between {MIN_SAMPLES} and {MAX_SAMPLES}")
            self.edit(lambda: setattr(editor.spec, "samples", n))

        @self.group.on_update
        def _(_) -> None:
            if self._syncing or self.view is None:
                return
            group = self.view.group_name(self.group.value)
            if "z" not in self.view.group(group).axes:
                self.set_plane_height(self.view.heights.get(group, 0.0))

        @self.stroke.on_update
        def _(_) -> None:
            if self._syncing:
                return
            labels = editor.stroke_labels()
            self.select(labels.index(self.stroke.value) - 1 if self.stroke.value in labels else None)

        @self.new_curve.on_click
        def _(_) -> None:
            self.tool.value = "curve"
            self.edit(lambda: editor.new_curve(self._current_group(), self._settings()))

        def stroke_field(handle, kinds: tuple[type, ...], name: str, convert) -> None:
            @handle.on_update
            def _(_) -> None:
                stroke = editor.current()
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
            if not editor.point_selected():
                self.ctx.notify(event.client, "No point selected", "click a curve point or polygon vertex first")
                return
            self.edit(editor.delete_point)

        @self.delete_stroke.on_click
        def _(event: viser.GuiEvent) -> None:
            if editor.selected is None:
                self.ctx.notify(event.client, "No stroke selected", "choose a stroke to delete")
                return
            self.edit(editor.delete_stroke)

        @self.undo_button.on_click
        def _(_) -> None:
            self._history(editor.undo)

        @self.redo_button.on_click
        def _(_) -> None:
            self._history(editor.redo)

        @self.clear_button.on_click
        def _(_) -> None:
            self.edit(editor.clear)

    # --- state ------------------------------------------------------------------------------------------------

    def reset(self, view: EnvView, spec: SketchSpec | None = None) -> None:
        """A fresh (or the given) sketch for `view`'s env; history cleared."""
        self.view = view
        self.drawing.show_env(view)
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
        self.editor.reset(view.name, view.heights, spec)
        self.refresh()

    def edit(self, change: Callable[[], None]) -> None:
        """Apply one user edit to the editor (one undo step) and redraw."""
        with self.ctx.lock:
            self.editor.edit(change)
            self.refresh()

    def _history(self, step: Callable[[], bool]) -> None:
        with self.ctx.lock:
            if step():
                self.refresh()

    def select(self, index: int | None, point: int | None = None) -> None:
        with self.ctx.lock:
            self.editor.select(index, point)
            self.refresh(resample=False)

    def _current_group(self) -> str:
        assert self.view is not None
        return self.view.group_name(self.group.value)

    def _settings(self) -> StrokeSettings:
        return StrokeSettings(closed=self.closed.value, radius=float(self.radius.value),
                              weight=float(self.weight.value), shape=self.shape.value,
                              size=tuple(float(x) for x in self.size.value), subtract=self.subtract.value,
                              std=float(self.std.value))

    # --- clicks and drags -------------------------------------------------------------------------------------

    def on_scene_point(self, client: viser.ClientHandle | None, point: np.ndarray, origin: np.ndarray,
                       direction: np.ndarray) -> None:
        """A click that landed on the scene at `point`: pick the handle under the ray, or add with the tool."""
        with self.ctx.lock:  # click callbacks run on a thread pool; two quick clicks must not interleave
            tool = self.tool.value
            if tool == "off" or self.view is None:
                return
            picked = self.editor.pick(origin, direction, PICK_POINT_SIZES * self.view.point_size)
            if picked is not None:
                self._dragging = True
                self.select(*picked)
                return
            self._dragging = False  # a new point gets no gizmo: it would cost every frame while one keeps clicking
            group, settings = self._current_group(), self._settings()
            self.edit(lambda: self.editor.add_at(tool, group, point, settings))

    def _on_drag(self, position: np.ndarray, done: bool) -> None:
        with self.ctx.lock:
            # The whole drag is one undo step: the first update that moves something makes it.
            changed = self.editor.edit(lambda: self.editor.move_selected(position), continues=self._gizmo_moved)
            self._gizmo_moved = (self._gizmo_moved or changed) and not done
            self.refresh()

    # --- target -----------------------------------------------------------------------------------------------

    def use_as_target(self, client: viser.ClientHandle | None) -> Target | None:
        assert self.view is not None
        try:
            drawn = self.editor.sampled(self.view.spec.feature_names)
            target = Target(drawn.samples, self.view.spec.feature_names, self.view.name,
                            self.view.spec.default_horizon, name="sketch", sketch=self.editor.spec.to_json(),
                            stroke_names=drawn.stroke_names, stroke_labels=drawn.stroke_labels)
        except UserError as exc:
            self.ctx.notify(client, "Cannot use the sketch as target", str(exc))
            return None
        self.ctx.set_target(target, None)
        reach = target.reach()
        if reach.worth_a_warning():
            self.ctx.notify(client, "Part of the target is out of reach", reach.warning(self.view.spec.metric_radius))
        return target

    # --- drawing ----------------------------------------------------------------------------------------------

    def refresh(self, resample: bool = True) -> None:
        """Sync controls with the editor, redraw strokes, recompute the preview cloud."""
        if self.view is None:
            return
        with self.ctx.lock, self.server.atomic():
            self._sync_controls()
            self.drawing.draw_strokes(self.editor, show_gizmo=self._dragging)
            if resample:
                self._preview()
        self.server.flush()  # the edit's feedback goes out now, not at the next message window (up to 1/60 s)

    def _sync_controls(self) -> None:
        editor = self.editor
        self._syncing = True
        try:
            labels = editor.stroke_labels()
            if tuple(self.stroke.options) != tuple(labels):
                self.stroke.options = labels
            s = editor.current()
            assign(self.stroke, labels[editor.selected + 1] if s is not None else NO_STROKE)
            assign(self.samples, editor.spec.samples)
            if isinstance(s, (Curve, Region, Blob)):
                assign(self.weight, s.weight)
            if isinstance(s, Curve):
                assign(self.closed, s.closed)
                assign(self.radius, s.radius)
            if isinstance(s, Region):
                assign(self.shape, s.shape)
                assign(self.size, tuple(s.size))
                assign(self.subtract, s.subtract)
            if isinstance(s, Blob):
                assign(self.std, s.std)
            self.couplings.sync()
            assign(self.undo_button, not editor.undo_stack, "disabled")
            assign(self.redo_button, not editor.redo_stack, "disabled")
            assign(self.info, editor.info(self.tool.value), "content")
        finally:
            self._syncing = False

    def _preview(self) -> None:
        assert self.view is not None
        out = None
        try:
            drawn = self.editor.sampled(self.view.spec.feature_names)
            self.preview, self.preview_error = drawn.samples, None
            reach = reach_report(drawn.samples, self.view.name, drawn.stroke_names, drawn.stroke_labels)
            warning = (f" **Out of reach** (purple): {reach.warning(self.view.spec.metric_radius)}."
                       if reach.worth_a_warning() else "")
            self.status.content = f"Preview: {len(self.preview)} samples.{warning}"
            out = reach.out
        except UserError as exc:
            self.preview, self.preview_error = None, str(exc)
            self.status.content = f"Preview: {exc}" if self.editor.spec.strokes else "Nothing drawn yet."
        self.drawing.draw_preview(self.preview, out)


def _round(x: float) -> float:
    return float(f"{x:.1g}")
