"""Small helpers for viser controls that every panel uses."""

from __future__ import annotations

from typing import Any, Sequence

import viser

NONE = "(none)"  # the only option of a dropdown with nothing to choose


def assign(handle: Any, value: Any, attribute: str = "value") -> None:
    """Assign only on change: every assignment is a message to every browser."""
    if getattr(handle, attribute) != value:
        setattr(handle, attribute, value)


def set_options(dropdown: viser.GuiDropdownHandle, options: Sequence[str], fallback: str | None = None) -> None:
    """Give `dropdown` these options (`NONE` when there are none), keeping the chosen one if it is still there;
    otherwise choose `fallback` if it is an option, else the first."""
    options = tuple(options) or (NONE,)
    if tuple(dropdown.options) == options:
        return
    current = dropdown.value
    dropdown.options = options
    dropdown.value = current if current in options else fallback if fallback in options else options[0]
