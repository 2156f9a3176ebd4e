"""Live monitor: follows the run store from a background thread. Each shown run's state-marginal cloud (own colour)
and last rollouts on the scene; the focused run's curves, rendered frame and, on a drawn target, each stroke's
share of its states; a table comparing the shown runs."""

from __future__ import annotations

import threading
import zlib
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import viser

from smm_studio.common import UserError
from smm_studio.envs import tasks
from smm_studio.metrics import TargetIndex
from smm_studio.runs import Run, RunSummary
from smm_studio.studio.context import StudioContext
from smm_studio.studio.controls import NONE, set_options
from smm_studio.studio.envview import EnvView, env_view
from smm_studio.studio.geometry import to_scene
from smm_studio.studio.scene import add_segments

POLL_S = 0.1  # snapshot checks are one stat() per shown run: cheap enough for 10 Hz overlays
LIST_EVERY = 10  # the run list (each run's last metrics row) and the focused run's curves at 1 Hz
MAX_ROLLOUTS = 8
# Distinct from the target (red) and the sketch preview (orange), and dark enough for light geometry.
PALETTE = ((31, 119, 180), (44, 160, 44), (148, 103, 189), (23, 190, 207), (227, 119, 194), (140, 86, 75),
           (0, 90, 90), (40, 40, 160))
PLOTS = {
    "match": (("precision", "#1c7ed6"), ("recall", "#37b24d")),
    "distance": (("chamfer", "#f59f00"), ("kl_policy_target", "#ae3ec9"), ("kl_target_policy", "#e8590c")),
    "mass": (("mass_tv", "#5f3dc4"), ("mass_tv_floor", "#868e96")),
    "training": (("disc_loss", "#495057"), ("mean_reward", "#d6336c")),
}
# Each env's task measures (its spec's task): a plot each, shown for a focused run that has them.
TASK_COLORS = ("#0b7285", "#66a80f", "#c92a2a", "#e67700", "#862e9c")
TASK_PLOTS = {task.title: tuple(zip(task.modes, TASK_COLORS)) for task in tasks().values()}
TABLE = ("precision", "recall", "mass_tv", "mass_tv_floor", "chamfer", "kl_policy_target", "kl_target_policy",
         "mean_reward", *(task.headline for task in tasks().values()))


def _number(value) -> float:
    return float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else np.nan


def run_color(run_id: str) -> tuple[int, int, int]:
    """Stable across restarts: the colour follows the run id."""
    return PALETTE[zlib.crc32(run_id.encode()) % len(PALETTE)]


@dataclass
class _Overlay:
    view: EnvView
    stamp: int = -1  # mtime_ns of the snapshot on the scene
    root: viser.FrameHandle | None = None
    clouds: dict[str, viser.PointCloudHandle] = field(default_factory=dict)
    rollouts: viser.MeshHandle | None = None


