"""Where a training run's time goes: one real run per env under the `fast` preset, its parts timed.

For each env (default: point-mass, pusher-draw, pusher-push) a `Trainer` on the env's default scripted target trains
`--env-steps` env steps exactly as `smm-studio train --env ENV` builds it, with its methods wrapped by timers (the
code under test is not changed). Each part is charged the CPU time of the thread it runs on (`time.thread_time`),
which is the cost of the work whatever else shares the machine, and the wall time beside it:

- collect: stepping the envs (`env_step`), the policy's actions (`act`), the replay writes (`buffer_add`);
- discriminator: its minibatches of negatives (`disc_sample`), its updates (`disc_update`), the training thread
  blocked on the discriminator's (`disc_wait`), the copy SAC's rewards come from (`disc_copy`);
- sac: the phase's replay sample (`sac_sample`), the reward pass over it (`reward_pass`), the updates (`sac_update`),
  the policy average (`policy_average`);
- evaluate: the rollouts (`eval_rollouts`), the match metrics (`eval_metrics`), the rest of an evaluation: task
  figures, metrics.jsonl, TensorBoard, marginal snapshot, best policy (`eval_write`);
- checkpoint; other: the loop itself and everything not named.

With `parallel_discriminator` (the default) the discriminator's updates run on a second thread: `disc_update` is
then that thread's CPU. Figures per env and variant: wall and CPU time per 1000 env steps, each part's share of the
CPU, env steps per wall second. Wall time means something only on an otherwise idle machine.

    python benchmarks/iteration_profile.py [--envs point-mass pusher-draw] [--env-steps 60000] [--json]
    python benchmarks/iteration_profile.py --variant parallel_discriminator=false --variant preset  # one thread, two
    python benchmarks/iteration_profile.py --smoke      # seconds: checks that it runs
"""

from __future__ import annotations

import argparse
import json
import tempfile
import threading
import time
from collections import defaultdict

from bench_settings import checked_settings
from smm_studio.envs import ENV_NAMES

PARTS = ("env_step", "act", "buffer_add", "disc_sample", "disc_update", "disc_wait", "disc_copy", "sac_sample", "reward_pass", "sac_update",
         "policy_average", "eval_rollouts", "eval_metrics", "eval_write", "checkpoint")
GROUPS = {"collect": ("env_step", "act", "buffer_add"),
          "discriminator": ("disc_sample", "disc_update", "disc_wait", "disc_copy"),
          "sac": ("sac_sample", "reward_pass", "sac_update", "policy_average"),
          "evaluate": ("eval_rollouts", "eval_metrics", "eval_write"), "checkpoint": ("checkpoint",)}


class Timers:
    """CPU (of the thread the part runs on) and wall seconds per part; a part timed inside another is subtracted
    from the outer one. The discriminator's updates may run on a thread of their own: each thread nests its own."""

    def __init__(self):
        self.cpu = defaultdict(float)
        self.wall = defaultdict(float)
        self._local = threading.local()  # .stack per thread: per open timer [cpu inside children, wall inside]
        self._lock = threading.Lock()
        self.other_threads_cpu = 0.0  # CPU of the parts timed off the main thread (the discriminator's)
        self.main_thread_wall = 0.0  # wall time of the parts timed on the main thread

    def wrap(self, owner, name: str, part: str) -> None:
        inner = getattr(owner, name)

        def timed(*args, **kwargs):
            stack = self._local.__dict__.setdefault("stack", [])
            stack.append([0.0, 0.0])
            cpu0, wall0 = time.thread_time(), time.perf_counter()
            try:
                return inner(*args, **kwargs)
            finally:
                cpu, wall = time.thread_time() - cpu0, time.perf_counter() - wall0
                child_cpu, child_wall = stack.pop()
                with self._lock:
                    self.cpu[part] += cpu - child_cpu
                    self.wall[part] += wall - child_wall
                if stack:
                    stack[-1][0] += cpu
                    stack[-1][1] += wall
                elif threading.current_thread() is not threading.main_thread():
                    with self._lock:
                        self.other_threads_cpu += cpu
                else:
                    self.main_thread_wall += wall

        setattr(owner, name, timed)


