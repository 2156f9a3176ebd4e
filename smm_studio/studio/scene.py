"""Scene panel: the env's geometry and feature bounds, the drawing plane, and where clicks land."""

from __future__ import annotations

import asyncio
import concurrent.futures
from typing import Callable

import numpy as np
import trimesh
import viser

from smm_studio.studio.context import StudioContext
from smm_studio.studio.envview import EnvView
from smm_studio.studio.geometry import box_edges, group_bounds, ray_plane, segment_prisms

PLANES = {"horizontal (z)": 2, "x = const": 0, "y = const": 1}
LANDS_ON = ("plane", "surfaces", "nearest")
PLANE_LINES = 11  # grid lines each way


class ScenePanel:
    """The env on the scene and the drawing plane; each click that lands goes to every `click_listeners` entry."""

    def __init__(self, ctx: StudioContext):
        self.server = ctx.server
        self.view: EnvView | None = None
        self._env_root: viser.FrameHandle | None = None
        self.click_listeners: list[Callable[[viser.ClientHandle | None, np.ndarray, np.ndarray, np.ndarray], None]] = []
        gui = self.server.gui
        with gui.add_folder("Drawing plane", expand_by_default=False):
            self.orientation = gui.add_dropdown("Plane", tuple(PLANES), initial_value="horizontal (z)")
            self.offset = gui.add_slider("Offset", min=-1.0, max=1.0, step=0.01, initial_value=0.0)
            self.lands_on = gui.add_dropdown("Clicks land on", LANDS_ON, initial_value="plane")
            self.show_plane = gui.add_checkbox("Show plane", True)

        @self.orientation.on_update
        def _(_) -> None:
            self._fit_offset_slider()
            self._draw_plane()

        @self.offset.on_update
        def _(_) -> None:
            self._draw_plane()

        @self.show_plane.on_update
        def _(_) -> None:
            self._draw_plane()

        # Clicks must land in the order they were made (curve points), and off the event loop: an async callback
        # (viser keeps those in order) hands each to one worker thread.
        self._clicks = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="studio-clicks")

        @self.server.scene.on_click()
        async def _(event: viser.ScenePointerEvent) -> None:
            origin, direction = np.asarray(event.ray_origin, float), np.asarray(event.ray_direction, float)
            await asyncio.get_running_loop().run_in_executor(
                self._clicks, self.handle_ray, event.client, origin, direction)

    # --- env --------------------------------------------------------------------------------------------------

    def show_env(self, view: EnvView) -> None:
        self.view = view
        scene = self.server.scene
        with self.server.atomic():
            if self._env_root is not None:
                self._env_root.remove()  # cascades to the old env's geometry and bounds
            self._env_root = scene.add_frame("/env", show_axes=False)
            for i, mesh in enumerate(view.meshes):
                # Toon shading, one colour per mesh: physically based materials cost software WebGL several
                # times more per pixel, and every click's feedback waits for a frame.
                scene.add_mesh_simple(f"/env/geometry/{i}", mesh.vertices, mesh.faces, color=_mesh_color(mesh),
                                      material="toon3", flat_shading=True, cast_shadow=False, receive_shadow=False)
            low, high = view.spec.bounds()
            for g in view.groups:
                lo, hi = group_bounds(g, low, high, view.heights.get(g.name, 0.0))
                add_segments(scene, f"/env/bounds/{g.label}", box_edges(lo, hi), (120, 120, 120), view.scale * 1.5e-3)
                ranges = ", ".join(f"{a} [{low[c]:g}, {high[c]:g}]" for a, c in zip(g.axes, g.columns))
                scene.add_label(f"/env/bounds/{g.label}/label", f"{g.label}: {ranges}", position=tuple(hi))
            scene.add_frame("/env/axes", axes_length=view.scale * 0.08, axes_radius=view.scale * 0.002)
        self.orientation.value = "horizontal (z)"
        self._fit_offset_slider()
        self._draw_plane()

    def close(self) -> None:
        self._clicks.shutdown(wait=True)

    def plane(self) -> tuple[np.ndarray, float]:
        normal = np.zeros(3)
        normal[PLANES[self.orientation.value]] = 1.0
        return normal, float(self.offset.value)

    def set_plane_height(self, z: float) -> None:
        """Put a horizontal drawing plane at z (where a planar feature group lives)."""
        self.orientation.value = "horizontal (z)"
        self.offset.value = float(np.clip(z, self.offset.min, self.offset.max))

    def _fit_offset_slider(self) -> None:
        if self.view is None:
            return
        axis = PLANES[self.orientation.value]
        lo, hi = float(self.view.low[axis]), float(self.view.high[axis])
        span = max(hi - lo, 1e-3)
        self.offset.min, self.offset.max = lo, hi
        self.offset.step = float(10 ** np.floor(np.log10(span / 200)))
        default = self.view.heights.get(self.view.groups[0].name, 0.0) if axis == 2 else (lo + hi) / 2
        self.offset.value = float(np.clip(default, lo, hi))

    def _draw_plane(self) -> None:
        """The drawing plane as a grid of thin bars (one mesh): a translucent surface costs software WebGL a
        full-screen blended fill on every frame, which made each click's feedback several times slower
        (benchmarks/); line segments cost it per segment and pass."""
        if self.view is None:
            return
        axis = PLANES[self.orientation.value]
        u, v = [a for a in range(3) if a != axis]
        lo, hi = self.view.low, self.view.high
        lines = []
        for t in np.linspace(0.0, 1.0, PLANE_LINES):
            for along, across in ((u, v), (v, u)):
                a, b = np.empty(3), np.empty(3)
                a[axis] = b[axis] = self.offset.value
                a[along] = b[along] = lo[along] + t * (hi[along] - lo[along])
                a[across], b[across] = lo[across], hi[across]
                lines.append((a, b))
        add_segments(self.server.scene, "/plane", np.array(lines, np.float32), (80, 140, 255), self.view.scale * 1e-3,
                     visible=self.show_plane.value)

    # --- clicks -----------------------------------------------------------------------------------------------

    def handle_ray(self, client: viser.ClientHandle | None, origin: np.ndarray, direction: np.ndarray) -> None:
        """A click ray from the browser (or a test): find where it lands and tell the listeners."""
        point = self.land(origin, direction)
        if point is None:
            return
        for listener in self.click_listeners:
            listener(client, point, origin, direction)

    def land(self, origin: np.ndarray, direction: np.ndarray) -> np.ndarray | None:
        if self.view is None:
            return None
        direction = direction / max(np.linalg.norm(direction), 1e-12)
        mode = self.lands_on.value
        hits = []
        if mode in ("plane", "nearest"):
            hits.append(ray_plane(origin, direction, *self.plane()))
        if mode in ("surfaces", "nearest"):
            hits.append(self.view.surfaces.nearest(origin, direction))
        hits = [h for h in hits if h is not None]
        if not hits:
            return None
        return min(hits, key=lambda h: float(np.linalg.norm(h - origin)))


def add_segments(scene: viser.SceneApi, name: str, segments: np.ndarray, color: tuple[int, int, int], width: float,
                 visible: bool = True) -> viser.MeshHandle | None:
    """Line segments [S, 2, 3] drawn as one thin mesh (see `segment_prisms`); None, and nothing sent, when empty."""
    vertices, faces = segment_prisms(segments, width)
    if not len(faces):
        return None
    return scene.add_mesh_simple(name, vertices, faces, color=color, material="toon3", flat_shading=True,
                                 cast_shadow=False, receive_shadow=False, visible=visible)


def _mesh_color(mesh: trimesh.Trimesh) -> tuple[int, int, int]:
    """The mesh's mean colour, lightened: toon shading darkens, and clouds must stand out against geometry."""
    colors = getattr(mesh.visual, "face_colors", None)
    mean = np.asarray(colors)[:, :3].mean(axis=0) if colors is not None and len(colors) else np.full(3, 200.0)
    return tuple(int(c) for c in 0.4 * mean + 0.6 * 235.0)