class MonitorPanel:
    """Follows the run store. `on_list(summaries)` hears each read of the run list; `on_shown(run_id, on)` hears a
    run's overlay go on or off (the run list ticks its checkbox)."""

    def __init__(self, ctx: StudioContext, on_list: Callable[[list[RunSummary]], None],
                 on_shown: Callable[[str, bool], None]):
        self.ctx = ctx
        self.server = ctx.server
        self.on_list = on_list
        self.on_shown = on_shown
        self.shown: set[str] = set()
        self.overlays: dict[str, _Overlay] = {}
        self.overlay_updates = 0  # point-cloud updates sent (benchmarks and tests read it)
        self.summaries: list[RunSummary] = []
        self._metrics_seen: tuple[str, int] = ("", -1)
        self._frame_seen: tuple[str, int] = ("", -1)
        self._shares_seen: tuple[str, int] = ("", -1)
        # run id -> its target's index and stroke weights; None: a target without stroke labels
        self._stroke_indexes: dict[str, tuple[TargetIndex, np.ndarray] | None] = {}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        gui = self.server.gui
        self.focus_run = gui.add_dropdown("Run", (NONE,))
        self.show_rollouts = gui.add_checkbox("Show last rollouts", True)
        self.plots = {
            name: gui.add_uplot(
                # uPlot fixes its x scale on an empty first data set; one blank point keeps it live.
                data=(np.zeros(1),) + tuple(np.full(1, np.nan) for _ in series),
                series=({"label": "env steps"},) + tuple({"label": k, "stroke": c, "width": 2} for k, c in series),
                scales={"x": {"time": False}}, title=name, aspect=2.0,
            )
            for name, series in (PLOTS | TASK_PLOTS).items()
        }
        for name in TASK_PLOTS:
            self.plots[name].visible = False
        self.frame = gui.add_image(np.zeros((8, 8, 3), np.uint8), label="rendered frame", visible=False)
        self.shares = gui.add_markdown("", visible=False)
        gui.add_markdown("**Shown runs** (tick *Show on the scene* in the run list):")
        self.table = gui.add_markdown("none")

        @self.focus_run.on_update
        def _(_) -> None:
            self._metrics_seen = self._frame_seen = self._shares_seen = ("", -1)

        @self.show_rollouts.on_update
        def _(_) -> None:
            for overlay in self.overlays.values():
                overlay.stamp = -1  # redraw with or without rollouts

    # --- control ----------------------------------------------------------------------------------------------

    def start(self) -> None:
        self._thread = threading.Thread(target=self._loop, name="studio-monitor", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)

    def set_shown(self, run_id: str, on: bool) -> None:
        with self.ctx.lock:
            if on:
                self.shown.add(run_id)
            else:
                self.shown.discard(run_id)
                overlay = self.overlays.pop(run_id, None)
                if overlay is not None and overlay.root is not None:
                    overlay.root.remove()  # cascades to its clouds and rollouts
            self.on_shown(run_id, on)

    def focus(self, run_id: str) -> None:
        options = tuple(self.focus_run.options)
        if run_id not in options:
            self.focus_run.options = tuple(o for o in options if o != NONE) + (run_id,)
        self.focus_run.value = run_id

    # --- polling ----------------------------------------------------------------------------------------------

    def _loop(self) -> None:
        tick = 0
        while not self._stop.is_set():
            try:
                self.poll(full=tick % LIST_EVERY == 0)
            except Exception as exc:  # keep following runs whatever one snapshot does; say so in the log
                print(f"studio monitor: {exc.__class__.__name__}: {exc}")
            tick += 1
            self._stop.wait(POLL_S)

    def poll(self, full: bool = True) -> None:
        """One pass: overlays of shown runs; with `full`, also the run list, curves, frame and table."""
        if full:
            self.summaries = self.ctx.store.summaries()
            self.on_list(self.summaries)
            ids = [s.run_id for s in self.summaries]
            listed = set(ids)
            ids += sorted(r for r in self.shown if r not in listed)  # shown runs the list does not hold (sweep trials)
            set_options(self.focus_run, ids, fallback=ids[-1] if ids else None)
            self._update_curves()
            self._update_shares()
            self._update_table()
        for run_id in sorted(self.shown):
            self._update_overlay(run_id)
        self._update_frame()

    def _update_overlay(self, run_id: str) -> None:
        run = self.ctx.store.find(run_id)
        try:
            stamp = (run.marginals_dir / "latest.npz").stat().st_mtime_ns
        except OSError:
            return
        overlay = self.overlays.get(run_id)
        if overlay is None:
            try:
                overlay = self.overlays[run_id] = _Overlay(env_view(run.config()["env"]))
            except (UserError, ImportError, KeyError) as exc:
                print(f"studio monitor: cannot show {run_id}: {exc}")
                self.shown.discard(run_id)
                return
        on_scene = self.ctx.view is not None and overlay.view.name == self.ctx.view.name
        if overlay.root is not None and overlay.root.visible != on_scene:
            overlay.root.visible = on_scene  # a run of another env waits until its env is on the scene
        if overlay.stamp == stamp:
            return  # unchanged snapshot: send nothing
        snapshot = run.latest_marginal()
        if snapshot is None or snapshot["features"].shape[1:] != (overlay.view.spec.feature_dim,):
            return
        overlay.stamp = stamp
        view, color = overlay.view, np.array(run_color(run_id), np.uint8)
        scene = self.server.scene
        with self.server.atomic():
            if overlay.root is None:
                overlay.root = scene.add_frame(f"/runs/{run_id}", show_axes=False)
            for g in view.groups:
                points = to_scene(snapshot["features"], g, view.heights.get(g.name, 0.0))
                cloud = overlay.clouds.get(g.label)
                if cloud is not None and len(cloud.points) == len(points):
                    cloud.points = points
                else:
                    overlay.clouds[g.label] = scene.add_point_cloud(
                        f"/runs/{run_id}/marginal/{g.label}", points, color, point_size=view.point_size,
                        precision="float32")
            rollouts = snapshot["rollouts"][:MAX_ROLLOUTS]
            segments = [
                np.stack([line[:-1], line[1:]], axis=1)
                for episode in rollouts if len(episode) > 1
                for line in [to_scene(episode, view.groups[0], view.heights.get(view.groups[0].name, 0.0))]
            ]
            if overlay.rollouts is not None:
                overlay.rollouts.remove()
                overlay.rollouts = None
            if segments and self.show_rollouts.value:
                # One mesh, not line segments: software WebGL pays per line segment on every frame.
                overlay.rollouts = add_segments(scene, f"/runs/{run_id}/rollouts", np.concatenate(segments),
                                                tuple(int(c) for c in color), view.point_size * 0.5)
        self.overlay_updates += 1

    def _focused(self) -> Run | None:
        value = self.focus_run.value
        return None if value == NONE else self.ctx.store.find(value)

    def _update_curves(self) -> None:
        run = self._focused()
        if run is None:
            return
        rows = run.metrics()
        if self._metrics_seen == (run.run_id, len(rows)):
            return
        self._metrics_seen = (run.run_id, len(rows))
        for name, series in TASK_PLOTS.items():
            self.plots[name].visible = any(series[0][0] in r for r in rows)
        for name, series in (PLOTS | TASK_PLOTS).items():
            # uPlot's shared y scale breaks on NaN or inf: plot only rows where every series has a finite value.
            keys = ["env_steps"] + [k for k, _ in series]
            table = np.array([[_number(r.get(k)) for k in keys] for r in rows]).reshape(-1, len(keys))
            table = table[np.isfinite(table).all(axis=1)]
            if len(table):
                self.plots[name].data = tuple(table.T.copy())

    def _update_shares(self) -> None:
        """Each stroke's share of the focused run's latest snapshot against the drawing's, where its target was
        drawn as strokes (the measure `eval` reports: smm_studio.metrics)."""
        run = self._focused()
        try:
            stamp = (run.marginals_dir / "latest.npz").stat().st_mtime_ns if run is not None else -1
        except OSError:
            stamp = -1
        if run is None or stamp < 0:
            self.shares.visible = False
            return
        if self._shares_seen == (run.run_id, stamp):
            return
        if run.run_id not in self._stroke_indexes:
            try:
                target = run.target()
            except UserError:
                target = None
            self._stroke_indexes[run.run_id] = None if target is None or target.stroke_labels is None else (
                TargetIndex(target.samples, 1, target.stroke_labels, target.stroke_names), target.stroke_weights())
        cached, snapshot = self._stroke_indexes[run.run_id], run.latest_marginal()
        if cached is None or snapshot is None or snapshot["features"].shape[1:] != cached[0].target.shape[1:]:
            self.shares.visible = False
            return
        self._shares_seen = (run.run_id, stamp)
        index, weights = cached
        shares = index.stroke_shares(snapshot["features"], float(run.config()["metric_radius"]))
        lines = [f"**Stroke shares** at {snapshot['env_steps']:,} env steps (of the states on the drawing)",
                 "", "| stroke | policy | drawing |", "|---|---|---|"]
        lines += [f"| {name} | {shares[name]:.2f} | {w:.2f} |" for name, w in zip(index.stroke_names, weights)]
        self.shares.content = "\n".join(lines)
        self.shares.visible = True

    def _update_frame(self) -> None:
        run = self._focused()
        if run is None:
            self.frame.visible = False
            return
        path = run.frame_path()
        try:
            stamp = path.stat().st_mtime_ns
        except OSError:
            self.frame.visible = False
            return
        if self._frame_seen == (run.run_id, stamp):
            return
        from PIL import Image  # only MuJoCo runs write frames

        try:
            with Image.open(path) as image:
                self.frame.image = np.asarray(image.convert("RGB"))
        except OSError:
            return  # caught mid-write; the next poll gets it
        self._frame_seen = (run.run_id, stamp)
        self.frame.visible = True

    def _update_table(self) -> None:
        listed = {s.run_id: s for s in self.summaries}
        shown = []
        for run_id in sorted(self.shown, key=lambda r: (r not in listed, r)):
            try:
                summary = listed.get(run_id) or self.ctx.store.summary(run_id)
            except (UserError, TypeError, ValueError):
                summary = None
            if summary is not None:
                shown.append(summary)
        if not shown:
            self.table.content = "none"
            return
        head = "| run | state | env steps | " + " | ".join(TABLE) + " |"
        lines = [head, "|" + "---|" * (3 + len(TABLE))]
        for s in shown:
            m = s.last_metrics or {}
            cells = [f"{m[k]:.3g}" if isinstance(m.get(k), (int, float)) else "–" for k in TABLE]
            lines.append(f"| {s.run_id} | {s.state} | {s.env_steps:,} | " + " | ".join(cells) + " |")
        self.table.content = "\n".join(lines)
