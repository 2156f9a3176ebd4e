"""The named presets as data: each env's schedule under `fast` and `paper` and each divergence's
own settings on top of either; `preset_config` builds a TrainConfig from them. The schema, its checks and the budget
rule are config.py's."""

from __future__ import annotations

from dataclasses import dataclass

from smm_studio.common import UserError
from smm_studio.envs import get_spec
from smm_studio.fmax.config import TrainConfig

# The schedules of the code the f-MAX authors released with the paper (their `rl_swiss` repository, CoRL 2019
# camera-ready configs), one per env. Env steps are per train call.
PAPER_SCHEDULES: dict[str, dict] = {
    "point-mass": dict(steps_per_iter=2400, disc_updates_per_iter=20, sac_updates_per_iter=5, disc_batch=800,
                       sac_batch=256, buffer_size=12_000, warmup_steps=1200, grad_pen_weight=1.0, reward_scale=1.0,
                       hidden=(64, 64, 64, 64)),
    "pusher-draw": dict(steps_per_iter=5000, disc_updates_per_iter=20, sac_updates_per_iter=20, disc_batch=800,
                        sac_batch=800, buffer_size=50_000, warmup_steps=2400, grad_pen_weight=0.25,
                        reward_scale=2.0, hidden=(128, 128, 128)),
    "pusher-push": dict(steps_per_iter=2000, disc_updates_per_iter=20, sac_updates_per_iter=20, disc_batch=800,
                        sac_batch=800, buffer_size=20_000, warmup_steps=20_000, grad_pen_weight=0.5,
                        reward_scale=0.5, hidden=(128, 128, 128)),
    "fetch-push": dict(steps_per_iter=10_000, disc_updates_per_iter=20, sac_updates_per_iter=20, disc_batch=800,
                       sac_batch=800, buffer_size=50_000, warmup_steps=10_000, grad_pen_weight=1.0,
                       reward_scale=1.0, hidden=(256, 256, 256)),
}
PAPER_COMMON = dict(disc_recent_episodes=None, grad_pen_batch=None, temperature=1.0, auto_temperature=False,
                    lr=3e-4, disc_lr=3e-4, tau=0.005, gamma=0.99,
                    initial_disc_updates=1000, num_envs=1, eval_deterministic=True)

@dataclass(frozen=True)
class Same:
    """A preset value that is another field's final value (`--set metric_radius=...` moves what follows it)."""
    field: str


@dataclass(frozen=True)
class DiscountOverHorizon:
    """A discount whose lookahead 1 / (1 - gamma), in env steps, is `fraction` of the run's horizon, and no shorter
    than `at_least`'s."""
    fraction: float
    at_least: float

    def gamma(self, horizon: int) -> float:
        return max(self.at_least, 1.0 - 1.0 / (self.fraction * horizon))


