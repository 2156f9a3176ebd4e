"""What the studio needs to know about an env to draw it: spec, feature groups, heights, meshes, scene scale."""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import trimesh

from smm_studio.envs import ENV_NAMES, get_spec, make_vector_env, vector_env_class
from smm_studio.envs.base import EnvSpec
from smm_studio.envs.groups import FeatureGroup, feature_groups
from smm_studio.studio.geometry import SurfaceHits, group_bounds


@dataclass
class EnvView:
    spec: EnvSpec
    groups: list[FeatureGroup]
    heights: dict[str, float]  # scene z of each planar group
    meshes: list[trimesh.Trimesh]
    surfaces: SurfaceHits
    low: np.ndarray  # scene box holding every group's bounds and the geometry
    high: np.ndarray

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def scale(self) -> float:
        return float(np.max(self.high - self.low))

    @property
    def point_size(self) -> float:
        return self.scale / 250.0

    def group(self, name: str) -> FeatureGroup:
        return next(g for g in self.groups if g.name == name)

    def group_name(self, label: str) -> str:
        """The name of the group a dropdown shows as `label` (the first group's for an unknown label)."""
        return next((g.name for g in self.groups if g.label == label), self.groups[0].name)


def env_availability() -> dict[str, str | None]:
    """Env name -> None when it can be used here, else why not (a missing MuJoCo install, say)."""
    out: dict[str, str | None] = {}
    for name in ENV_NAMES:
        try:
            get_spec(name)
            out[name] = None
        except (ImportError, OSError) as exc:  # no MuJoCo, or its native libraries fail to load
            out[name] = f"{exc.__class__.__name__}: {exc}"
    return out


@functools.lru_cache(maxsize=None)
def env_view(name: str) -> EnvView:
    """Build once per env (MuJoCo model load and mesh export take a second)."""
    spec = get_spec(name)
    groups = feature_groups(spec.feature_names)
    # MuJoCo envs say where their planar groups sit (the object on the table); others draw them at z = 0.
    heights = {g.label: float(g.z) for g in getattr(vector_env_class(name), "point_groups", ()) if len(g.columns) == 2}
    heights = {g.name: heights.get(g.name, 0.0) for g in groups if "z" not in g.axes}
    env = make_vector_env(name, 1)
    try:
        meshes = [m for m in env.geometry() if isinstance(m, trimesh.Trimesh)]
    finally:
        env.close()
    low, high = spec.bounds()
    boxes = [group_bounds(g, low, high, heights.get(g.name, 0.0)) for g in groups]
    boxes += [(m.bounds[0], m.bounds[1]) for m in meshes]
    lo = np.min([b[0] for b in boxes], axis=0)
    hi = np.max([b[1] for b in boxes], axis=0)
    return EnvView(spec, groups, heights, meshes, SurfaceHits(meshes), lo, hi)
