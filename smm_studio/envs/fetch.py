"""Fetch Push: the Fetch robot pushes a block on a table with its gripper, as in the f-MAX paper.

The model is gymnasium-robotics' Fetch pick-and-place scene, loaded from the installed package (pinned at
1.4.2): it includes 18 STL meshes and a texture, which we would rather not duplicate into assets/. We drive it
directly with MuJoCo, not through gymnasium-robotics' env classes, so the vector env owns its MjData and steps
them without gymnasium's per-env overhead.

One departure from the scene, made at load time (`fetch_model`): only the gripper link and its two fingers take
part in collisions among the robot's geoms. The other 14 links' mesh tests were 42% of mj_step (65 -> 38 us). With
the gripper over the box and 5 cm around it, their only contact is the base's with the floor (the base stands on
slides damped at 1e11, so that contact holds nothing up); the arm's links touch each other only with the
gripper at x <= 1.073, 7 cm short of the box, where the arm now folds through itself (tests/test_mujoco_envs.py).

The setup follows gymnasium-robotics' Fetch envs: the gripper is welded to a mocap body, moved to a start
pose with `gripper_extra_height` = 0.1 (the paper's "gripper lifted 0.1 above the table"), which puts the
grip site 3.5 cm above the table top at the table centre (1.342, 0.749); the gripper is blocked closed.
An action (x, y) in [-1, 1]^2 moves the mocap target 0.05 * (x, y) from the gripper's current position; the
target's height is held at the start height, so the gripper pushes at a fixed height. One env step is 20
physics steps of 2 ms.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from smm_studio.envs._mujoco import (
    CameraView,
    MujocoVectorEnv,
    PointGroup,
    joint_dof_address,
    joint_qpos_address,
    load_model,
)
from smm_studio.envs.base import EnvSpec, ReachLimit, Task
from smm_studio.envs.mujoco_gym import MujocoGymEnv

N_SUBSTEPS = 20
ACTION_SCALE = 0.05  # metres of mocap displacement per unit action
GRIPPER_EXTRA_HEIGHT = 0.1
OBJECT_DISTANCE = 0.08  # the block starts exactly this far from the gripper (in x, y)
TABLE_CENTER = (1.34196849, 0.74910081)

# gymnasium-robotics' Fetch start: base slides, block parked, then the gripper is moved by this offset from
# its rest position (plus the extra height) with a fixed downward-pointing orientation.
_INITIAL_QPOS = {
    "robot0:slide0": [0.405],
    "robot0:slide1": [0.48],
    "robot0:slide2": [0.0],
    "object0:joint": [1.25, 0.53, 0.4, 1.0, 0.0, 0.0, 0.0],
}
_GRIPPER_OFFSET = np.array([-0.498, 0.005, -0.431 + GRIPPER_EXTRA_HEIGHT])
_GRIPPER_QUAT = np.array([1.0, 0.0, 1.0, 0.0]) / np.sqrt(2.0)
_SETTLE_STEPS = 10
_FINGER_JOINTS = ("robot0:l_gripper_finger_joint", "robot0:r_gripper_finger_joint")

# The table top is x in (1.05, 1.55), y in (0.40, 1.10); the block and the gripper stay over it in practice.
_TABLE_LOW, _TABLE_HIGH = np.array([1.05, 0.40]), np.array([1.55, 1.10])
_BLOCK_HALF_SIZE = 0.025
_XY_LOW = (0.95, 0.25)
_XY_HIGH = (1.70, 1.25)

# The task: the paper's target box on the table, less a disc around the block's start (targets/fetch_box.py).
BOX_LOW = np.array(TABLE_CENTER) + [-0.2, -0.25]
BOX_HIGH = np.array(TABLE_CENTER) + [0.15, 0.25]
BOX_HOLE_RADIUS = 0.08
BOX_CELL = 0.02


def box_measures(rollouts: np.ndarray) -> dict[str, float]:
    """Coverage of the target box by the block (features 0:2): visited 2 cm cells of the target's support, and the
    fraction of block states inside the box."""
    block = rollouts[..., :2].reshape(-1, 2)
    shape = np.ceil((BOX_HIGH - BOX_LOW) / BOX_CELL).astype(int)
    centres = BOX_LOW + (np.stack(np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), indexing="ij"), -1)
                         + 0.5) * BOX_CELL
    support = np.linalg.norm(centres - np.array(TABLE_CENTER), axis=-1) > BOX_HOLE_RADIUS
    inside = np.all((block >= BOX_LOW) & (block < BOX_HIGH), axis=1)
    cells = ((block[inside] - BOX_LOW) // BOX_CELL).astype(int)
    visited = np.zeros(shape, bool)
    visited[cells[:, 0], cells[:, 1]] = True
    return {"box_cells_visited": float((visited & support).sum() / support.sum()),
            "block_in_box": float(inside.mean())}


def describe_box(row: dict) -> str:
    return f"block in box {row['block_in_box']:.0%}, cells {row['box_cells_visited']:.0%}"


SPEC = EnvSpec(
    name="fetch-push",
    feature_names=("object_x", "object_y", "gripper_x", "gripper_y"),
    feature_low=_XY_LOW + _XY_LOW,
    feature_high=_XY_HIGH + _XY_HIGH,
    default_horizon=200,
    # grip xyz, grip velocity, block xyz, block - grip, block quaternion, block linear and angular velocity, t/T
    obs_dim=3 + 3 + 3 + 3 + 4 + 3 + 3 + 1,
    act_dim=2,
    default_target="fetch-box",
    # Positions are ~1 m in world coordinates; the block-to-gripper offset is ~0.1 m; speeds are O(1) m/s.
    obs_scale=(1.0,) * 6 + (1.0,) * 3 + (0.1,) * 3 + (1.0,) * 4 + (1.0,) * 6 + (1.0,),
    object_columns=(0, 1),
    reach=(ReachLimit("off the table top (the block's x in 1.05..1.55, y in 0.40..1.10)", (0, 1),
                      low=tuple(map(float, _TABLE_LOW)), high=tuple(map(float, _TABLE_HIGH))),),
    obs_names=("grip_x", "grip_y", "grip_z", "grip_vx", "grip_vy", "grip_vz", "block_x", "block_y", "block_z",
               "block_minus_grip_x", "block_minus_grip_y", "block_minus_grip_z", "block_qw", "block_qx", "block_qy",
               "block_qz", "block_vx", "block_vy", "block_vz", "block_wx_body", "block_wy_body", "block_wz_body",
               "t/T"),
    act_names=("gripper_dx", "gripper_dy"),  # the mocap target's move, ACTION_SCALE m per unit
    metric_radius=0.02,
    task=Task("box task", box_measures, {"block_in_box": "max", "box_cells_visited": "max"}, describe_box),
    sketch_templates=("fetch_box",),
)


# The robot's geoms that can touch the block or the table; the rest of the arm is kept out of collisions.
COLLIDING_ROBOT_GEOMS = ("robot0:gripper_link", "robot0:r_gripper_finger_link", "robot0:l_gripper_finger_link")


def fetch_model_path() -> Path:
    """Where gymnasium-robotics installs the Fetch pick-and-place scene."""
    import importlib.util

    spec = importlib.util.find_spec("gymnasium_robotics")
    if spec is None or spec.origin is None:
        raise ImportError("fetch-push needs gymnasium-robotics (pip install gymnasium-robotics==1.4.2)")
    return Path(spec.origin).parent / "envs" / "assets" / "fetch" / "pick_and_place.xml"


def fetch_model(arm_collisions: bool = False) -> mujoco.MjModel:
    """The scene as the env runs it; `arm_collisions=True` keeps every robot geom in collisions, as shipped."""
    model = load_model(fetch_model_path())
    # The mocap weld holds the gripper exactly at the mocap pose (zero relative pose, identity rotation)
    # rather than at the offset the two bodies happen to have in the model's reference pose.
    for eq in range(model.neq):
        if model.eq_type[eq] == mujoco.mjtEq.mjEQ_WELD:
            model.eq_data[eq, 3:10] = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
    if not arm_collisions:
        for geom in range(model.ngeom):
            name = model.geom(geom).name
            if name.startswith("robot0:") and name not in COLLIDING_ROBOT_GEOMS:
                model.geom_contype[geom] = model.geom_conaffinity[geom] = 0
    return model


class FetchPushVectorEnv(MujocoVectorEnv):
    """Fetch Push with x-y gripper actions; features are the block's x, y and the gripper's x, y."""

    spec = SPEC
    camera = CameraView(lookat=(1.3, 0.75, 0.42), distance=1.4, azimuth=150.0, elevation=-40.0)
    point_groups = (
        PointGroup("object", (0, 1), z=0.425, rgba=(0.2, 0.5, 1.0, 0.8), radius=0.005),
        PointGroup("gripper", (2, 3), z=0.435, rgba=(1.0, 0.6, 0.1, 0.8), radius=0.005),
    )

    def __init__(self, num_envs: int = 1, horizon: int = SPEC.default_horizon, threads: int = 1):
        super().__init__(num_envs, horizon, threads)
        model = self.model
        self._grip = model.site("robot0:grip").id
        self._gripper_body = model.body("robot0:gripper_link").id
        self._object_site = model.site("object0").id
        self._object_qpos = joint_qpos_address(model, "object0:joint")
        self._object_dof = joint_dof_address(model, "object0:joint")
        self._finger_qpos = [joint_qpos_address(model, j) for j in _FINGER_JOINTS]
        self._finger_dof = [joint_dof_address(model, j) for j in _FINGER_JOINTS]
        self._start = self._settled_start()
        self._start_grip = self._start.site_xpos[self._grip].copy()
        self._mocap_z = float(self._start.mocap_pos[0, 2])
        self._object_z = float(self._start.site_xpos[self._object_site, 2])
        self._velocity = np.empty(6)

    def _load_model(self) -> mujoco.MjModel:
        return fetch_model()

    def _settled_start(self) -> mujoco.MjData:
        """The start state every episode copies: robot placed, gripper moved into position and settled."""
        model, data = self.model, mujoco.MjData(self.model)
        for joint, value in _INITIAL_QPOS.items():
            adr = joint_qpos_address(model, joint)
            data.qpos[adr : adr + len(value)] = value
        mujoco.mj_forward(model, data)
        data.mocap_pos[0] = data.site_xpos[self._grip] + _GRIPPER_OFFSET
        data.mocap_quat[0] = _GRIPPER_QUAT
        for _ in range(_SETTLE_STEPS):
            mujoco.mj_step(model, data, nstep=N_SUBSTEPS)
        mujoco.mj_forward(model, data)
        return data

    def initial_data(self) -> mujoco.MjData:
        data = mujoco.MjData(self.model)
        mujoco.mj_copyData(data, self.model, self._start)
        self._place_object(data, 0.0)
        return data

    def _place_object(self, data: mujoco.MjData, angle: float) -> None:
        self._place_object_at(data, self._start_grip[:2] + OBJECT_DISTANCE * np.array([np.cos(angle), np.sin(angle)]))

    def _place_object_start(self, data: mujoco.MjData, xy: np.ndarray) -> None:
        # No closer to the gripper than the env's own start, where the block would sit in the fingers.
        offset = np.asarray(xy, np.float64) - self._start_grip[:2]
        distance = np.linalg.norm(offset)
        if distance < OBJECT_DISTANCE:
            offset = OBJECT_DISTANCE * (offset / distance if distance > 0 else np.array([1.0, 0.0]))
        on_table = np.clip(self._start_grip[:2] + offset, _TABLE_LOW + _BLOCK_HALF_SIZE, _TABLE_HIGH - _BLOCK_HALF_SIZE)
        self._place_object_at(data, on_table)

    def _place_object_at(self, data: mujoco.MjData, xy: np.ndarray) -> None:
        adr = self._object_qpos
        data.qpos[adr : adr + 2] = xy
        data.qpos[adr + 2] = self._object_z
        data.qpos[adr + 3 : adr + 7] = (1.0, 0.0, 0.0, 0.0)
        data.qvel[self._object_dof : self._object_dof + 6] = 0.0
        mujoco.mj_forward(self.model, data)

    def _reset_data(self, data: mujoco.MjData, rng: np.random.Generator) -> None:
        mujoco.mj_copyData(data, self.model, self._start)
        self._place_object(data, rng.uniform(0.0, 2.0 * np.pi))

    def _step_data(self, data: mujoco.MjData, action: np.ndarray) -> None:
        # gymnasium-robotics' mocap control: the target is the gripper's current position plus the action step.
        data.mocap_pos[0, :2] = data.xpos[self._gripper_body, :2] + ACTION_SCALE * action
        data.mocap_pos[0, 2] = self._mocap_z
        data.mocap_quat[0] = _GRIPPER_QUAT
        data.ctrl[:] = 0.0  # finger position targets: closed
        mujoco.mj_step(self.model, data, nstep=N_SUBSTEPS)
        # Blocked gripper: the fingers are pinned shut after every step, as gymnasium-robotics does.
        data.qpos[self._finger_qpos] = 0.0
        data.qvel[self._finger_dof] = 0.0
        mujoco.mj_forward(self.model, data)

    def _observe(self, data: mujoco.MjData, out: np.ndarray) -> None:
        grip = data.site_xpos[self._grip]
        obj = data.qpos[self._object_qpos : self._object_qpos + 7]
        mujoco.mj_objectVelocity(self.model, data, mujoco.mjtObj.mjOBJ_SITE, self._grip, self._velocity, 0)
        out[0:3] = grip
        out[3:6] = self._velocity[3:]  # mj_objectVelocity gives (angular, linear)
        out[6:9] = obj[:3]
        out[9:12] = obj[:3] - grip
        out[12:16] = obj[3:]
        # A free joint's qvel is the linear velocity in world axes, then the angular velocity in body axes.
        out[16:22] = data.qvel[self._object_dof : self._object_dof + 6]

    def _features(self, data: mujoco.MjData, out: np.ndarray) -> None:
        out[:2] = data.qpos[self._object_qpos : self._object_qpos + 2]
        out[2:] = data.site_xpos[self._grip, :2]


class FetchPushEnv(MujocoGymEnv):
    """Single-env gymnasium view of Fetch Push."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": round(1 / (N_SUBSTEPS * 0.002))}
    vector_class = FetchPushVectorEnv
