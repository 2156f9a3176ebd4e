"""The studio: a viser app to draw a target, launch f-MAX runs and watch them converge on the drawing.

Every panel lives on `server.gui` / `server.scene`, which all clients share, so two browser tabs see the same
state. Training runs in child processes; the studio follows them through the run store only.
"""

from __future__ import annotations

import sys
import threading
import time
from pathlib import Path

import numpy as np
import viser

from smm_studio import UserError
from smm_studio.runs import RunStore
from smm_studio.sketch import SketchSpec
from smm_studio.studio.envview import EnvView, env_availability, env_view
from smm_studio.studio.geometry import to_scene
from smm_studio.studio.monitor import MonitorPanel
from smm_studio.studio.runs_panel import RunsPanel
from smm_studio.studio.scene import ScenePanel
from smm_studio.studio.sketch_panel import SketchPanel
from smm_studio.studio.targets_panel import TargetsPanel
from smm_studio.targets import Target, make_scripted

DEFAULT_ENV = "point-mass"
TARGET_COLOR = (214, 39, 40)
LOOPBACK = ("127.0.0.1", "localhost", "::1")


class StudioApp:
    """The studio's state and panels. Tests build one on a `viser.ViserServer(port=0)` and drive its handles."""

    def __init__(self, server: viser.ViserServer, runs_dir: Path, targets_dir: Path):
        self.server = server
        self.store = RunStore(runs_dir)
        self.targets_dir = Path(targets_dir)
        self.lock = threading.RLock()  # GUI callbacks run on a thread pool; the monitor has its own thread
        self.notifications: list[tuple[str, str]] = []  # (title, body) of every notification, newest last
        self.target: Target | None = None
        self.view: EnvView | None = None
        self._target_root: viser.FrameHandle | None = None
        self.availability = env_availability()
        usable = tuple(n for n, why in self.availability.items() if why is None)

        # Shadows add a depth pass per frame; a drawing tool has no use for them and software WebGL feels it.
        server.scene.configure_default_lights(cast_shadow=False)
        gui = server.gui
        gui.configure_theme(show_share_button=False, control_width="large")
        gui.add_markdown("**smm-studio** · draw a state distribution, train a policy to match it")
        self.env = gui.add_dropdown("Env", usable, initial_value=DEFAULT_ENV)
        missing = {n: why for n, why in self.availability.items() if why is not None}
        if missing:
            gui.add_markdown("Unavailable here: " + "; ".join(f"{n} ({why})" for n, why in missing.items()))
        tabs = gui.add_tab_group()
        with tabs.add_tab("Sketch", viser.Icon.PENCIL):
            self.scene = ScenePanel(self)
            self.sketch = SketchPanel(self)
        with tabs.add_tab("Target", viser.Icon.TARGET):
            self.targets = TargetsPanel(self)
        with tabs.add_tab("Runs", viser.Icon.PLAYER_PLAY):
            self.runs = RunsPanel(self)
        with tabs.add_tab("Monitor", viser.Icon.CHART_LINE):
            self.monitor = MonitorPanel(self)

        @self.env.on_update
        def _(event: viser.GuiEvent) -> None:
            if self.view is not None and self.env.value != self.view.name:
                self.switch_env(event.client, self.env.value)

        @server.on_client_connect
        def _(client: viser.ClientHandle) -> None:
            self.frame_camera(client)

        self.switch_env(None, DEFAULT_ENV)
        self.monitor.start()

    # --- shared actions ---------------------------------------------------------------------------------------

    def notify(self, client: viser.ClientHandle | None, title: str, body: str, error: bool = True) -> None:
        """Tell the user (the clicking client; everyone when the action came from Python)."""
        self.notifications.append((title, body))
        clients = [client] if client is not None else list(self.server.get_clients().values())
        for c in clients:
            c.add_notification(title, body, color="red" if error else "green", auto_close_seconds=8.0)

    def switch_env(self, client: viser.ClientHandle | None, name: str, target: Target | None = None,
                   spec: SketchSpec | None = None) -> bool:
        """Show env `name` with `target` (default: its default scripted target) and a fresh or given sketch."""
        with self.lock:
            try:
                view = env_view(name)
                target = target or make_scripted(view.spec.default_target)
            except (UserError, ImportError, OSError) as exc:
                self.notify(client, f"Cannot open env {name}", f"{exc.__class__.__name__}: {exc}")
                if self.view is not None:
                    self.env.value = self.view.name
                return False
            self.view = view
            if self.env.value != name:
                self.env.value = name
            self.scene.show_env(view)
            self.sketch.reset(view, spec)
            self.set_target(target)
            self.server.scene.set_up_direction("+z")
            for c in self.server.get_clients().values():
                self.frame_camera(c)
            return True

    def frame_camera(self, client: viser.ClientHandle) -> None:
        """Look at the env's drawing space from above and in front, so the drawing plane fills the view."""
        if self.view is None:
            return
        centre = (self.view.low + self.view.high) / 2
        scale = self.view.scale
        look = centre + np.array([0.12 * scale, 0.0, 0.0])  # the control panel covers the right of the view
        with client.atomic():
            client.camera.position = tuple(look + scale * np.array([0.0, -0.45, 0.75]))
            client.camera.look_at = tuple(look)

    def set_target(self, target: Target, spec: SketchSpec | None = None) -> None:
        """Make `target` current (switching env when it is for another); a given sketch goes into the editor."""
        with self.lock:
            if self.view is None or target.env != self.view.name:
                self.switch_env(None, target.env, target, spec)
                return
            self.target = target
            if spec is not None:
                self.sketch.reset(self.view, spec)
            self.targets.refresh()
            self.draw_target()

    def draw_target(self) -> None:
        if self.view is None or self.target is None:
            return
        visible = self.targets.show.value
        with self.server.atomic():
            if self._target_root is not None:
                self._target_root.remove()  # the last target's clouds, possibly of another env's groups
            self._target_root = self.server.scene.add_frame("/target", show_axes=False)
            for g in self.view.groups:
                points = to_scene(self.target.samples, g, self.view.heights.get(g.name, 0.0))
                self.server.scene.add_point_cloud(
                    f"/target/{g.label}", points, np.array(TARGET_COLOR, np.uint8),
                    point_size=self.view.point_size, precision="float32", visible=visible)

    def close(self) -> None:
        self.monitor.close()
        self.scene.close()
        self.runs.close()


def build_app(server: viser.ViserServer, runs_dir: Path | str = Path("runs"),
              targets_dir: Path | str = Path("user_targets")) -> StudioApp:
    """The studio on an existing server (tests pass `viser.ViserServer(host="127.0.0.1", port=0)`)."""
    return StudioApp(server, Path(runs_dir), Path(targets_dir))


def serve(host: str = "127.0.0.1", port: int = 8080, runs_dir: Path = Path("runs"),
          targets_dir: Path = Path("user_targets")) -> None:
    """Run the studio until Ctrl-C. Runs started from it keep training after it stops."""
    if host not in LOOPBACK:
        print(f"warning: serving on {host}: anyone who can reach this machine can start runs and read targets",
              file=sys.stderr)
    server = viser.ViserServer(host=host, port=port)
    app: StudioApp | None = None
    try:
        app = build_app(server, runs_dir, targets_dir)
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass  # Ctrl-C, even while the app is still being built
    finally:
        if app is not None:
            app.close()
        server.stop()