def profile(env: str, env_steps: int, tmp: str, smoke: bool, settings: dict) -> dict:
    from smm_studio.fmax import trainer as trainer_module
    from smm_studio.fmax.trainer import Trainer
    from smm_studio.launch import create_training_run

    overrides = dict(settings)
    if smoke:
        overrides |= dict(warmup_steps=480, steps_per_iter=240, num_envs=8, eval_every_steps=480,
                          initial_disc_updates=2, eval_episodes=4, sac_updates_per_iter=4)
    run = create_training_run(tmp, env=env, env_steps=env_steps, overrides=overrides)  # the env's default target
    trainer = Trainer(run)
    config = trainer.config
    agent, timers = trainer.agent, Timers()
    timers.wrap(trainer.env, "step", "env_step")
    timers.wrap(agent, "explore", "act")
    timers.wrap(agent.buffer, "add", "buffer_add")
    timers.wrap(agent.buffer, "sample_recent_features", "disc_sample")
    timers.wrap(agent.buffer, "sample_features", "disc_sample")
    timers.wrap(agent.disc_trainer, "update", "disc_update")
    timers.wrap(trainer, "wait_for_discriminator", "disc_wait")
    timers.wrap(agent, "refresh_reward_disc", "disc_copy")
    timers.wrap(agent.buffer, "sample", "sac_sample")
    timers.wrap(agent, "rewards", "reward_pass")
    timers.wrap(agent.sac, "update", "sac_update")
    timers.wrap(agent, "update_policy_average", "policy_average")
    timers.wrap(trainer, "evaluate", "eval_write")
    timers.wrap(trainer_module, "rollout_features", "eval_rollouts")
    timers.wrap(trainer.target_index, "metrics", "eval_metrics")
    timers.wrap(trainer, "checkpoint", "checkpoint")
    cpu0, wall0 = time.thread_time(), time.perf_counter()
    trainer.train()
    main_cpu, total_wall = time.thread_time() - cpu0, time.perf_counter() - wall0
    total_cpu = main_cpu + timers.other_threads_cpu
    steps = agent.counters["env_steps"]
    cpu = {part: timers.cpu[part] for part in PARTS}
    cpu["other"] = max(0.0, total_cpu - sum(cpu.values()))
    wall = {part: timers.wall[part] for part in PARTS}
    wall["other"] = max(0.0, total_wall - timers.main_thread_wall)
    return {"env": env, "settings": settings, "parallel_discriminator": config.parallel_discriminator,
            "env_steps": steps, "sac_updates": agent.counters["sac_updates"],
            "disc_updates": agent.counters["disc_updates"], "evals": agent.counters["evals"],
            "cpu_s": round(total_cpu, 2), "main_thread_cpu_s": round(main_cpu, 2), "wall_s": round(total_wall, 2),
            "env_steps_per_wall_s": round(steps / total_wall, 1),
            "wall_ms_per_1k_steps": round(1000 * total_wall / steps * 1000, 1),
            "cpu_ms_per_1k_steps": round(1000 * total_cpu / steps * 1000, 1),
            "parts_cpu_s": {k: round(v, 3) for k, v in cpu.items()},
            "parts_wall_s": {k: round(v, 3) for k, v in wall.items()},
            "shares": {k: round(v / total_cpu, 3) for k, v in cpu.items()},
            "groups": {g: round(sum(cpu[p] for p in parts) / total_cpu, 3) for g, parts in GROUPS.items()}
            | {"other": round(cpu["other"] / total_cpu, 3)}}


def print_profile(result: dict) -> None:
    threads = "on its own thread" if result["parallel_discriminator"] else "on the training thread"
    print(f"\n{result['env']} {result['settings'] or ''}: {result['env_steps']} env steps, {result['sac_updates']} "
          f"SAC updates, {result['disc_updates']} discriminator updates ({threads}), {result['evals']} evaluations "
          f"in {result['wall_s']} s wall, {result['cpu_s']} s CPU ({result['main_thread_cpu_s']} s on the training "
          f"thread): {result['env_steps_per_wall_s']:.0f} env steps per second, "
          f"{result['wall_ms_per_1k_steps']:.0f} ms wall and {result['cpu_ms_per_1k_steps']:.0f} ms CPU per 1000")
    print(f"  {'part':<15} {'CPU s':>8} {'share':>7} {'wall s':>8}")
    for part, seconds in result["parts_cpu_s"].items():
        print(f"  {part:<15} {seconds:>8.2f} {result['shares'][part]:>7.1%} {result['parts_wall_s'][part]:>8.2f}")
    print("  groups (share of CPU): " + ", ".join(f"{g} {share:.1%}" for g, share in result["groups"].items()))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--envs", nargs="+", default=["point-mass", "pusher-draw", "pusher-push"],
                        choices=ENV_NAMES)
    parser.add_argument("--env-steps", type=int, default=60_000, help="env steps per env's run (warm-up included)")
    parser.add_argument("--variant", action="append", default=[], metavar="KEY=VALUE[,KEY=VALUE]",
                        help="profile each env also under these overrides (repeatable; 'preset' for none): "
                             "variants run back to back, so their figures compare")
    parser.add_argument("--json", action="store_true", help="end with one JSON line of every figure")
    parser.add_argument("--smoke", action="store_true", help="a tiny budget: only checks that it runs")
    args = parser.parse_args()
    variants = [{} if text == "preset" else checked_settings(parser, "--variant", text.split(","),
                                                             [(None, env) for env in args.envs])
                for text in args.variant] or [{}]
    import platform

    import torch

    from smm_studio.fmax.sac_fast import wide_dtype
    from smm_studio.fmax.kernels import kernels_available

    print(f"CPU: {platform.processor() or platform.machine()}; torch {torch.__version__}, "
          f"{torch.get_num_threads()} threads before the trainer sets its own; C++ kernels "
          f"{'on' if kernels_available() else 'off'}; wide layers in {wide_dtype('auto')}", flush=True)
    out = {"runs": []}
    with tempfile.TemporaryDirectory() as tmp:
        for env in args.envs:
            for settings in variants:
                result = profile(env, 2000 if args.smoke else args.env_steps, tmp, args.smoke, settings)
                out["runs"].append(result)
                print_profile(result)
    if args.json:
        print(json.dumps(out))


if __name__ == "__main__":
    main()
