"""The sketch on the scene: strokes under `/sketch/strokes/<k>`, the live sample preview (its samples out of the
env's reach again on top, `/sketch/out_of_reach/<group>`), the drag gizmo."""

from __future__ import annotations

import dataclasses
import json
from typing import Callable

import numpy as np
import trimesh
import viser

from smm_studio.sketch import Blob, Curve, Region
from smm_studio.sketch.spec import Stroke
from smm_studio.studio.envview import EnvView
from smm_studio.studio.geometry import to_scene
from smm_studio.studio.sketch_editor import SketchEditor, at_height

STROKE_COLOR = (40, 40, 40)
SELECTED_COLOR = (255, 140, 0)
SUBTRACT_COLOR = (220, 40, 40)
PREVIEW_COLOR = (250, 160, 40)
OUT_OF_REACH_COLOR = (120, 0, 170)  # apart from the target (red), the preview (orange) and the runs' palette


class SketchScene:
    """Draws a `SketchEditor`'s strokes and preview for one env at a time; `on_drag(position, done)` hears the
    gizmo (`done` at the end of a drag)."""

    def __init__(self, server: viser.ViserServer, on_drag: Callable[[np.ndarray, bool], None]):
        self.server = server
        self.view: EnvView | None = None
        self.on_drag = on_drag
        self.gizmo: viser.TransformControlsHandle | None = None
        self._drawn: dict[int, tuple[str, viser.FrameHandle]] = {}  # stroke index -> (what was drawn, its node)
        self._previews: dict[str, viser.PointCloudHandle] = {}
        self._out_of_reach: dict[str, viser.PointCloudHandle] = {}

    def show_env(self, view: EnvView) -> None:
        """Draw for `view` from now on: forget the strokes drawn (and, for another env, the preview clouds)."""
        if view is not self.view:
            for clouds in (self._previews, self._out_of_reach):
                for cloud in clouds.values():
                    cloud.remove()
                clouds.clear()
        self.view = view
        for _, root in self._drawn.values():
            root.remove()
        self._drawn.clear()

    def draw_strokes(self, editor: SketchEditor, show_gizmo: bool) -> None:
        """Redraw only the strokes that changed since the last call (a click touches one or two)."""
        assert self.view is not None
        strokes = editor.spec.strokes
        for i in [i for i in self._drawn if i >= len(strokes)]:
            self._drawn.pop(i)[1].remove()
        for i, s in enumerate(strokes):
            key = json.dumps([dataclasses.asdict(s), i == editor.selected])
            if i in self._drawn and self._drawn[i][0] == key:
                continue
            if i in self._drawn:
                self._drawn[i][1].remove()
            root = self.server.scene.add_frame(f"/sketch/strokes/{i}", show_axes=False)
            self._drawn[i] = (key, root)
            self._draw_stroke(i, s, i == editor.selected)
        self._place_gizmo(editor.selected_position() if show_gizmo else None)

    def _draw_stroke(self, i: int, s: Stroke, selected: bool) -> None:
        assert self.view is not None
        scene = self.server.scene
        size = self.view.point_size
        color = SELECTED_COLOR if selected else (
            SUBTRACT_COLOR if isinstance(s, Region) and s.subtract else STROKE_COLOR)
        z = self.view.heights.get(s.group)
        base = f"/sketch/strokes/{i}"
        if isinstance(s, Curve):
            pts = np.array([at_height(q, z) for q in s.points], np.float32).reshape(-1, 3)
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
        elif isinstance(s, Blob):
            mesh = trimesh.creation.icosphere(subdivisions=1, radius=max(2 * s.std, size * 2))
            scene.add_mesh_simple(f"{base}/shape", mesh.vertices, mesh.faces, color=color, wireframe=True,
                                  position=at_height(s.mean, z))

    def _place_gizmo(self, position: np.ndarray | None) -> None:
        assert self.view is not None
        if position is None:
            if self.gizmo is not None:
                self.gizmo.remove()
                self.gizmo = None
            return
        if self.gizmo is None:
            gizmo = self.gizmo = self.server.scene.add_transform_controls(
                "/sketch/gizmo", scale=self.view.scale * 0.06, disable_rotations=True, depth_test=False)

            @gizmo.on_update
            def _(event) -> None:
                self.on_drag(np.asarray(gizmo.position), getattr(event, "phase", "end") == "end")
        self.gizmo.position = tuple(float(x) for x in position)

    def draw_preview(self, samples: np.ndarray | None, out_of_reach: np.ndarray | None = None) -> None:
        """The sample cloud of every group; hidden while the sketch has no samples. `out_of_reach` [N] bool marks
        the samples the env cannot reach, drawn again on top in their own colour."""
        assert self.view is not None
        self._draw_clouds(self._previews, "preview", samples, PREVIEW_COLOR, 1.0)
        marked = None if samples is None or out_of_reach is None or not out_of_reach.any() else samples[out_of_reach]
        self._draw_clouds(self._out_of_reach, "out_of_reach", marked, OUT_OF_REACH_COLOR, 1.5)

    def _draw_clouds(self, clouds: dict[str, viser.PointCloudHandle], name: str, samples: np.ndarray | None,
                     color: tuple[int, int, int], size: float) -> None:
        for g in self.view.groups:
            cloud = clouds.get(g.label)
            if samples is None:
                if cloud is not None:
                    cloud.visible = False
                continue
            points = to_scene(samples, g, self.view.heights.get(g.name, 0.0))
            if cloud is not None and len(cloud.points) == len(points):
                cloud.points = points  # in place: one array message, no node churn
                cloud.visible = True
            else:
                clouds[g.label] = self.server.scene.add_point_cloud(
                    f"/sketch/{name}/{g.label}", points, np.array(color, np.uint8),
                    point_size=self.view.point_size * size, precision="float32")


def _region_mesh(region: Region, z: float | None) -> trimesh.Trimesh | None:
    """A wireframe of an additive or subtracted solid (polygons are drawn as outlines instead)."""
    size = np.abs(np.asarray(region.size, float))
    center = at_height(region.center, z)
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
