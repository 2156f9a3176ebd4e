"""What the studio's panels share, so none of them needs the app that builds them.

`StudioContext` holds the server, the run store, the targets folder, the lock, the notifications and the env and
target on the scene. Cross-panel events travel as plain callbacks: the app passes each panel the few it needs, and a
test builds a panel on a context of its own with lambdas in their place.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import viser

from smm_studio.runs import RunStore
from smm_studio.sketch import SketchSpec
from smm_studio.studio.envview import EnvView
from smm_studio.targets import Target


def _no_target_handler(target: Target, spec: SketchSpec | None) -> None:
    raise RuntimeError("this StudioContext has no set_target handler")


@dataclass
class StudioContext:
    """The studio's shared state. `set_target(target, spec)` makes a target current (the app may switch env for
    it); panels call it rather than assigning `target`, so the scene, the sketch and the target panel follow."""

    server: viser.ViserServer
    store: RunStore
    targets_dir: Path
    lock: threading.RLock = field(default_factory=threading.RLock)  # GUI callbacks run on a thread pool
    notifications: list[tuple[str, str]] = field(default_factory=list)  # (title, body), newest last
    view: EnvView | None = None  # the env on the scene
    target: Target | None = None  # the current target
    set_target: Callable[[Target, SketchSpec | None], None] = _no_target_handler

    def notify(self, client: viser.ClientHandle | None, title: str, body: str, error: bool = True) -> None:
        """Tell the user (the clicking client; everyone when the action came from Python)."""
        self.notifications.append((title, body))
        clients = [client] if client is not None else list(self.server.get_clients().values())
        for c in clients:
            c.add_notification(title, body, color="red" if error else "green", auto_close_seconds=8.0)
