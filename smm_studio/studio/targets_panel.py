"""Target panel: the current target; scripted targets; upload, download, save to and open from the targets folder."""

from __future__ import annotations

import numpy as np
import viser

from smm_studio.common import UserError
from smm_studio.envs import get_spec
from smm_studio.runs import safe_name
from smm_studio.sketch import SketchSpec
from smm_studio.studio.context import StudioContext
from smm_studio.studio.controls import NONE, set_options
from smm_studio.studio.geometry import to_scene
from smm_studio.targets import MAX_FILE_BYTES, Target, load_target_file, make_scripted, scripted_targets, \
    target_from_bytes

TARGET_COLOR = (214, 39, 40)


class TargetsPanel:
    """The target panel, and the current target's cloud on the scene (`/target/<group>`)."""

    def __init__(self, ctx: StudioContext):
        self.ctx = ctx
        self._root: viser.FrameHandle | None = None
        gui = ctx.server.gui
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
        ctx = self.ctx

        @self.show.on_update
        def _(_) -> None:
            self.draw()

        @self.load_scripted.on_click
        def _(event: viser.GuiEvent) -> None:
            if self.scripted.value == NONE:
                return
            try:
                target = make_scripted(self.scripted.value)
            except UserError as exc:
                ctx.notify(event.client, "Cannot load the scripted target", str(exc))
                return
            ctx.set_target(target, None)

        @self.open_saved.on_click
        def _(event: viser.GuiEvent) -> None:
            if self.saved.value == NONE:
                return
            try:
                target = load_target_file(ctx.targets_dir / f"{safe_name(self.saved.value, 'target name')}.npz")
                spec = SketchSpec.from_json(target.sketch) if target.sketch else None
            except UserError as exc:
                ctx.notify(event.client, "Cannot open the target", str(exc))
                return
            ctx.set_target(target, spec)

        @self.save.on_click
        def _(event: viser.GuiEvent) -> None:
            self.save_current(event.client, self.name.value)

        @self.download.on_click
        def _(event: viser.GuiEvent) -> None:
            if ctx.target is None:
                ctx.notify(event.client, "Nothing to download", "load, draw or upload a target first")
                return
            if event.client is not None:
                event.client.send_file_download(f"{ctx.target.name}.npz", ctx.target.to_bytes())

        @self.upload.on_upload
        def _(event: viser.GuiEvent) -> None:
            file = self.upload.value
            self.upload_bytes(event.client, file.name, file.content)

    def save_current(self, client: viser.ClientHandle | None, name: str) -> None:
        ctx = self.ctx
        if ctx.target is None:
            ctx.notify(client, "Nothing to save", "load, draw or upload a target first")
            return
        try:
            name = safe_name(name.strip(), "target name")
        except UserError as exc:
            ctx.notify(client, "Target not saved", str(exc))
            return
        t = ctx.target
        named = Target(t.samples, t.feature_names, t.env, t.horizon, name=name, sketch=t.sketch,
                       stroke_names=t.stroke_names, stroke_labels=t.stroke_labels)
        named.save(ctx.targets_dir / f"{name}.npz")
        ctx.target = named
        ctx.notify(client, "Target saved", f"{ctx.targets_dir / (name + '.npz')}", error=False)
        self.refresh()

    def upload_bytes(self, client: viser.ClientHandle | None, filename: str, data: bytes) -> None:
        ctx = self.ctx
        stem = filename.rsplit("/", 1)[-1].removesuffix(".npz") or "upload"
        if len(data) > MAX_FILE_BYTES:
            ctx.notify(client, "Upload refused",
                       f"{filename!r} is {len(data) / 2**20:.1f} MiB; the limit is {MAX_FILE_BYTES // 2**20} MiB")
            return
        try:
            target = target_from_bytes(data, name=stem)
            spec = SketchSpec.from_json(target.sketch) if target.sketch else None
        except UserError as exc:
            ctx.notify(client, "Upload refused", str(exc))
            return
        ctx.set_target(target, spec)

    def refresh(self) -> None:
        """Options for the current env; the description of the current target."""
        ctx = self.ctx
        names = [n for n, info in scripted_targets().items() if ctx.view and info["env"] == ctx.view.name]
        saved = sorted(p.stem for p in ctx.targets_dir.glob("*.npz")) if ctx.targets_dir.is_dir() else []
        set_options(self.scripted, names)
        set_options(self.saved, saved)
        t = ctx.target
        if t is None:
            self.info.content = "No target yet."
        else:
            drawn = " · drawn (editable sketch)" if t.sketch else ""
            reach = t.reach()
            warning = (f"\n\n**Out of reach:** {reach.warning(get_spec(t.env).metric_radius)}."
                       if reach.worth_a_warning() else "")
            self.info.content = (f"**{t.name}** · {t.env} · {len(t.samples)} samples · horizon {t.horizon}{drawn}"
                                 f"{warning}")

    def draw(self) -> None:
        """The current target's samples as one red cloud per feature group (replacing the last target's)."""
        ctx = self.ctx
        if ctx.view is None or ctx.target is None:
            return
        scene = ctx.server.scene
        with ctx.server.atomic():
            if self._root is not None:
                self._root.remove()  # the last target's clouds, possibly of another env's groups
            self._root = scene.add_frame("/target", show_axes=False)
            for g in ctx.view.groups:
                points = to_scene(ctx.target.samples, g, ctx.view.heights.get(g.name, 0.0))
                scene.add_point_cloud(f"/target/{g.label}", points, np.array(TARGET_COLOR, np.uint8),
                                      point_size=ctx.view.point_size, precision="float32", visible=self.show.value)
