"""Shared machinery of the MuJoCo envs: one MjModel, `num_envs` MjData stepped in a Python loop, scene export.

Stepping each MjData with `mj_step(model, data, nstep)` is one C call per env and step; the per-env Python work
around it is a few array copies (see benchmarks/mujoco_env_steps.py for what this costs against raw mj_step).
MuJoCo's bindings release the GIL inside mj_step, so with `threads` > 1 the MjData are split into that many
contiguous groups, each stepped on its own thread: a run that has the machine to itself uses every core while it
collects. Each MjData is only ever touched by one thread, so results do not depend on the thread count.
"""

from __future__ import annotations

import abc
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

# MUJOCO_GL is read once, when mujoco is first imported: default to EGL so headless rendering works on servers.
os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from smm_studio.envs.base import VectorEnv  # noqa: E402


@dataclass(frozen=True)
class CameraView:
    """A free camera looking at `lookat` (the default view of an env's rendered frames)."""

    lookat: tuple[float, float, float]
    distance: float
    azimuth: float
    elevation: float

    def apply(self, camera: mujoco.MjvCamera) -> None:
        camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        camera.lookat[:] = self.lookat
        camera.distance = self.distance
        camera.azimuth = self.azimuth
        camera.elevation = self.elevation


@dataclass(frozen=True)
class PointGroup:
    """How to place one group of feature columns in the 3-D scene (for target markers)."""

    label: str
    columns: tuple[int, ...]  # 3 feature columns (x, y, z) or 2 (x, y) with the fixed height `z`
    z: float = 0.0
    rgba: tuple[float, float, float, float] = (1.0, 0.2, 0.2, 0.8)
    radius: float = 0.01  # marker sphere radius in rendered frames


class MujocoVectorEnv(VectorEnv):
    """Base of the MuJoCo vector envs. Subclasses load the model and define reset, action, observation, features."""

    camera: CameraView
    point_groups: tuple[PointGroup, ...]

    def __init__(self, num_envs: int, horizon: int, threads: int = 1):
        super().__init__(num_envs, horizon, threads)
        self.model = self._load_model()
        self.datas = [mujoco.MjData(self.model) for _ in range(num_envs)]
        self.rng = np.random.default_rng()
        bounds = np.linspace(0, num_envs, self.threads + 1).round().astype(int)
        self._groups = [range(a, b) for a, b in zip(bounds[:-1], bounds[1:])]
        self._pool = ThreadPoolExecutor(self.threads, "mjstep") if self.threads > 1 else None

    # -- subclass hooks ------------------------------------------------------------------------------------------
    @abc.abstractmethod
    def _load_model(self) -> mujoco.MjModel:
        """Build the (shared) MjModel."""

    @abc.abstractmethod
    def _reset_data(self, data: mujoco.MjData, rng: np.random.Generator) -> None:
        """Put one MjData in a fresh random start state, kinematics computed."""

    @abc.abstractmethod
    def _step_data(self, data: mujoco.MjData, action: np.ndarray) -> None:
        """Advance one MjData by one env step under `action` in [-1, 1]^act_dim."""

    @abc.abstractmethod
    def _observe(self, data: mujoco.MjData, out: np.ndarray) -> None:
        """Write the observation of one env, without the time entry, into `out` [obs_dim - 1]."""

    @abc.abstractmethod
    def _features(self, data: mujoco.MjData, out: np.ndarray) -> None:
        """Write the matched features of one env into `out` [feature_dim]."""

    def _place_object_start(self, data: mujoco.MjData, xy: np.ndarray) -> None:
        """Move the object of a freshly reset MjData to start at `xy` (envs whose spec has object_columns)."""
        raise ValueError(f"{self.spec.name} has no object to place")

    @abc.abstractmethod
    def initial_data(self) -> mujoco.MjData:
        """A fresh MjData in the env's nominal start pose (for geometry and still frames)."""

    # -- VectorEnv -----------------------------------------------------------------------------------------------
    def reset(self, seed: int | None = None, object_starts: np.ndarray | None = None) -> np.ndarray:
        """Start new episodes; env i's start depends only on the seed and i (draws are made env by env, in order)."""
        if object_starts is not None:
            object_starts = np.asarray(object_starts, np.float64)
            if object_starts.shape != (self.num_envs, 2):
                raise ValueError(f"object_starts must have shape {(self.num_envs, 2)}, got {object_starts.shape}")
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self.t = 0
        for i, data in enumerate(self.datas):
            self._reset_data(data, self.rng)
            if object_starts is not None and not np.isnan(object_starts[i]).any():
                self._place_object_start(data, object_starts[i])
        return self._obs()

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, bool]:
        actions = np.asarray(actions, np.float64)
        expected = (self.num_envs, self.spec.act_dim)
        if actions.shape != expected:
            raise ValueError(f"actions must have shape {expected}, got {actions.shape}")
        actions = np.clip(actions, -1.0, 1.0)
        if self._pool is None:
            self._step_group(range(self.num_envs), actions)
        else:
            for done in [self._pool.submit(self._step_group, group, actions) for group in self._groups]:
                done.result()  # re-raises a step's exception here
        self.t += 1
        return self._obs(), self.t >= self.horizon

    def _step_group(self, group: range, actions: np.ndarray) -> None:
        for i in group:
            self._step_data(self.datas[i], actions[i])

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def features(self) -> np.ndarray:
        out = np.empty((self.num_envs, self.spec.feature_dim), np.float64)
        for data, row in zip(self.datas, out):
            self._features(data, row)
        return out

    def geometry(self) -> list:
        return scene_meshes(self.model, self.initial_data())

    def _obs(self) -> np.ndarray:
        obs = np.empty((self.num_envs, self.spec.obs_dim), np.float64)
        for data, row in zip(self.datas, obs):
            self._observe(data, row[:-1])
        obs[:, -1] = self.time_feature()
        return obs.astype(np.float32)

    # -- scene placement -----------------------------------------------------------------------------------------
    def world_points(self, features: np.ndarray) -> dict[str, np.ndarray]:
        """World positions [N, 3] of feature samples [N, feature_dim], one array per point group (e.g. the arm
        tip and the object), for drawing target clouds into the scene."""
        features = np.asarray(features, np.float64).reshape(-1, self.spec.feature_dim)
        points = {}
        for group in self.point_groups:
            xyz = np.full((len(features), 3), group.z)
            xyz[:, : len(group.columns)] = features[:, list(group.columns)]
            points[group.label] = xyz
        return points


