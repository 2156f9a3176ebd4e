"""The named presets as data: each env's schedule under `fast` and `paper`, its match radius, each divergence's own
settings on top of either, and the default budget; `preset_config` builds a TrainConfig from them. The schema and
its checks are config.py's."""

from __future__ import annotations

from smm_studio.common import UserError
from smm_studio.fmax.config import TrainConfig

DEFAULT_MINUTES = 5.0
"""The budget of a run given neither minutes nor env steps (launch.with_budget: CLI, studio, FMax, sweeps)."""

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

# Tuned on this project's 2-core CPU target (see README "Presets").
FAST_SCHEDULES: dict[str, dict] = {
    "point-mass": dict(),
    # The gradient penalty per metric radius: per metre it held the logit too flat across a drawing to tell a thin
    # curve from the disc inside it, and the tip filled the disc (docs/history/pusher-draw.md).
    "pusher-draw": dict(hidden=(128, 128, 128), buffer_size=50_000, num_envs=10,
                        steps_per_iter=1000, warmup_steps=5000, sac_updates_per_iter=50, eval_every_steps=10_000,
                        reward_scale=2.0, grad_pen_per_radius=True),
    # The push pays off only at the dwell, 50-150 steps later: the paper's discount 0.99 (0.9 never pushed), and
    # temperature 0.25, whose steadier tip reaches the object (2.0: 0 of 50 pushes in 1.84M env steps; 0.25 with
    # 0.99: 30% (paper's target) and 54% (guided) of 50 within 0.1 m, README "Object manipulation"). The paper's
    # target has no samples of the push itself, so every state on the way is off target: a logit floor of -2 makes
    # that valley shallow enough to cross (pushes from ~600k env steps instead of ~1M). The learning policy swings
    # between pushing and approach-only from one evaluation to the next: its weights averaged over 100k env steps
    # pushed in 46% of training evaluations over the last 220k of 1.47M env steps against 34% (seed 0, the same
    # learning trajectory), and 50% of 150 `eval` episodes against 36%.
    "pusher-push": dict(hidden=(128, 128, 128), buffer_size=50_000, num_envs=10,
                        steps_per_iter=1000, warmup_steps=5000, sac_updates_per_iter=50, eval_every_steps=10_000,
                        reward_scale=1.0, gamma=0.99, temperature=0.25, reward_logit_min=-2.0,
                        policy_average_steps=100_000),
    # Why each setting (figures: README "Object manipulation"). The support term: rkl's log-ratio is -inf off the
    # target, and the discriminator's logit barely falls at the box's edge, so a state 3 cm from every target sample
    # (the group test: the block or the gripper 1 cm from its own samples) gets -10. Temperature 0.5: at 2.0 the 2-D
    # policy stayed near uniform and its random pushes carried the block out; 0.25 kept less in the box at three
    # seeds of three and visited fewer cells at two (the issue's 50 episodes). The weights' average over ~50k env
    # steps: the learning policy swings by up to 25 points between evaluations. Discount 0.95: a lost block's cost
    # counts ~20 steps ahead instead of ~10 (0.9 kept 89-96.5% in the box, 0.95 92-99.8%; 0.97 visited too few cells).
    # No time input with half the training episodes' blocks started on the target: leaving time out kept more in
    # the box, the starts visited more cells, each alone at the other's cost; together both goals held at seeds 0-4
    # in 30 minutes (95.0-97.1% in the box, 67.2-76.8% of cells) where the preset before missed the box.
    "fetch-push": dict(hidden=(256, 256), buffer_size=50_000, num_envs=10,
                       steps_per_iter=1000, warmup_steps=5000, sac_updates_per_iter=50, eval_every_steps=10_000,
                       reward_scale=1.0, eval_episodes=10, support_radius=0.03, group_support_radius=0.01,
                       off_support_reward=-10.0, temperature=0.5, policy_average_steps=50_000, gamma=0.95,
                       observe_time=False, object_start_fraction=0.5, object_start_noise=0.03),
}
PRESETS = ("fast", "paper")
# Precision/recall radius: a property of the env's feature scale, the same under every preset.
METRIC_RADIUS = {"point-mass": 1.0, "pusher-draw": 0.05, "pusher-push": 0.05, "fetch-push": 0.02}


# Per divergence, under both presets (they shape the estimator, not the schedule). Forward KL's reward u = e^l is
# ~0 wherever the target has no mass, so nothing keeps the policy on the target (README "Divergences"): the support
# term does, at the env's match radius, and the logit cap keeps e^l from swamping SAC where target mass is missing.
# Measured on point-mass infinity (seed 0, env steps): cap 2 + support matched (0.96 / 0.96) at 115k env steps,
# as fast as reverse KL; without the support term (caps 1-3, reward scale 1-15) precision stayed below 0.8.
# chi2's reward e^{2l} - 1 is forward KL's kind (mass-covering, -1 wherever the target has none): the same cure,
# capped at e^2 - 1. neyman's 2 - 2e^{-l} falls to -4.4e4 at the logit clamp: floored at 2 - 2e. Measured on
# point-mass (seed 0, 150k env steps): chi2 0.06 / 0.11 -> 0.97 / 0.77 on infinity; neyman infinity 0.89 / 0.87
# -> 0.85 / 0.98 (floor -2: 0.81 / 0.95); README "Results".
DIVERGENCE_SETTINGS: dict[str, dict] = {
    "fkl": dict(reward_logit_max=2.0, support_radius="metric_radius"),
    "chi2": dict(reward_logit_max=1.0, support_radius="metric_radius"),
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
    base = {"metric_radius": METRIC_RADIUS.get(env, 1.0), **base}
    for key, value in DIVERGENCE_SETTINGS.get(overrides.get("divergence", TrainConfig.divergence), {}).items():
        base[key] = overrides.get(value, base[value]) if isinstance(value, str) else value  # a field's name: its value
    return TrainConfig(env=env, preset=preset, **{**base, **overrides})
