"""Target panel: the current target; scripted targets; upload, download, save to and open from the targets folder."""

from __future__ import annotations

from typing import TYPE_CHECKING

import viser

from smm_studio import UserError
from smm_studio.runs import safe_name
from smm_studio.sketch import SketchSpec
from smm_studio.targets import MAX_FILE_BYTES, Target, load_target_file, make_scripted, scripted_targets, \
    target_from_bytes

if TYPE_CHECKING:
    from smm_studio.studio.app import StudioApp

NONE = "(none)"


class TargetsPanel:
    def __init__(self, app: "StudioApp"):
        self.app = app
        gui = app.server.gui
        self.info = gui.add_markdown("No target yet.")
        self.show = gui.add_checkbox("Show target", True)
        with gui.add_folder("Scripted"):
            self.scripted = gui.add_dropdown("Scripted target", (NONE,))
            self.load_scripted = gui.add_button("Load scripted")
        with gui.add_folder("Targets folder"):
            self.saved = gui.add_dropdown("Saved target", (NONE,))
            self.open_saved = gui.add_button("Open (and edit its sketch)")
            self.name = gui.add_text("Save as", "my-target")
            self.save = gui.add_button("Save", icon=viser.Icon.DEVICE_FLOPPY)
        with gui.add_folder("File"):
            self.download = gui.add_button("Download .npz", icon=viser.Icon.DOWNLOAD)
            self.upload = gui.add_upload_button("Upload .npz", icon=viser.Icon.UPLOAD, mime_type=".npz")
        self._wire()

    def _wire(self) -> None:
        app = self.app

        @self.show.on_update
        def _(_) -> None:
            app.draw_target()

        @self.load_scripted.on_click
        def _(event: viser.GuiEvent) -> None:
            if self.scripted.value == NONE:
                return
            try:
                target = make_scripted(self.scripted.value)
            except UserError as exc:
                app.notify(event.client, "Cannot load the scripted target", str(exc))
                return
            app.set_target(target)

        @self.open_saved.on_click
        def _(event: viser.GuiEvent) -> None:
            if self.saved.value == NONE:
                return
            try:
                target = load_target_file(app.targets_dir / f"{safe_name(self.saved.value, 'target name')}.npz")
                spec = SketchSpec.from_json(target.sketch) if target.sketch else None
            except UserError as exc:
                app.notify(event.client, "Cannot open the target", str(exc))
                return
            app.set_target(target, spec)

        @self.save.on_click
        def _(event: viser.GuiEvent) -> None:
            self.save_current(event.client, self.name.value)

        @self.download.on_click
        def _(event: viser.GuiEvent) -> None:
            if app.target is None:
                app.notify(event.client, "Nothing to download", "load, draw or upload a target first")
                return
            if event.client is not None:
                event.client.send_file_download(f"{app.target.name}.npz", app.target.to_bytes())

        @self.upload.on_upload
        def _(event: viser.GuiEvent) -> None:
            file = self.upload.value
            self.upload_bytes(event.client, file.name, file.content)

    def save_current(self, client: viser.ClientHandle | None, name: str) -> None:
        app = self.app
        if app.target is None:
            app.notify(client, "Nothing to save", "load, draw or upload a target first")
            return
        try:
            name = safe_name(name.strip(), "target name")
        except UserError as exc:
            app.notify(client, "Target not saved", str(exc))
            return
        t = app.target
        named = Target(t.samples, t.feature_names, t.env, t.horizon, name=name, sketch=t.sketch)
        named.save(app.targets_dir / f"{name}.npz")
        app.target = named
        app.notify(client, "Target saved", f"{app.targets_dir / (name + '.npz')}", error=False)
        self.refresh()

    def upload_bytes(self, client: viser.ClientHandle | None, filename: str, data: bytes) -> None:
        app = self.app
        stem = filename.rsplit("/", 1)[-1].removesuffix(".npz") or "upload"
        if len(data) > MAX_FILE_BYTES:
            app.notify(client, "Upload refused",
                       f"{filename!r} is {len(data) / 2**20:.1f} MiB; the limit is {MAX_FILE_BYTES // 2**20} MiB")
            return
        try:
            target = target_from_bytes(data, name=stem)
            spec = SketchSpec.from_json(target.sketch) if target.sketch else None
        except UserError as exc:
            app.notify(client, "Upload refused", str(exc))
            return
        app.set_target(target, spec)

    def refresh(self) -> None:
        """Options for the current env; the description of the current target."""
        app = self.app
        names = [n for n, info in scripted_targets().items() if app.view and info["env"] == app.view.name]
        saved = sorted(p.stem for p in app.targets_dir.glob("*.npz")) if app.targets_dir.is_dir() else []
        for dropdown, options in ((self.scripted, names), (self.saved, saved)):
            current = dropdown.value
            dropdown.options = tuple(options) or (NONE,)
            dropdown.value = current if current in options else dropdown.options[0]
        t = app.target
        if t is None:
            self.info.content = "No target yet."
        else:
            drawn = " · drawn (editable sketch)" if t.sketch else ""
            self.info.content = f"**{t.name}** · {t.env} · {len(t.samples)} samples · horizon {t.horizon}{drawn}"
