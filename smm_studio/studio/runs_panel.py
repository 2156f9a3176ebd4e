"""Runs panel: choose divergence (with its reward shape r(l)), preset, seed and budget; start, stop, resume; the
list of every run in the run store with its state, progress and ETA, and a download of a done run's policy."""

from __future__ import annotations

import subprocess
from typing import Callable, Collection

import numpy as np
import torch
import viser

from smm_studio.api import FMax
from smm_studio.common import UserError
from smm_studio.envs import describe_task, renders_frames
from smm_studio.fmax.config import DEFAULT_MINUTES, parse_settings
from smm_studio.fmax.divergences import DIVERGENCES, bound_logits, get_divergence
from smm_studio.fmax.presets import DIVERGENCE_SETTINGS, PRESETS
from smm_studio.launch import create_training_run, start_training, stop_training
from smm_studio.runs import Run, RunSummary
from smm_studio.studio.context import StudioContext
from smm_studio.studio.controls import assign

LOGITS = np.linspace(-4.0, 4.0, 161)
RESUMABLE = ("stopped", "interrupted", "failed")
EXPORTABLE = ("finished", "stopped")  # a run whose trainer has written its last checkpoint
OWN_CONTROLS = {"divergence", "seed", "minutes", "env_steps"}  # TrainConfig fields the panel has widgets for


def reward_curve(divergence: str) -> np.ndarray:
    """r(l) on LOGITS as a run trains on it (the logit bounded where the divergence's preset bounds it), clipped so
    the steep ones still show the others' shape."""
    settings = DIVERGENCE_SETTINGS.get(divergence, {})
    logits = bound_logits(torch.as_tensor(LOGITS), settings.get("reward_logit_min"), settings.get("reward_logit_max"))
    with torch.no_grad():
        r = get_divergence(divergence).reward(logits).numpy()
    return np.clip(r, -10.0, 10.0)


def format_eta(seconds: float | None) -> str:
    if seconds is None:
        return "–"
    seconds = int(seconds)
    return f"{seconds // 60}:{seconds % 60:02d}"


class RunRow:
    """One run in the list: state line, progress bar, overlay toggle, stop and resume."""

    def __init__(self, panel: "RunsPanel", summary: RunSummary):
        gui = panel.ctx.server.gui
        self.run_id = summary.run_id
        self.seen: tuple[RunSummary, str] | None = None
        with panel.list_folder:
            self.folder = gui.add_folder(summary.run_id, expand_by_default=False)
        with self.folder:
            self.line = gui.add_markdown("")
            self.progress = gui.add_progress_bar(0.0, animated=False)
            self.show = gui.add_checkbox("Show on the scene", False)
            self.stop = gui.add_button("Stop", icon=viser.Icon.PLAYER_STOP)
            self.resume = gui.add_button("Resume", icon=viser.Icon.PLAYER_PLAY)
            self.download = gui.add_button("Download policy (.onnx)", icon=viser.Icon.DOWNLOAD,
                                           hint="the latest policy as an ONNX model (as `smm-studio export`), "
                                                "to run without smm-studio: examples/run_exported_policy.py")

        @self.show.on_update
        def _(_) -> None:
            panel.show_run(self.run_id, self.show.value)

        @self.stop.on_click
        def _(event: viser.GuiEvent) -> None:
            panel.stop(event.client, self.run_id)

        @self.resume.on_click
        def _(event: viser.GuiEvent) -> None:
            panel.resume(event.client, self.run_id)

        @self.download.on_click
        def _(event: viser.GuiEvent) -> None:
            panel.download_policy(event.client, self.run_id)

    def update(self, s: RunSummary) -> None:
        if self.seen is not None and self.seen[0] is s and self.seen[1] == s.state:
            return  # the store hands back the same summary until the run's files change
        self.seen = (s, s.state)  # the object itself, not its id: a freed summary's id can be reused
        steps = f"{s.env_steps:,}" + (f" / {s.total_env_steps:,}" if s.total_env_steps else "")
        metrics = s.last_metrics or {}
        match = f" · precision {metrics['precision']:.2f}, recall {metrics['recall']:.2f}" \
            if "precision" in metrics and "recall" in metrics else ""
        if "mass_tv" in metrics and "mass_tv_floor" in metrics:
            match += f" · mass TV {metrics['mass_tv']:.2f} (floor {metrics['mass_tv_floor']:.2f})"
        task = describe_task(s.env, metrics)
        match += f" · {task}" if task else ""
        if s.best is not None and s.best["env_steps"] != metrics.get("env_steps"):
            match += (f" · best {s.best['precision']:.2f} / {s.best['recall']:.2f} at {s.best['env_steps']:,} steps"
                      f" (`eval --policy best`)")
        # Only changes go out: with hundreds of runs, re-sending every row each second floods every browser.
        assign(self.line, f"**{s.state}** · {s.env} · {s.divergence} · {s.target} · {steps} steps · "
                          f"ETA {format_eta(s.eta_s)}{match}", "content")
        assign(self.progress, round(100.0 * s.progress, 1))
        assign(self.stop, s.state != "running", "disabled")
        assign(self.resume, s.state not in RESUMABLE, "disabled")
        assign(self.download, s.state not in EXPORTABLE, "disabled")


