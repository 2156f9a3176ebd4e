"""Feature groups: the matched feature columns split into parts that live in the 3-D scene (a fact of each env's
features: the support term tests them, the sketch draws in them, the studio places them).

A feature name `<group>_<axis>` (or `<group>.<axis>`) with axis x, y or z belongs to that group; a bare `x`, `y`
or `z` belongs to the unnamed group "". So point-mass (x, y) is one planar group, and Pusher Push
(tip_x, tip_y, tip_z, object_x, object_y) is a 3-D "tip" group and a planar "object" group. Any other name is a
group of its own drawn along x.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

AXES = "xyz"
_AXIS_RE = re.compile(r"^(?:(.*?)[._])?([xyz])$")


@dataclass(frozen=True)
class FeatureGroup:
    name: str
    axes: str  # e.g. "xy" or "xyz": the scene axes this group's columns fill, in column order
    columns: tuple[int, ...]  # the group's columns in the feature vector, one per axis

    @property
    def dim(self) -> int:
        return len(self.axes)

    @property
    def axis_index(self) -> list[int]:
        """Scene-axis index (0, 1, 2) of each of the group's columns."""
        return [AXES.index(a) for a in self.axes]

    @property
    def label(self) -> str:
        return self.name or "position"


def feature_groups(feature_names: tuple[str, ...] | list[str]) -> list[FeatureGroup]:
    """Groups in order of first appearance."""
    order: list[str] = []
    parts: dict[str, list[tuple[str, int]]] = {}
    for column, name in enumerate(feature_names):
        match = _AXIS_RE.match(name)
        group, axis = (match.group(1) or "", match.group(2)) if match else (name, "x")
        if group in parts and axis in {a for a, _ in parts[group]}:
            group, axis = name, "x"  # a repeated axis cannot share the group; keep it apart
        if group not in parts:
            order.append(group)
            parts[group] = []
        parts[group].append((axis, column))
    return [
        FeatureGroup(g, "".join(a for a, _ in parts[g]), tuple(c for _, c in parts[g]))
        for g in order
    ]
