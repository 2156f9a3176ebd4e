"""The studio: a viser app to draw a target, launch f-MAX runs and watch them converge on the drawing.

Every panel lives on `server.gui` / `server.scene`, which all clients share, so two browser tabs see the same
state. Training runs in child processes; the studio follows them through the run store only.
"""

from __future__ import annotations

import signal
import sys
import threading
from pathlib import Path

import numpy as np
import viser

from smm_studio.common import UserError
from smm_studio.fmax.config import TrainConfig
from smm_studio.runs import RunStore
from smm_studio.sketch import SketchSpec
from smm_studio.studio.context import StudioContext
from smm_studio.studio.envview import EnvView, env_availability, env_view
from smm_studio.studio.monitor import MonitorPanel
from smm_studio.studio.runs_panel import RunsPanel
from smm_studio.studio.scene import ScenePanel
from smm_studio.studio.sketch_panel import SketchPanel
from smm_studio.studio.sweeps_panel import SweepsPanel
from smm_studio.studio.targets_panel import TargetsPanel
from smm_studio.targets import Target, make_scripted

DEFAULT_ENV = TrainConfig.env
LOOPBACK = ("127.0.0.1", "localhost", "::1")


class StudioApp:
    """Builds the panels on one `StudioContext` and connects their events; owns the env switch.

    Tests build one on a `viser.ViserServer(port=0)` and drive its panels' handles."""

    def __init__(self, server: viser.ViserServer, runs_dir: Path, targets_dir: Path):
        self.server = server
        ctx = self.ctx = StudioContext(server, RunStore(runs_dir), Path(targets_dir), set_target=self.set_target)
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
        # The runs list and the monitor talk through these lambdas: each is built before the other exists.
        with tabs.add_tab("Sketch", viser.Icon.PENCIL):
            self.scene = ScenePanel(ctx)
            self.sketch = SketchPanel(ctx, set_plane_height=self.scene.set_plane_height)
        with tabs.add_tab("Target", viser.Icon.TARGET):
            self.targets = TargetsPanel(ctx)
        with tabs.add_tab("Runs", viser.Icon.PLAYER_PLAY):
            self.runs = RunsPanel(ctx, show_run=lambda run_id, on: self.monitor.set_shown(run_id, on),
                                  focus_run=lambda run_id: self.monitor.focus(run_id))
        with tabs.add_tab("Sweeps", viser.Icon.LAYOUT_GRID):
            self.sweeps = SweepsPanel(ctx, show_run=lambda run_id, on: self.monitor.set_shown(run_id, on),
                                      focus_run=lambda run_id: self.monitor.focus(run_id))
        with tabs.add_tab("Monitor", viser.Icon.CHART_LINE):
            self.monitor = MonitorPanel(ctx, on_list=self._on_list, on_shown=self._on_shown)
        self.scene.click_listeners.append(self.sketch.on_scene_point)

        @self.env.on_update
        def _(event: viser.GuiEvent) -> None:
            if ctx.view is not None and self.env.value != ctx.view.name:
                self.switch_env(event.client, self.env.value)

        @server.on_client_connect
        def _(client: viser.ClientHandle) -> None:
            self.frame_camera(client)

        self.switch_env(None, DEFAULT_ENV)
        self.monitor.start()

    def _on_list(self, summaries) -> None:
        self.runs.sync(summaries, self.monitor.shown)
        self.sweeps.refresh()

    def _on_shown(self, run_id: str, on: bool) -> None:
        self.runs.mark_shown(run_id, on)
        self.sweeps.mark_shown(run_id, on)

    # The state tests and benchmarks read.
    @property
    def store(self) -> RunStore:
        return self.ctx.store

    @property
    def target(self) -> Target | None:
        return self.ctx.target

    @property
    def view(self) -> EnvView | None:
        return self.ctx.view

    @property
    def notifications(self) -> list[tuple[str, str]]:
        return self.ctx.notifications

    # --- shared actions ---------------------------------------------------------------------------------------

    def switch_env(self, client: viser.ClientHandle | None, name: str, target: Target | None = None,
                   spec: SketchSpec | None = None) -> bool:
        """Show env `name` with `target` (default: its default scripted target) and a fresh or given sketch."""
        ctx = self.ctx
        with ctx.lock:
            try:
                view = env_view(name)
                target = target or make_scripted(view.spec.default_target)
            except (UserError, ImportError, OSError) as exc:
                ctx.notify(client, f"Cannot open env {name}", f"{exc.__class__.__name__}: {exc}")
                if ctx.view is not None:
                    self.env.value = ctx.view.name
                return False
            ctx.view = view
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
        view = self.ctx.view
        if view is None:
            return
        centre = (view.low + view.high) / 2
        scale = view.scale
        look = centre + np.array([0.12 * scale, 0.0, 0.0])  # the control panel covers the right of the view
        with client.atomic():
            client.camera.position = tuple(look + scale * np.array([0.0, -0.45, 0.75]))
            client.camera.look_at = tuple(look)

    def set_target(self, target: Target, spec: SketchSpec | None = None) -> None:
        """Make `target` current (switching env when it is for another); a given sketch goes into the editor."""
        ctx = self.ctx
        with ctx.lock:
            if ctx.view is None or target.env != ctx.view.name:
                self.switch_env(None, target.env, target, spec)
                return
            ctx.target = target
            if spec is not None:
                self.sketch.reset(ctx.view, spec)
            self.targets.refresh()
            self.targets.draw()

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
    """Run the studio until Ctrl-C (or SIGTERM). Runs started from it keep training after it stops."""
    if host not in LOOPBACK:
        print(f"warning: serving on {host}: anyone who can reach this machine can start runs and read targets",
              file=sys.stderr)
    # A KeyboardInterrupt raised inside viser's or the app's start-up can leave a lock held, and the shutdown
    # then waits on it: the signal only sets a flag, and start-up finishes (seconds) before the studio stops.
    stop = threading.Event()
    in_main_thread = threading.current_thread() is threading.main_thread()
    previous = {}
    if in_main_thread:
        previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    server: viser.ViserServer | None = None
    app: StudioApp | None = None
    try:
        server = viser.ViserServer(host=host, port=port)
        if not stop.is_set():
            app = build_app(server, runs_dir, targets_dir)
        while not stop.wait(0.5):
            pass
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if app is not None:
            app.close()
        if server is not None:
            server.stop()
