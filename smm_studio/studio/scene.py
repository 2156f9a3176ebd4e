"""Scene panel: the env's geometry and feature bounds, the drawing plane, and where clicks land."""

from __future__ import annotations

import asyncio
import concurrent.futures
from typing import TYPE_CHECKING, Callable

import numpy as np
import viser

from smm_studio.studio.envview import EnvView
from smm_studio.studio.geometry import box_edges, group_bounds, ray_plane

if TYPE_CHECKING:
    from smm_studio.studio.app import StudioApp

PLANES = {"horizontal (z)": 2, "x = const": 0, "y = const": 1}
LANDS_ON = ("plane", "surfaces", "nearest")
# Rotations taking the box's thin z extent onto each plane normal.
_PLANE_WXYZ = {2: (1.0, 0.0, 0.0, 0.0), 0: (0.7071068, 0.0, 0.7071068, 0.0), 1: (0.7071068, 0.7071068, 0.0, 0.0)}


class ScenePanel:
    def __init__(self, app: "StudioApp"):
        self.app = app
        self.server = app.server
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
                scene.add_mesh_trimesh(f"/env/geometry/{i}", mesh)
            low, high = view.spec.bounds()
            for g in view.groups:
                lo, hi = group_bounds(g, low, high, view.heights.get(g.name, 0.0))
                scene.add_line_segments(f"/env/bounds/{g.label}", box_edges(lo, hi), (120, 120, 120),
                                        thickness=view.scale * 1.5e-3)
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
        if self.view is None:
            return
        axis = PLANES[self.orientation.value]
        centre = (self.view.low + self.view.high) / 2
        centre[axis] = self.offset.value
        size = self.view.high - self.view.low
        # The box's local (x, y) after the rotation in _PLANE_WXYZ: x = const maps local x onto world z.
        local_x, local_y = {2: (0, 1), 0: (2, 1), 1: (0, 2)}[axis]
        self.server.scene.add_box(
            "/plane", color=(80, 140, 255), dimensions=(size[local_x], size[local_y], self.view.scale * 1e-3),
            opacity=0.15, position=tuple(centre), wxyz=_PLANE_WXYZ[axis], visible=self.show_plane.value,
            cast_shadow=False, receive_shadow=False,
        )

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
