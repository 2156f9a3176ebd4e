"""Pusher Draw and Pusher Push: gymnasium's 7-DoF Pusher arm, as in the f-MAX paper.

Draw matches the arm tip's 3-D position (the table is out of reach, the shoulder pans all the way round);
Push matches the tip's position and the object's x, y on the table. Actions are the seven joint torques,
scaled from [-1, 1] to the model's control range (-2, 2), held for 5 physics steps (frame_skip 5, dt 0.05 s).
"""

from __future__ import annotations

import mujoco
import numpy as np

from smm_studio.common import data_dir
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

FRAME_SKIP = 5
CTRL_SCALE = 2.0  # the model's ctrlrange is (-2, 2) for every joint
RESET_QVEL_NOISE = 0.005
ARM_JOINTS = 7

GOAL_XY = (0.45, -0.05)  # the object body's rest position in the model, which is also the goal's
OBJECT_Z = -0.275
MIN_OBJECT_OFFSET = 0.17

# Tip reach from forward kinematics over uniformly sampled joint angles: within 0.821 of the shoulder at
# (0, -0.6, 0), z in (-0.71, 0.52); the bounds below add a margin.
SHOULDER = (0.0, -0.6, 0.0)
TIP_REACH = 0.821
TABLE_Z = -0.325  # Push's table top (assets/pusher_push.xml)
OBJECT_RADIUS = 0.05  # Push's object, a cylinder
TIP_LOW = (-0.9, -1.5, -0.8)
TIP_HIGH = (0.9, 0.3, 0.6)
# Push: the stock pan range stops the tip at x ~ -0.63, and the table (z = -0.325) stops it from going lower.
PUSH_TIP_LOW = (-0.7, -1.5, -0.4)
OBJECT_LOW = (-0.8, -1.6)  # the object goes where the tip can push it, plus its radius
OBJECT_HIGH = (1.0, 0.4)

DRAW_CAMERA = CameraView(lookat=(0.0, -0.6, -0.1), distance=2.6, azimuth=135.0, elevation=-30.0)
TIP_RGBA = (1.0, 0.6, 0.1, 0.8)  # target markers: orange for the tip, blue for the object
PUSH_CAMERA = CameraView(lookat=(0.45, -0.35, -0.3), distance=1.9, azimuth=160.0, elevation=-50.0)

# obs = tip xyz, qpos[:7], qvel[:7] (+ object xy and its velocity for Push), t/T. Positions and angles are
# O(1) already; joint speeds under random torques have a std of ~2 rad/s (peaks ~9).
_ARM_OBS_SCALE = (1.0,) * 3 + (1.0,) * ARM_JOINTS + (2.0,) * ARM_JOINTS
# The arm's hinge joints in the MJCF's order (qpos[:7], qvel[:7], ctrl).
JOINT_NAMES = ("r_shoulder_pan", "r_shoulder_lift", "r_upper_arm_roll", "r_elbow_flex", "r_forearm_roll",
               "r_wrist_flex", "r_wrist_roll")
_ARM_OBS_NAMES = (("tip_x", "tip_y", "tip_z") + tuple(f"{j}_angle" for j in JOINT_NAMES)
                  + tuple(f"{j}_velocity" for j in JOINT_NAMES))
_ARM_ACT_NAMES = tuple(f"{j}_torque" for j in JOINT_NAMES)

# What targets are warned of. The reach is given to the mm (the tip starts at 0.82100001 from the shoulder), so
# the check allows that mm; the object's centre can be pushed to the tip's reach at its height plus its radius.
_TIP_BALL = ReachLimit(f"farther than the arm's reach ({TIP_REACH} m from the shoulder at {SHOULDER})", (0, 1, 2),
                       center=SHOULDER, radius=TIP_REACH + 0.001)
_OBJECT_REACH = (TIP_REACH**2 - (OBJECT_Z - SHOULDER[2]) ** 2) ** 0.5 + OBJECT_RADIUS
_PUSH_REACH = (
    _TIP_BALL,
    ReachLimit(f"below the table top (tip z < {TABLE_Z})", (2,), low=(TABLE_Z,), high=(np.inf,)),
    ReachLimit(f"where the arm cannot push the object (its centre {_OBJECT_REACH:.3f} m in x, y from the "
               f"shoulder)", (3, 4), center=SHOULDER[:2], radius=_OBJECT_REACH + 0.001),
)