# Tuned on this project's 2-core CPU target. Why each setting is what it is, with the runs behind it:
# docs/concepts.md#presets and each task's results page (docs/results/<task>.md#the-preset).
FAST_SCHEDULES: dict[str, dict] = {
    # Shorter phases (the discriminator's thread lags one phase behind), faster learning rates for both players,
    # twice as many evaluations, and a cheaper discriminator (64 wide, the penalty on every fourth update), so a
    # match shows sooner (docs/performance.md#time-to-match). The discount looks a 24th of the episode ahead, and
    # never less than 0.9, where it was tuned on 120 steps: at 0.9 the spiral's 480-step episodes lost its outer
    # turn after the match, 0.95 kept most of it, 0.98 swung more. After 500k env steps, past every first match,
    # the run acts with a mixture of its last 32 evaluations' policies: the policy alone swings from stretch to
    # stretch of a long drawing after the match, and its last evaluation is a random point of that swing
    # (docs/history/point-mass.md).
    "point-mass": dict(steps_per_iter=480, sac_updates_per_iter=30, disc_updates_per_iter=5, lr=2e-3, disc_lr=6e-4,
                       eval_every_steps=4800, disc_hidden=64, grad_pen_every=4,
                       gamma=DiscountOverHorizon(1 / 24, at_least=0.9), policy_mixture=32,
                       policy_mixture_from=500_000),
    # The gradient penalty per metric radius: per metre it held the logit too flat across a drawing to tell a thin
    # curve from the disc inside it. The support term at the match radius: the logit alone pulled the tip too
    # weakly onto a curve far from its start, and the approach took a third of the episode. After the first million
    # env steps (past every first match) the discriminator is held at 75% accuracy on its batches: left to climb
    # with its updates it bunched the policy's states inside the trace and the recall decayed
    # (docs/history/pusher-draw.md).
    "pusher-draw": dict(hidden=(128, 128, 128), buffer_size=50_000, num_envs=10,
                        steps_per_iter=1000, warmup_steps=5000, sac_updates_per_iter=50, eval_every_steps=10_000,
                        reward_scale=2.0, grad_pen_per_radius=True, support_radius=Same("metric_radius"),
                        disc_accuracy_cap=0.75, disc_accuracy_cap_from=1_000_000),
    # The push pays off only at the dwell, 50-150 steps later (the object moves a few mm a step): the paper's
    # discount, a low temperature and ten-step returns carry the dwell's reward back over it; a logit floor at -1
    # makes the off-target push cost less than waiting near the tip's start; the weights' average steadies a policy
    # that swings between pushing and approaching (docs/results/pusher-push.md). The discriminator in step until
    # its thread's lag is measured here (docs/performance.md#two-cores). SAC in float32 on every CPU: with bfloat16
    # hidden layers the runs trained more env steps and ended below float32's at each of seeds 0-4.
    "pusher-push": dict(hidden=(128, 128, 128), buffer_size=50_000, num_envs=10,
                        steps_per_iter=1000, warmup_steps=5000, sac_updates_per_iter=50, eval_every_steps=10_000,
                        reward_scale=1.0, gamma=0.99, temperature=0.25, reward_logit_min=-1.0, n_step=10,
                        policy_average_steps=100_000, parallel_discriminator=False, matmul_precision="float32"),
    # The support term (rkl's log ratio is -inf off the box, the logit barely falls at its edge), per feature group;
    # a temperature low enough that random pushes do not carry the block out; the weights' average; a discount that
    # sees a lost block's cost; no time input and half the episodes started on the target, for the box's cells
    # (docs/results/fetch-push.md). The discriminator in step, as Pusher Push's.
    "fetch-push": dict(hidden=(256, 256), buffer_size=50_000, num_envs=10,
                       steps_per_iter=1000, warmup_steps=5000, sac_updates_per_iter=50, eval_every_steps=10_000,
                       reward_scale=1.0, eval_episodes=10, support_radius=0.03, group_support_radius=0.01,
                       off_support_reward=-10.0, temperature=0.5, policy_average_steps=50_000, gamma=0.95,
                       observe_time=False, object_start_fraction=0.5, object_start_noise=0.03,
                       parallel_discriminator=False),
}
PRESETS = ("fast", "paper")


# Per divergence, under both presets (they shape the estimator, not the schedule). Forward KL's reward u = e^l is
# ~0 wherever the target has no mass, so nothing keeps the policy on the target: the support term does, at the
# env's match radius, and the logit cap keeps e^l from swamping SAC where target mass is missing. chi2's e^{2l} - 1
# is of forward KL's kind: the same cure. neyman's 2 - 2e^{-l} plunges at the logit clamp: floored. The runs:
# docs/concepts.md#divergences and docs/history/point-mass.md.
DIVERGENCE_SETTINGS: dict[str, dict] = {
    "fkl": dict(reward_logit_max=2.0, support_radius=Same("metric_radius")),
    "chi2": dict(reward_logit_max=1.0, support_radius=Same("metric_radius")),
    "neyman": dict(reward_logit_min=-1.0),
}


def preset_config(preset: str, env: str, **overrides) -> TrainConfig:
    """A TrainConfig for `env` from a named preset, with the divergence's settings and explicit overrides on top."""
    if preset == "fast":
        base = FAST_SCHEDULES.get(env, {})
    elif preset == "paper":
        base = {**PAPER_COMMON, **PAPER_SCHEDULES.get(env, {})}
    else:
        raise UserError(f"unknown preset {preset!r}; choose one of: {', '.join(PRESETS)}")
    base = {"metric_radius": get_spec(env).metric_radius, **base,
            **DIVERGENCE_SETTINGS.get(overrides.get("divergence", TrainConfig.divergence), {})}
    values = {**base, **overrides}
    horizon = values.get("horizon", TrainConfig.horizon)
    return TrainConfig(env=env, preset=preset, **{
        key: values[value.field] if isinstance(value, Same)
        else value.gamma(horizon) if isinstance(value, DiscountOverHorizon) else value
        for key, value in values.items()})