class RunsPanel:
    """The run launcher and the run list. `show_run(run_id, on)` puts a run's overlay on the scene or takes it off;
    `focus_run(run_id)` makes it the monitor's focused run."""

    def __init__(self, ctx: StudioContext, show_run: Callable[[str, bool], None],
                 focus_run: Callable[[str], None]):
        self.ctx = ctx
        self.show_run = show_run
        self.focus_run = focus_run
        self.rows: dict[str, RunRow] = {}
        self.processes: dict[str, subprocess.Popen] = {}
        gui = ctx.server.gui
        self.divergence = gui.add_dropdown("Divergence", tuple(DIVERGENCES), initial_value="rkl")
        self.divergence_label = gui.add_markdown("")
        self.reward_plot = gui.add_uplot(
            data=(LOGITS, reward_curve("rkl")),
            series=({"label": "logit l"}, {"label": "r(l)", "stroke": "#d9480f", "width": 2}),
            scales={"x": {"time": False}}, title="policy reward r(l)", aspect=2.0,
        )
        self.preset = gui.add_dropdown("Preset", PRESETS, initial_value="fast")
        self.seed = gui.add_number("Seed", 0, min=0, step=1)
        self.minutes = gui.add_number("Budget (minutes, 0: none)", 2.0, min=0.0, step=0.5,
                                      hint=f"Both budgets 0: {DEFAULT_MINUTES:g} minutes, as in the CLI")
        self.env_steps = gui.add_number("Budget (env steps, 0: none)", 0, min=0, step=1000)
        self.settings = gui.add_text("Settings", "", multiline=True,
                                     hint="KEY=VALUE per line, any TrainConfig field on top of the preset, as "
                                          "`train --set` (e.g. temperature=0.5); the run's config.json keeps them")
        self.start_button = gui.add_button("Start run", icon=viser.Icon.PLAYER_PLAY, color="green")
        self.list_folder = gui.add_folder("Runs")
        with self.list_folder:
            self.empty = gui.add_markdown("No runs yet.")
        self._show_divergence()

        @self.divergence.on_update
        def _(_) -> None:
            self._show_divergence()

        @self.start_button.on_click
        def _(event: viser.GuiEvent) -> None:
            self.start(event.client)

    def _show_divergence(self) -> None:
        d = get_divergence(self.divergence.value)
        support = " Outside the target's support: the support term's reward." if "support_radius" in \
            DIVERGENCE_SETTINGS.get(d.name, {}) else ""
        self.divergence_label.content = d.label + support
        self.reward_plot.data = (LOGITS, reward_curve(d.name))

    # --- actions ----------------------------------------------------------------------------------------------

    def start(self, client: viser.ClientHandle | None) -> Run | None:
        ctx = self.ctx
        target = ctx.target
        if target is None:
            ctx.notify(client, "No target", "load or draw a target first")
            return None
        try:  # the CLI's path: the same preset, horizon (the target's) and default budget
            settings = parse_settings(self.settings.value)
            for key in settings.keys() & OWN_CONTROLS:  # the panel would show one value and train another
                raise UserError(f"{key} has its own control above; set it there, not in Settings")
            overrides = {"render_frames": renders_frames(target.env)} | settings
            run = create_training_run(ctx.store, target, divergence=self.divergence.value, preset=self.preset.value,
                                      seed=int(self.seed.value), minutes=float(self.minutes.value) or None,
                                      env_steps=int(self.env_steps.value) or None, overrides=overrides)
        except UserError as exc:
            ctx.notify(client, "Run not started", str(exc))
            return None
        self.processes[run.run_id] = start_training(run)
        ctx.notify(client, "Run started", run.run_id, error=False)
        self.show_run(run.run_id, True)
        self.focus_run(run.run_id)
        self.sync(ctx.store.summaries(), shown={run.run_id})
        return run

    def stop(self, client: viser.ClientHandle | None, run_id: str) -> None:
        if not stop_training(self.ctx.store.run(run_id)):
            self.ctx.notify(client, "Not running", f"{run_id} has no live trainer process")

    def resume(self, client: viser.ClientHandle | None, run_id: str) -> None:
        run = self.ctx.store.run(run_id)
        state = run.status().get("state")
        if state not in RESUMABLE:
            self.ctx.notify(client, "Cannot resume", f"{run_id} is {state}; only {', '.join(RESUMABLE)} runs resume")
            return
        self.processes[run_id] = start_training(run, resume=True)
        self.show_run(run_id, True)

    def download_policy(self, client: viser.ClientHandle | None, run_id: str) -> bytes | None:
        """Export a finished or stopped run's latest policy to ONNX (RUN/export/policy-latest.onnx, as `smm-studio
        export` writes it) and send it to the client; returns the model's bytes (None when refused)."""
        run = self.ctx.store.run(run_id)
        state = run.status().get("state")
        if state not in EXPORTABLE:
            self.ctx.notify(client, "Cannot export", f"{run_id} is {state}; a {' or '.join(EXPORTABLE)} run exports")
            return None
        self.ctx.notify(client, "Exporting", f"{run_id}: evaluating its policy first (seconds to a minute)",
                        error=False)
        try:
            path = FMax.load(run.path).export()
        except UserError as exc:
            self.ctx.notify(client, "Policy not exported", str(exc))
            return None
        data = path.read_bytes()
        if client is not None:
            client.send_file_download(f"{run_id}-policy.onnx", data)
        return data

    def terminate_all(self, timeout: float = 30.0) -> None:
        """Stop every trainer this studio started and wait for each (tests and benchmarks: in normal use runs
        outlive the studio, so `close` leaves them running)."""
        for process in self.processes.values():
            if process.poll() is None:
                process.terminate()
                process.wait(timeout=timeout)

    def close(self) -> None:
        """Reap the trainer processes we started (they keep running: runs outlive the studio)."""
        for process in self.processes.values():
            process.poll()

    # --- list -------------------------------------------------------------------------------------------------

    def mark_shown(self, run_id: str, on: bool) -> None:
        """Tick or untick a run's overlay checkbox (when the monitor shows or hides it)."""
        row = self.rows.get(run_id)
        if row is not None and row.show.value != on:
            row.show.value = on

    def sync(self, summaries: list[RunSummary], shown: Collection[str] = ()) -> None:
        """Add rows for new runs (also ones started elsewhere; ticked when in `shown`) and update every row."""
        with self.ctx.lock:
            for s in summaries:
                row = self.rows.get(s.run_id)
                if row is None:
                    row = self.rows[s.run_id] = RunRow(self, s)
                    row.show.value = s.run_id in shown
                row.update(s)
            assign(self.empty, not self.rows, "visible")
            for process in self.processes.values():
                process.poll()  # reap finished children so they do not linger as zombies