PUSH_SUCCESS_RADIUS = 0.1  # this project's goal
RELEASED_SUCCESS_RADIUS = 0.08  # the success test of the code the f-MAX authors released


def push_measures(rollouts: np.ndarray) -> dict[str, float]:
    """Fractions of episodes ending with the object (features 3:5) within 0.1 and 0.08 of the goal, and the median
    final object-goal distance."""
    final_distance = np.linalg.norm(rollouts[:, -1, 3:5] - np.asarray(GOAL_XY), axis=1)
    return {"push_success": float(np.mean(final_distance <= PUSH_SUCCESS_RADIUS)),
            "push_success_8cm": float(np.mean(final_distance <= RELEASED_SUCCESS_RADIUS)),
            "final_object_goal_distance": float(np.median(final_distance))}


def describe_push(row: dict) -> str:
    return (f"push {row['push_success']:.0%} within 0.1 m ({row['push_success_8cm']:.0%} within 0.08), "
            f"final distance {row['final_object_goal_distance']:.3f} m")


PUSH_TASK = Task("push task", push_measures, {"push_success": "max", "push_success_8cm": "max",
                                              "final_object_goal_distance": "min"}, describe_push)

DRAW_SPEC = EnvSpec(
    name="pusher-draw",
    feature_names=("tip_x", "tip_y", "tip_z"),
    feature_low=TIP_LOW,
    feature_high=TIP_HIGH,
    default_horizon=500,
    obs_dim=3 + 2 * ARM_JOINTS + 1,
    act_dim=ARM_JOINTS,
    default_target="pusher-sin-trace",
    obs_scale=_ARM_OBS_SCALE + (1.0,),
    reach=(_TIP_BALL,),
    obs_names=_ARM_OBS_NAMES + ("t/T",),
    act_names=_ARM_ACT_NAMES,
    metric_radius=0.05,
)

PUSH_SPEC = EnvSpec(
    name="pusher-push",
    feature_names=("tip_x", "tip_y", "tip_z", "object_x", "object_y"),
    feature_low=PUSH_TIP_LOW + OBJECT_LOW,
    feature_high=TIP_HIGH + OBJECT_HIGH,
    default_horizon=200,
    obs_dim=3 + 2 * ARM_JOINTS + 4 + 1,
    act_dim=ARM_JOINTS,
    default_target="pusher-push",
    obs_scale=_ARM_OBS_SCALE + (1.0, 1.0, 1.0, 1.0, 1.0),
    reach=_PUSH_REACH,
    obs_names=_ARM_OBS_NAMES + ("object_x", "object_y", "object_vx", "object_vy", "t/T"),
    act_names=_ARM_ACT_NAMES,
    task=PUSH_TASK,
    object_columns=(3, 4),
    metric_radius=0.05,
    sketch_templates=("pusher_push", "pusher_push_guided"),
)


class _PusherVectorEnv(MujocoVectorEnv):
    """What both Pusher envs share: the arm, its torque actions and its observation."""

    xml_name: str

    def __init__(self, num_envs: int, horizon: int, threads: int = 1):
        super().__init__(num_envs, horizon, threads)
        self._tip = self.model.body("tips_arm").id

    def _load_model(self) -> mujoco.MjModel:
        return load_model(data_dir("assets") / self.xml_name)

    def initial_data(self) -> mujoco.MjData:
        data = mujoco.MjData(self.model)
        mujoco.mj_forward(self.model, data)
        return data

    def _reset_arm(self, data: mujoco.MjData, rng: np.random.Generator) -> None:
        mujoco.mj_resetData(self.model, data)
        data.qvel[:ARM_JOINTS] = rng.uniform(-RESET_QVEL_NOISE, RESET_QVEL_NOISE, ARM_JOINTS)

    def _step_data(self, data: mujoco.MjData, action: np.ndarray) -> None:
        data.ctrl[:] = CTRL_SCALE * action
        mujoco.mj_step(self.model, data, nstep=FRAME_SKIP)
        # mj_step leaves positions from before its last integration; refresh them so features match qpos.
        mujoco.mj_kinematics(self.model, data)

    def _observe_arm(self, data: mujoco.MjData, out: np.ndarray) -> None:
        out[:3] = data.xpos[self._tip]
        out[3 : 3 + ARM_JOINTS] = data.qpos[:ARM_JOINTS]
        out[3 + ARM_JOINTS : 3 + 2 * ARM_JOINTS] = data.qvel[:ARM_JOINTS]


