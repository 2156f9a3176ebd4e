"""Couplings panel: joint targets over several feature groups. A ring (one group around another), an imagined
episode built leg by leg from the drawn strokes (e.g. Pusher Push: tip from A to the object, then both dwell at
C), the paper's sketches (and the guided push) as starting points, and the couplings as editable JSON."""

from __future__ import annotations

import dataclasses
import json
from typing import Callable

import viser

from smm_studio.common import UserError
from smm_studio.sketch import Episode, Leg, Region, Ring, SketchSpec
from smm_studio.sketch.spec import LEG_MODES
from smm_studio.sketch.templates import env_templates
from smm_studio.studio.context import StudioContext
from smm_studio.studio.controls import set_options
from smm_studio.studio.envview import EnvView
from smm_studio.studio.sketch_editor import SketchEditor

STAY = "(stay)"


class CouplingsPanel:
    """Couplings of the sketch in `editor`; every change goes through `edit(change)`, the sketch panel's one
    undoable, redrawing edit."""

    def __init__(self, ctx: StudioContext, editor: SketchEditor, edit: Callable[[Callable[[], None]], None]):
        self.ctx = ctx
        self.editor = editor
        self.edit = edit
        self.view: EnvView | None = None
        gui = ctx.server.gui
        self.folder = gui.add_folder("Couple groups", expand_by_default=False)
        with self.folder:
            self.template_choice = gui.add_dropdown("Template", ("paper's target",), visible=False)
            self.template = gui.add_button("Load template", visible=False)
            with gui.add_folder("Ring"):
                self.ring_group = gui.add_dropdown("Group", ("position",))
                self.ring_anchor = gui.add_dropdown("Around", ("position",))
                self.ring_min = gui.add_number("r min", 0.04, min=0.0, step=0.01)
                self.ring_max = gui.add_number("r max", 0.06, min=0.0, step=0.01)
                self.add_ring = gui.add_button("Add ring")
            with gui.add_folder("Episode"):
                gui.add_markdown("Per group: where an imagined episode starts (a stroke), then legs that move to "
                                 "or dwell at a stroke or another group ('@group').")
                self.episode_folder = gui.add_folder("Per group", expand_by_default=True)
                self.leg_steps = gui.add_number("Leg points", 50, min=1, step=1)
                self.leg_mode = gui.add_dropdown("Leg mode", LEG_MODES, initial_value="move")
                self.add_leg = gui.add_button("Add leg")
                self.clear_episode = gui.add_button("Remove episode")
            self.json = gui.add_text("Couplings (JSON)", "[]", multiline=True)
            self.apply = gui.add_button("Apply JSON")
        self.starts: dict[str, viser.GuiDropdownHandle] = {}
        self.leg_to: dict[str, viser.GuiDropdownHandle] = {}
        self._per_group: list = []
        self._wire()

    def _wire(self) -> None:
        editor, edit, ctx = self.editor, self.edit, self.ctx

        @self.template.on_click
        def _(_) -> None:
            template = env_templates(editor.spec.env).get(self.template_choice.value)
            if template is not None:
                edit(lambda: editor.load(template()))

        @self.add_ring.on_click
        def _(event: viser.GuiEvent) -> None:
            assert self.view is not None
            ring = Ring(self.view.group_name(self.ring_group.value), self.view.group_name(self.ring_anchor.value),
                        float(self.ring_min.value), float(self.ring_max.value))
            if ring.group == ring.anchor:
                ctx.notify(event.client, "Ring needs two groups", "pick a different group to go around")
                return
            edit(lambda: editor.spec.couplings.append(ring))

        @self.add_leg.on_click
        def _(event: viser.GuiEvent) -> None:
            start = {g: d.value for g, d in self.starts.items() if d.value != STAY}
            to = {g: d.value for g, d in self.leg_to.items() if d.value != STAY}
            episode = self.episode()
            if episode is None and len(start) < len(self.starts):
                ctx.notify(event.client, "Episode needs a start", "choose a start stroke for every group first")
                return
            leg = Leg(int(self.leg_steps.value), self.leg_mode.value, to)

            def add() -> None:
                current = self.episode()
                if current is None:
                    editor.spec.couplings.append(Episode(start=start, legs=[leg]))
                else:
                    current.start = start or current.start
                    current.legs.append(leg)
            edit(add)

        @self.clear_episode.on_click
        def _(_) -> None:
            edit(lambda: setattr(editor.spec, "couplings",
                                 [c for c in editor.spec.couplings if not isinstance(c, Episode)]))

        @self.apply.on_click
        def _(event: viser.GuiEvent) -> None:
            try:
                data = json.loads(self.json.value)
                parsed = SketchSpec.from_dict({**editor.spec.to_dict(), "couplings": data}).couplings
            except (json.JSONDecodeError, UserError) as exc:
                ctx.notify(event.client, "Couplings not applied", str(exc))
                return
            edit(lambda: setattr(editor.spec, "couplings", parsed))

    def episode(self) -> Episode | None:
        return next((c for c in self.editor.spec.couplings if isinstance(c, Episode)), None)

    def reset(self, view: EnvView) -> None:
        """Controls for `view`'s feature groups (one start and one leg target per group)."""
        self.view = view
        gui = self.ctx.server.gui
        labels = tuple(g.label for g in view.groups)
        for handle in (self.ring_group, self.ring_anchor):
            handle.options = labels
        self.ring_group.value, self.ring_anchor.value = labels[-1], labels[0]
        templates = tuple(env_templates(view.name))
        self.template.visible = self.template_choice.visible = bool(templates)
        set_options(self.template_choice, templates)
        self.folder.visible = len(view.groups) > 1
        for handle in self._per_group:
            handle.remove()
        self._per_group.clear()
        self.starts.clear()
        self.leg_to.clear()
        with self.episode_folder:
            for g in view.groups:
                self.starts[g.name] = gui.add_dropdown(f"{g.label} starts at", (STAY,))
                self.leg_to[g.name] = gui.add_dropdown(f"{g.label} goes to", (STAY,))
                self._per_group += [self.starts[g.name], self.leg_to[g.name]]

    def sync(self) -> None:
        """Stroke choices and the JSON follow the sketch."""
        spec = self.editor.spec
        for name, start in self.starts.items():
            ids = [s.id for s in spec.strokes
                   if s.group == name and s.id and not (isinstance(s, Region) and s.subtract)]
            others = [f"@{g}" for g in self.starts if g != name]
            set_options(start, (STAY, *ids))
            set_options(self.leg_to[name], (STAY, *ids, *others))
        text = json.dumps([dataclasses.asdict(c) for c in spec.couplings])
        if self.json.value != text:
            self.json.value = text