# MjData's arena (contacts, constraint solver scratch) defaults to ~14 MB per MjData, reserved up front; these
# models use under 0.1 MB (measured with data.maxuse_arena / maxuse_stack over random rollouts), and a vector
# env holds one MjData per env, so 1 MB each leaves a 10x margin without reserving gigabytes for large batches.
ARENA_BYTES = 1 << 20


def load_model(path: str | os.PathLike) -> mujoco.MjModel:
    """Compile an MJCF file as is, except for the smaller per-MjData arena above."""
    spec = mujoco.MjSpec.from_file(str(path))
    spec.memory = ARENA_BYTES
    return spec.compile()


def joint_qpos_address(model: mujoco.MjModel, name: str) -> int:
    return int(model.jnt_qposadr[model.joint(name).id])


def joint_dof_address(model: mujoco.MjModel, name: str) -> int:
    return int(model.jnt_dofadr[model.joint(name).id])


def _geom_mesh(model: mujoco.MjModel, geom: int):
    """The trimesh of one geom in its own frame, or None for types we do not export."""
    import trimesh

    kind = model.geom_type[geom]
    size = model.geom_size[geom]
    types = mujoco.mjtGeom
    if kind == types.mjGEOM_PLANE:
        # An infinite plane (size 0) is shown as a 4 m tile; a thin slab keeps it a closed mesh.
        half = [s if s > 0 else 2.0 for s in size[:2]]
        mesh = trimesh.creation.box(extents=(2 * half[0], 2 * half[1], 0.01))
        mesh.apply_translation((0.0, 0.0, -0.005))
        return mesh
    if kind == types.mjGEOM_SPHERE:
        return trimesh.creation.icosphere(subdivisions=2, radius=size[0])
    if kind == types.mjGEOM_ELLIPSOID:
        mesh = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        mesh.apply_scale(size)
        return mesh
    if kind == types.mjGEOM_CAPSULE:
        return trimesh.creation.capsule(height=2 * size[1], radius=size[0], count=(12, 12))
    if kind == types.mjGEOM_CYLINDER:
        return trimesh.creation.cylinder(radius=size[0], height=2 * size[1], sections=24)
    if kind == types.mjGEOM_BOX:
        return trimesh.creation.box(extents=2 * size)
    if kind == types.mjGEOM_MESH:
        mesh_id = model.geom_dataid[geom]
        v0, nv = model.mesh_vertadr[mesh_id], model.mesh_vertnum[mesh_id]
        f0, nf = model.mesh_faceadr[mesh_id], model.mesh_facenum[mesh_id]
        vertices, faces = model.mesh_vert[v0 : v0 + nv].copy(), model.mesh_face[f0 : f0 + nf].copy()
        return trimesh.Trimesh(vertices, faces, process=False)
    return None


def scene_meshes(model: mujoco.MjModel, data: mujoco.MjData) -> list:
    """Every visible geom as a coloured trimesh in world coordinates, at the pose in `data` (kinematics done).

    Geoms on mocap bodies (Fetch's control handle and its guide lines) and fully transparent geoms are left out.
    """
    meshes = []
    for geom in range(model.ngeom):
        if model.body_mocapid[model.geom_bodyid[geom]] >= 0:
            continue
        material = model.geom_matid[geom]
        rgba = model.mat_rgba[material] if material >= 0 else model.geom_rgba[geom]
        if rgba[3] <= 0.0:
            continue
        mesh = _geom_mesh(model, geom)
        if mesh is None:
            continue
        transform = np.eye(4)
        transform[:3, :3] = data.geom_xmat[geom].reshape(3, 3)
        transform[:3, 3] = data.geom_xpos[geom]
        mesh.apply_transform(transform)
        mesh.visual.face_colors = np.round(np.asarray(rgba) * 255).astype(np.uint8)
        mesh.metadata["name"] = model.geom(geom).name or f"geom{geom}"
        meshes.append(mesh)
    return meshes
