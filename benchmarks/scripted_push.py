"""How often a hand-written controller pushes Pusher Push's object to the goal: a lower bound on what the env allows
in its 200 steps, by where the object starts, to set the learned policies' push success against.

The controller knows the model (no learning): gravity compensation plus damped least squares on the fork's position
and orientation (`mj_jacBody`), through three phases: above the pre-push point on the object's far side from the goal,
down to the table, then the fork's back bar held `--depth` inside the object and steered along the line to the
goal. The depth is the point: the object is all but massless against its slide joints' damping, so it moves only
as fast as contact penetration pushes it (a few mm an env step). It steps the real env (`make_vector_env`, torques
in [-1, 1] scaled to the motors' range), from the env's own start distribution.

    python benchmarks/scripted_push.py --episodes 200    # about a minute
    python benchmarks/scripted_push.py --smoke           # a few episodes, checks that it runs
"""

from __future__ import annotations

import argparse
import json

import mujoco
import numpy as np

from smm_studio.envs import make_vector_env
from smm_studio.envs.pusher import ARM_JOINTS, CTRL_SCALE, GOAL_XY, PUSH_SUCCESS_RADIUS, push_measures

GOAL = np.asarray(GOAL_XY)
HEIGHT_ABOVE = -0.15  # tip z while moving over to the pre-push point (the object's top is at -0.225)
HEIGHT_PUSH = -0.27  # tip z while pushing (the table top is at -0.325, the fork's capsules 0.02 thick)
CONTACT_OFFSET = 0.07  # object radius 0.05 + back bar radius 0.02: the tip's distance from the object's centre at touch
PRE_PUSH_OFFSET = 0.09
WAYPOINT_TOLERANCE = 0.025
MAX_TIP_STEP = 0.02  # per env step, m
ORIENTATION_WEIGHT = 0.1
VELOCITY_GAIN = 2.0  # torque per rad/s of joint speed error
ENV_DT = 0.05


def _regions(offsets: np.ndarray) -> dict[str, np.ndarray]:
    return {"dx < 0": offsets[:, 0] < 0, "dx >= 0": offsets[:, 0] >= 0,
            "dx > 0.1 and dy < -0.2": (offsets[:, 0] > 0.1) & (offsets[:, 1] < -0.2)}


class ScriptedPusher:
    """One env's controller: `action(data)` gives the next torques in [-1, 1]."""

    def __init__(self, model: mujoco.MjModel, tip: int, object_body: int, data: mujoco.MjData, depth: float):
        self.model, self.tip, self.object_body, self.depth = model, tip, object_body, depth
        start = data.xpos[object_body, :2].copy()
        self.direction = (GOAL - start) / np.linalg.norm(GOAL - start)
        self.pre_push = start - PRE_PUSH_OFFSET * self.direction
        # The fork level, its prongs along the push: rotation about z by the push's heading.
        c, s = self.direction
        self.orientation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        self.phase = 0
        self.joint_mid = model.jnt_range[:ARM_JOINTS].mean(axis=1)
        self._jac_pos, self._jac_rot = np.zeros((3, model.nv)), np.zeros((3, model.nv))

    def _tip_target(self, data: mujoco.MjData) -> np.ndarray:
        if self.phase == 0:
            return np.r_[self.pre_push, HEIGHT_ABOVE]
        if self.phase == 1:
            return np.r_[self.pre_push, HEIGHT_PUSH]
        obj = data.xpos[self.object_body, :2]
        to_goal = GOAL - obj
        distance = np.linalg.norm(to_goal)
        if distance < 0.02:  # arrived: hold the tip where it is
            return np.r_[data.xpos[self.tip, :2], HEIGHT_PUSH]
        return np.r_[obj - (CONTACT_OFFSET - self.depth) * to_goal / distance, HEIGHT_PUSH]

    def action(self, data: mujoco.MjData) -> np.ndarray:
        error = self._tip_target(data) - data.xpos[self.tip]
        if self.phase < 2 and np.linalg.norm(error) < WAYPOINT_TOLERANCE:
            self.phase += 1
            error = self._tip_target(data) - data.xpos[self.tip]
        step = error / max(1.0, np.linalg.norm(error) / MAX_TIP_STEP)
        axes = data.xmat[self.tip].reshape(3, 3)
        rotation_error = 0.5 * np.cross(axes, self.orientation, axis=0).sum(axis=1)
        mujoco.mj_jacBody(self.model, data, self._jac_pos, self._jac_rot, self.tip)
        jac = np.vstack([self._jac_pos[:, :ARM_JOINTS], ORIENTATION_WEIGHT * self._jac_rot[:, :ARM_JOINTS]])
        task = np.r_[step, ORIENTATION_WEIGHT * 0.2 * rotation_error]
        pinv = jac.T @ np.linalg.inv(jac @ jac.T + 1e-4 * np.eye(6))
        # The null space keeps the joints near mid-range, away from their limits.
        dq = pinv @ task + (np.eye(ARM_JOINTS) - pinv @ jac) @ (0.05 * (self.joint_mid - data.qpos[:ARM_JOINTS]))
        torque = data.qfrc_bias[:ARM_JOINTS] + VELOCITY_GAIN * (dq / ENV_DT - data.qvel[:ARM_JOINTS])
        return np.clip(torque / CTRL_SCALE, -1.0, 1.0)


def scripted_rollouts(episodes: int, seed: int, depth: float, object_starts: np.ndarray | None = None) -> np.ndarray:
    """Features [episodes, 201, 5] (tip xyz, object xy) of the controller's episodes, start included; the objects
    start from the env's draws or at `object_starts` [episodes, 2]."""
    env = make_vector_env("pusher-push", episodes)
    env.reset(seed=seed, object_starts=object_starts)
    tip, object_body = env.model.body("tips_arm").id, env.model.body("object").id
    pushers = [ScriptedPusher(env.model, tip, object_body, data, depth) for data in env.datas]
    features = [env.features().copy()]
    done = False
    while not done:
        _, done = env.step(np.stack([pusher.action(data) for pusher, data in zip(pushers, env.datas)]))
        features.append(env.features().copy())
    env.close()
    return np.stack(features, axis=1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0, help="seed of the env's start draws")
    parser.add_argument("--depth", type=float, default=0.05, help="how far the back bar is held inside the object, m")
    parser.add_argument("--smoke", action="store_true", help="4 episodes: checks that it runs")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON on the last line")
    args = parser.parse_args()
    episodes = 4 if args.smoke else args.episodes
    rollouts = scripted_rollouts(episodes, args.seed, args.depth)
    offsets = rollouts[:, 0, 3:5] - GOAL
    final_distance = np.linalg.norm(rollouts[:, -1, 3:5] - GOAL, axis=1)
    pushed = final_distance < PUSH_SUCCESS_RADIUS
    figures = {"episodes": episodes, "depth": args.depth, **push_measures(rollouts)}
    print(f"scripted push, {episodes} episodes from the env's starts (seed {args.seed}), back bar {args.depth} m "
          f"inside the object: {pushed.mean():.0%} within {PUSH_SUCCESS_RADIUS} m of the goal, median final "
          f"distance {np.median(final_distance):.3f} m")
    figures["by_start"] = {}
    for name, mask in _regions(offsets).items():
        share = float(pushed[mask].mean()) if mask.any() else None
        figures["by_start"][name] = {"episodes": int(mask.sum()), "push_success": share}
        print(f"  object starting at {name}: {'-' if share is None else f'{share:.0%}'} of {mask.sum()}")
    if args.json:
        print(json.dumps(figures))


if __name__ == "__main__":
    main()