class PusherDrawVectorEnv(_PusherVectorEnv):
    """Pusher Draw: move the arm tip freely in 3-D; features are the tip's x, y, z."""

    spec = DRAW_SPEC
    xml_name = "pusher_draw.xml"
    camera = DRAW_CAMERA
    point_groups = (PointGroup("tip", (0, 1, 2), rgba=TIP_RGBA),)

    def __init__(self, num_envs: int = 1, horizon: int = DRAW_SPEC.default_horizon, threads: int = 1):
        super().__init__(num_envs, horizon, threads)

    def _reset_data(self, data: mujoco.MjData, rng: np.random.Generator) -> None:
        self._reset_arm(data, rng)
        mujoco.mj_kinematics(self.model, data)

    def _observe(self, data: mujoco.MjData, out: np.ndarray) -> None:
        self._observe_arm(data, out)

    def _features(self, data: mujoco.MjData, out: np.ndarray) -> None:
        out[:] = data.xpos[self._tip]


class PusherPushVectorEnv(_PusherVectorEnv):
    """Pusher Push: the stock Pusher with the object starting near the goal; features are tip x, y, z and
    object x, y. The object starts at goal + (dx, dy), dx ~ U(-0.2, 0.2), dy ~ U(-0.3, 0), redrawn until
    |(dx, dy)| > 0.17 (gymnasium's Pusher start distribution)."""

    spec = PUSH_SPEC
    xml_name = "pusher_push.xml"
    camera = PUSH_CAMERA
    point_groups = (
        PointGroup("tip", (0, 1, 2), rgba=TIP_RGBA),
        PointGroup("object", (3, 4), z=OBJECT_Z, rgba=(0.2, 0.5, 1.0, 0.8)),
    )

    def __init__(self, num_envs: int = 1, horizon: int = PUSH_SPEC.default_horizon, threads: int = 1):
        super().__init__(num_envs, horizon, threads)
        self._obj_qpos = (joint_qpos_address(self.model, "obj_slidex"), joint_qpos_address(self.model, "obj_slidey"))
        self._obj_dof = (joint_dof_address(self.model, "obj_slidex"), joint_dof_address(self.model, "obj_slidey"))
        self._object = self.model.body("object").id

    def _reset_data(self, data: mujoco.MjData, rng: np.random.Generator) -> None:
        self._reset_arm(data, rng)
        offset = np.zeros(2)
        while np.linalg.norm(offset) <= MIN_OBJECT_OFFSET:
            offset = np.array([rng.uniform(-0.2, 0.2), rng.uniform(-0.3, 0.0)])
        # The slide joints measure the object's displacement from its body position, the goal.
        data.qpos[list(self._obj_qpos)] = offset
        mujoco.mj_kinematics(self.model, data)

    def _place_object_start(self, data: mujoco.MjData, xy: np.ndarray) -> None:
        data.qpos[list(self._obj_qpos)] = np.asarray(xy, np.float64) - GOAL_XY
        mujoco.mj_kinematics(self.model, data)

    def _observe(self, data: mujoco.MjData, out: np.ndarray) -> None:
        self._observe_arm(data, out)
        n = 3 + 2 * ARM_JOINTS
        out[n : n + 2] = data.xpos[self._object, :2]
        out[n + 2 : n + 4] = data.qvel[list(self._obj_dof)]

    def _features(self, data: mujoco.MjData, out: np.ndarray) -> None:
        out[:3] = data.xpos[self._tip]
        out[3:] = data.xpos[self._object, :2]


class PusherDrawEnv(MujocoGymEnv):
    """Single-env gymnasium view of Pusher Draw."""

    vector_class = PusherDrawVectorEnv


class PusherPushEnv(MujocoGymEnv):
    """Single-env gymnasium view of Pusher Push."""

    vector_class = PusherPushVectorEnv
