"""Sweeps panel: the sweeps in the run store (`smm-studio sweep`), each with its trials best first; tick trials to
overlay them on the scene and compare them in the monitor, as any run."""

from __future__ import annotations

import os
from typing import Callable

import viser

from smm_studio.common import UserError
from smm_studio.studio.context import StudioContext
from smm_studio.studio.controls import NONE, assign, set_options
from smm_studio.sweeps.results import list_sweeps, results_table, sweeps_root, trial_runs

MAX_TRIALS = 50  # checkboxes for the best this-many trials; the table lists them all
COMPARE_BEST = 3


def _fmt(value, digits: int = 2) -> str:
    return f"{value:.{digits}f}" if isinstance(value, (int, float)) and not isinstance(value, bool) else "–"


def trial_run_id(sweep: str, trial: str) -> str:
    """A trial's run id in the store (what the monitor and `RunStore.find` take)."""
    return f"sweeps/{sweep}/{trial}"


class SweepsPanel:
    """`show_run(run_id, on)` and `focus_run(run_id)` as in the runs panel; `refresh()` runs on the 1 Hz tick and
    re-reads the chosen sweep only when one of its trials' files changed."""

    def __init__(self, ctx: StudioContext, show_run: Callable[[str, bool], None], focus_run: Callable[[str], None]):
        self.ctx = ctx
        self.show_run = show_run
        self.focus_run = focus_run
        self.shown: set[str] = set()
        self.checks: dict[str, viser.GuiCheckboxHandle] = {}
        self._order: list[str] = []
        self._stamp: tuple | None = None
        gui = ctx.server.gui
        self.sweep = gui.add_dropdown("Sweep", (NONE,))
        self.summary = gui.add_markdown("No sweeps yet: `smm-studio sweep ...` puts them in the run store.")
        self.compare = gui.add_button(f"Compare the best {COMPARE_BEST}", icon=viser.Icon.CHART_LINE, disabled=True)
        self.table = gui.add_markdown("")
        self.trials_folder = gui.add_folder("Trials (tick to overlay and compare)")

        @self.sweep.on_update
        def _(_) -> None:
            self._stamp = None
            self.refresh()

        @self.compare.on_click
        def _(_) -> None:
            for run_id in self._order[:COMPARE_BEST]:
                self.checks[run_id].value = True  # its callback shows the trial
            if self._order:
                self.focus_run(self._order[0])

    def _chosen(self):
        name = self.sweep.value
        return None if name == NONE else sweeps_root(self.ctx.store.root) / name

    def _files_stamp(self, path) -> tuple:
        stamps = []
        for run in trial_runs(path):
            for name in ("status.json", "metrics.jsonl"):
                try:
                    st = os.stat(run.path / name)
                    stamps.append((run.run_id, name, st.st_mtime_ns, st.st_size))
                except OSError:
                    pass
        return tuple(stamps)

    def refresh(self) -> None:
        with self.ctx.lock:
            names = [p.name for p in list_sweeps(self.ctx.store.root)]
            set_options(self.sweep, names, fallback=names[-1] if names else None)
            path = self._chosen()
            if path is None:
                return
            stamp = (path.name, self._files_stamp(path))
            if stamp == self._stamp:
                return
            self._stamp = stamp
            try:
                spec, rows = results_table(path)
            except UserError as exc:
                assign(self.summary, f"Cannot read sweep {path.name}: {exc}", "content")
                return
            states = {}
            for row in rows:
                states[row["state"]] = states.get(row["state"], 0) + 1
            assign(self.summary, f"**{path.name}** · {spec.env} · {len(rows)} of {spec.trial_count()} trials · "
                                 + ", ".join(f"{n} {s}" for s, n in sorted(states.items()))
                                 + f" · best first by {spec.metric} at the final evaluation", "content")
            params = list(spec.params)
            head = "| # | trial | " + " | ".join(params) + " | state | node | env steps | final P / R | best |"
            lines = [head, "|" + "---|" * (7 + len(params))]
            for i, row in enumerate(rows, 1):
                cells = [str(row.get(k)) for k in params]
                lines.append(f"| {i} | {row['trial']} | " + " | ".join(cells) + f" | {row['state']} | {row['node']} | "
                             f"{row['env_steps']:,} | {_fmt(row['final_precision'])} / {_fmt(row['final_recall'])} | "
                             f"{_fmt(row['best_score'])} |")
            assign(self.table, "\n".join(lines), "content")
            self._sync_checks(path.name, rows[:MAX_TRIALS])

    def _sync_checks(self, sweep: str, rows: list[dict]) -> None:
        order = [trial_run_id(sweep, r["trial"]) for r in rows]
        labels = [f"#{i} {r['trial']} ({_fmt(r['final_score'])})" for i, r in enumerate(rows, 1)]
        if order == self._order:  # same ranking: new scores go into the labels
            for run_id, label in zip(order, labels):
                assign(self.checks[run_id], label, "label")
            return
        for check in self.checks.values():  # rebuilt in the new order (best first)
            check.remove()
        self.checks = {}
        with self.trials_folder:
            for run_id, label in zip(order, labels):
                check = self.checks[run_id] = self.ctx.server.gui.add_checkbox(label, run_id in self.shown)
                self._bind(check, run_id)
        self._order = order
        assign(self.compare, not order, "disabled")

    def _bind(self, check: viser.GuiCheckboxHandle, run_id: str) -> None:
        @check.on_update
        def _(_) -> None:
            if check.value != (run_id in self.shown):
                self.show_run(run_id, check.value)
                if check.value:
                    self.focus_run(run_id)

    def mark_shown(self, run_id: str, on: bool) -> None:
        """Follow the monitor: tick or untick a trial when its overlay goes on or off."""
        if on:
            self.shown.add(run_id)
        else:
            self.shown.discard(run_id)
        check = self.checks.get(run_id)
        if check is not None and check.value != on:
            check.value = on
