"""Every hyperparameter of an f-MAX run in one dataclass, with its checks, the budget rule (`with_budget`), JSON
migration and `KEY=VALUE` parsing. The named presets are presets.py's."""

from __future__ import annotations

import dataclasses
import json
import math
import types
import typing
from dataclasses import dataclass

from smm_studio.common import UserError
from smm_studio.envs import DEFAULT_ENV

MATMUL_PRECISIONS = ("auto", "float32", "bfloat16")
DEFAULT_MINUTES = 5.0
"""The budget of a new run given neither minutes nor env steps (with_budget)."""


@dataclass
class TrainConfig:
    # what to match
    env: str = DEFAULT_ENV
    """CLI env name (smm_studio.envs.ENV_NAMES)."""
    target_name: str = "infinity"
    """Scripted target name or the file it came from (the run keeps its own copy as target.npz). This default is
    a sweep's target on the default env when its spec names none."""
    divergence: str = "rkl"
    """Divergence id (see smm_studio.fmax.divergences)."""
    horizon: int = 120
    """Episode length; set from the target."""
    seed: int = 0
    preset: str = "fast"
    # budget: whichever comes first
    minutes: float | None = None
    """Training time, counted from the run's start (with_budget sets it from a budget given to train more)."""
    env_steps: int | None = None
    """Env steps, counted from the run's start (as `minutes`)."""
    # collection
    num_envs: int = 16
    """Envs stepped together as one batch."""
    steps_per_iter: int = 960
    """Env steps collected between training phases (summed over envs)."""
    warmup_steps: int = 1920
    """Random-action env steps before training starts."""
    buffer_size: int = 12_000
    """Replay size; small keeps the discriminator's negatives near on-policy."""
    object_start_fraction: float = 0.0
    """Share of training episodes whose object starts at a random target sample's object position, jittered by
    object_start_noise (envs that can place their object: fetch-push); the rest, and every evaluation, start as the
    env does. From the env's start alone a policy seldom has the block where the target wants it or just past the
    target's edge, so it never learns to bring a lost block back. A departure from the paper's training."""
    object_start_noise: float = 0.02
    """Standard deviation of the jitter of object_start_fraction's starts, per axis, in feature units."""
    # discriminator
    disc_updates_per_iter: int = 10
    disc_updates_late: int | None = None
    """From disc_updates_late_from env steps on, the discriminator's updates a phase instead of
    disc_updates_per_iter (None: no change). Fewer updates once the policy is near the target keep the
    discriminator from telling the policy's states from the target's ever better inside the target's support, which
    bunches the policy's states there and decays its recall (docs/results/pusher-draw.md); more updates early keep
    the first match fast."""
    disc_updates_late_from: int = 1_000_000
    """The env steps from which disc_updates_late applies."""
    disc_accuracy_cap: float | None = None
    """The discriminator skips an update on a minibatch pair it already classifies with more than this accuracy
    (its training-mode forward pass on the pair, before the step; None: never skips). Inside the target's support
    an ever better discriminator tells the policy's states from the target's by ever finer differences, which
    bunches the policy's states and decays its recall; a cap holds it at the accuracy it has near the match."""
    disc_accuracy_cap_from: int = 0
    """The env steps from which disc_accuracy_cap applies (before, every pair gets its step)."""
    disc_batch: int = 512
    """Target and policy samples each."""
    disc_hidden: int = 128
    disc_blocks: int = 5
    disc_lr: float = 3e-4
    grad_pen_weight: float = 0.1
    grad_pen_every: int = 1
    """The gradient penalty on every this-many-th discriminator update only, weighted this many times (lazy
    regularisation, Karras et al. 2020): the same penalty on average, its double backward (a third of an update's
    cost) that many times less often."""
    grad_pen_per_radius: bool = False
    """Hold the logit's slope near 1 per metric_radius instead of 1 per feature unit: the penalty is
    (|grad l| metric_radius - 1)^2. Per metre, on an arm's features, it keeps the logit from changing by more than ~1
    across a whole drawing, too flat to tell a thin curve from the disc inside it. No change where the radius is 1."""
    grad_pen_batch: int | None = 128
    """Target/policy interpolates per gradient-penalty estimate (None: disc_batch). 128 of 512 makes a
    discriminator update 1.6x faster and point-mass matches in as many env steps as with all 512."""
    logit_clamp: float = 10.0
    reward_logit_max: float | None = None
    """The reward sees the logit clamped to at most this (None: only logit_clamp). Bounds the rewards that grow
    exponentially in l (fkl's u = e^l) where the policy has not reached target mass yet; the fixed point l = 0, where
    policy and target match, is unchanged. Set per divergence by the presets (DIVERGENCE_SETTINGS)."""
    reward_logit_min: float | None = None
    """The reward sees the logit clamped to at least this (None: only logit_clamp). Bounds the rewards that fall
    exponentially in -l (neyman's 2 - 2e^{-l}, -4.4e4 at the clamp) where the policy has mass the target lacks;
    l = 0 is unchanged. Set per divergence by the presets."""
    support_radius: float | None = None
    """States farther than this from every target sample (outside the target's support, where p_target = 0) get
    off_support_reward instead of the divergence's reward (None: no support term). Forward KL is blind to policy
    mass where the target has none (its reward u = p/q is 0 there, and a discriminator that saw neither target nor
    policy samples there only extrapolates); this adds -off_support_reward x the policy's mass outside the support
    to the minimised quantity, which is 0 at the match, so the optimum is unchanged."""
    group_support_radius: float | dict[str, float] | None = None
    """Each feature group (Fetch's object and gripper, see smm_studio.envs.groups) must also lie within this of
    the target's samples of that group alone, or the state gets off_support_reward (None: no group test). A number
    tests every group at that radius; a mapping {group name: radius} tests the groups it names, each at its own
    (a group whose samples are denser can take a finer one). A group's marginal has fewer dimensions than the joint
    and as many samples, so it is sampled densely enough to test at a finer radius: a Fetch block 1 cm past the
    box's edge passes the joint test at 3 cm but not a group test at 5 mm."""
    off_support_reward: float = -5.0
    """The reward outside the support (before reward_scale)."""
    off_support_slope: float = 0.0
    """Outside the support the reward also falls by this much per feature unit past the support radius (summed over
    the support tests), so a state off the support still shows the way back: under a flat penalty every state
    around a block parked outside Fetch's box pays the same, and nothing rewards the pushes that bring it back."""
    disc_recent_episodes: int | None = 1
    """Discriminator negatives come from the newest this-many episodes of every env (None: the whole buffer), so
    the logit tracks the current policy's marginal even when SAC replays older data."""
    initial_disc_updates: int = 200
    """Discriminator-only updates before the first SAC update."""
    # SAC
    sac_updates_per_iter: int = 60
    sac_batch: int = 256
    hidden: tuple[int, ...] = (64, 64, 64, 64)
    matmul_precision: str = "auto"
    """SAC matmuls between hidden layers >= 128 wide: "bfloat16" (float32 weights, optimiser and everything else),
    "float32", or "auto": bfloat16 where a start-up timing finds it at least 1.3x faster than float32 (AMX tiles,
    AVX512-BF16: 1.2-2.3x faster updates at widths 128-256; `sac_fast.bfloat16_speedup`)."""
    lr: float = 1e-3
    gamma: float = 0.9
    """Short horizon: the matching reward is dense, and value propagates faster (0.9 beat 0.95 and 0.99 on 120-step
    episodes; the point-mass preset looks further ahead on longer ones, `presets.DiscountOverHorizon`)."""
    n_step: int = 1
    """SAC's critic regresses on n-step returns: the discounted rewards of this many transitions of the replay's
    episode, then the bootstrap (fewer where the episode, or the replay, ends first). Rewards are those of the
    current discriminator for every transition summed; the entropy bonuses of the transitions between are left out,
    as in n-step SAC's usual form, and no off-policy correction is made for the older actions the sum follows."""
    tau: float = 0.01
    reward_scale: float = 1.0
    auto_temperature: bool = False
    temperature: float = 2.0
    """Fixed SAC temperature (with reward_scale, as the paper); the initial value when auto_temperature."""
    target_entropy_per_dim: float = -1.0
    observe_time: bool = True
    """The policy and the critics see the normalised time t/T, the observation's last entry (the released code's
    choice); False zeroes it. Training bootstraps through the time limit (no terminal states), which treats the
    task as one without a limit, where the best policy does not depend on time (Pardo et al. 2018, "Time limits in
    reinforcement learning": bootstrap at the limit and leave time out, or stop there and put time in)."""
    policy_average_steps: int | None = None
    """The run's policy (evaluations, `eval`, `render`, `predict`, the best policy) is a moving average of the
    learning policy's weights over about this many env steps (an exponential one, uniform over the steps so far
    while they are fewer); None: the learning policy itself. Collection always uses the learning policy. The
    adversarial game does not settle, so the learning policy's match swings between evaluations and a budget's
    last policy is a random point of that swing; the average is not (docs/results/pusher-push.md#the-preset)."""
    policy_mixture: int | None = None
    """The run acts (evaluations, `eval`, `render`, `predict`, export, the best policy) with a uniform mixture of its
    policy's weights at up to this many of its last evaluations, one member drawn at each episode's start; None: one
    policy. Each evaluation adds the policy as a member and also evaluates it alone on the same episodes: where
    alone it ranks above the mixture (envs.evaluation_rank), the mixture keeps only its newer half, so a run that
    is still improving acts with its newest policies. A mixture's marginal is its members' average, so where the
    game swings from stretch to stretch of the target the mixture covers them all (docs/results/point-mass.md: the
    spiral keeps its recall). Collection always uses the learning policy."""
    policy_mixture_from: int = 0
    """The mixture takes its first member at the first evaluation at or after this many env steps; before it the run
    acts with its policy alone, so a mixture that starts past the first match does not slow it."""
    anneal_start: float | None = None
    """From this fraction of the run's budget on (env steps or minutes, whichever is nearer its end), the SAC and
    discriminator learning rates fall linearly to lr_final_fraction of their values at the budget's end, and a fixed
    temperature to temperature_final_fraction of its own (None: constant). A budget extended by a resume stretches
    the schedule over the new budget. Meant to let the adversarial game settle by the budget's end; on Fetch (0.5)
    the last policies were no steadier than at a constant rate (docs/history/fetch-push.md)."""
    lr_final_fraction: float = 0.1
    temperature_final_fraction: float = 1.0
    # bookkeeping
    eval_every_steps: int = 9600
    eval_episodes: int = 32
    eval_deterministic: bool = False
    metric_radius: float = 1.0
    knn_k: int = 5
    checkpoint_every_s: float = 60.0
    snapshot_every_evals: int = 5
    render_frames: bool = False
    """Write a rendered frame per evaluation (MuJoCo envs; for the studio's monitor)."""
    threads: int = 1
    """torch intra-op threads: one keeps a core free for the studio and survives a busy machine."""
    env_threads: int = 1
    """Threads that step the MuJoCo envs' MjData (training and evaluation). Physics is most of Fetch Push's time: a
    run that has the machine to itself trains faster with one per core; two runs side by side gain nothing."""
    parallel_discriminator: bool = True
    """Fit the discriminator on a thread of its own while this one runs the SAC phase, on rewards from the
    discriminator as the previous phase's updates left it (a lag of one phase, steps_per_iter env steps): a run
    then keeps two cores busy. False: one after the other, the paper's order (docs/concepts.md#two-cores)."""

    def _check_types(self) -> None:
        """Every field holds its annotated type (values from --set or config.json are untyped JSON)."""
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if value is None and f.name in _OPTIONAL:
                continue
            alternatives = _alternatives(f.name)
            base = alternatives[0]
            if isinstance(value, dict) and any(typing.get_origin(a) is dict for a in alternatives):
                ok = all(isinstance(k, str) and _is_number(v) for k, v in value.items())
                label = "a number or a mapping {name: number}"
            elif typing.get_origin(base) is tuple:
                ok = isinstance(value, (tuple, list)) and len(value) > 0 and all(
                    isinstance(v, int) and not isinstance(v, bool) and v >= 1 for v in value)
                label = "a list of positive integers"
            elif base is float:
                ok = _is_number(value)
                label = "a number or a mapping {name: number}" if len(alternatives) > 1 else "a number"
            elif base is int:
                ok, label = isinstance(value, int) and not isinstance(value, bool), "an integer"
            else:
                ok, label = isinstance(value, base), base.__name__
            if not ok:
                raise UserError(f"{f.name.replace('_', '-')} must be {label}, got {value!r}")

    def validate(self) -> None:
        self._check_types()
        for name in ("horizon", "num_envs", "steps_per_iter", "buffer_size", "disc_batch", "sac_batch",
                     "disc_hidden", "eval_every_steps", "eval_episodes", "threads", "env_threads", "n_step",
                     "grad_pen_every"):
            if getattr(self, name) < 1:
                raise UserError(f"{name.replace('_', '-')} must be >= 1, got {getattr(self, name)}")
        for name in ("warmup_steps", "disc_updates_per_iter", "sac_updates_per_iter", "initial_disc_updates",
                     "disc_blocks", "disc_updates_late_from", "disc_accuracy_cap_from", "policy_mixture_from"):
            if getattr(self, name) < 0:
                raise UserError(f"{name.replace('_', '-')} must be >= 0, got {getattr(self, name)}")
        for name in ("lr", "disc_lr", "reward_scale", "metric_radius", "checkpoint_every_s"):
            if not getattr(self, name) > 0:
                raise UserError(f"{name.replace('_', '-')} must be > 0, got {getattr(self, name)}")
        if self.minutes is not None and not 0 < self.minutes < math.inf:
            raise UserError(f"--minutes must be a finite number > 0, got {self.minutes}")
        if self.env_steps is not None and self.env_steps < 1:
            raise UserError(f"--env-steps must be >= 1, got {self.env_steps}")
        if not 0 < self.gamma < 1 or not 0 < self.tau <= 1:
            raise UserError("gamma must be in (0, 1) and tau in (0, 1]")
        if self.disc_recent_episodes is not None and self.disc_recent_episodes < 1:
            raise UserError(f"disc-recent-episodes must be >= 1, got {self.disc_recent_episodes}")
        if self.temperature <= 0:
            raise UserError(f"temperature must be > 0, got {self.temperature}")
        if self.grad_pen_batch is not None and self.grad_pen_batch < 1:
            raise UserError(f"grad-pen-batch must be >= 1, got {self.grad_pen_batch}")
        if self.reward_logit_max is not None and not -self.logit_clamp < self.reward_logit_max <= self.logit_clamp:
            raise UserError(f"reward-logit-max must be in (-logit-clamp, logit-clamp], got {self.reward_logit_max}")
        if self.reward_logit_min is not None and not -self.logit_clamp <= self.reward_logit_min < self.logit_clamp:
            raise UserError(f"reward-logit-min must be in [-logit-clamp, logit-clamp), got {self.reward_logit_min}")
        if (self.reward_logit_min is not None and self.reward_logit_max is not None
                and not self.reward_logit_min < self.reward_logit_max):
            raise UserError(f"reward-logit-min ({self.reward_logit_min}) must be below reward-logit-max "
                            f"({self.reward_logit_max})")
        if self.support_radius is not None and not self.support_radius > 0:
            raise UserError(f"support-radius must be > 0, got {self.support_radius}")
        if isinstance(self.group_support_radius, dict):
            if not self.group_support_radius:
                raise UserError("group-support-radius names no group (give a radius, or {group: radius, ...})")
            for group, radius in self.group_support_radius.items():
                if not radius > 0:
                    raise UserError(f"group-support-radius of group {group!r} must be > 0, got {radius}")
        elif self.group_support_radius is not None and not self.group_support_radius > 0:
            raise UserError(f"group-support-radius must be > 0, got {self.group_support_radius}")
        if self.anneal_start is not None and not 0 <= self.anneal_start < 1:
            raise UserError(f"anneal-start must be in [0, 1), got {self.anneal_start}")
        for name in ("lr_final_fraction", "temperature_final_fraction"):
            if not 0 < getattr(self, name) <= 1:
                raise UserError(f"{name.replace('_', '-')} must be in (0, 1], got {getattr(self, name)}")
        if self.auto_temperature and self.temperature_final_fraction != 1:
            raise UserError("temperature-final-fraction anneals a fixed temperature: it needs auto-temperature off")
        if self.policy_average_steps is not None and self.policy_average_steps < 1:
            raise UserError(f"policy-average-steps must be >= 1, got {self.policy_average_steps}")
        if self.disc_updates_late is not None and self.disc_updates_late < 0:
            raise UserError(f"disc-updates-late must be >= 0, got {self.disc_updates_late}")
        if self.disc_accuracy_cap is not None and not 0.5 <= self.disc_accuracy_cap <= 1:
            raise UserError(f"disc-accuracy-cap must be in [0.5, 1] (a share of a minibatch pair classified "
                            f"right), got {self.disc_accuracy_cap}")
        if self.policy_mixture is not None and self.policy_mixture < 1:
            raise UserError(f"policy-mixture must be >= 1 (members), got {self.policy_mixture}")
        if not 0 <= self.object_start_fraction <= 1:
            raise UserError(f"object-start-fraction must be in [0, 1], got {self.object_start_fraction}")
        if self.object_start_noise < 0:
            raise UserError(f"object-start-noise must be >= 0, got {self.object_start_noise}")
        if self.off_support_slope < 0:
            raise UserError(f"off-support-slope must be >= 0, got {self.off_support_slope}")
        if self.grad_pen_weight < 0:
            raise UserError(f"grad-pen-weight must be >= 0, got {self.grad_pen_weight}")
        if self.matmul_precision not in MATMUL_PRECISIONS:
            raise UserError(f"matmul-precision must be one of {', '.join(MATMUL_PRECISIONS)}, "
                            f"got {self.matmul_precision!r}")
        if self.num_envs > self.steps_per_iter:
            raise UserError("num-envs cannot exceed steps-per-iter")

    def disc_updates(self, env_steps: int) -> int:
        """The discriminator's updates in a phase that follows `env_steps` env steps."""
        if self.disc_updates_late is not None and env_steps >= self.disc_updates_late_from:
            return self.disc_updates_late
        return self.disc_updates_per_iter

    def to_json(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_json(cls, data: dict) -> "TrainConfig":
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise UserError(f"unknown config fields: {sorted(unknown)}")
        data = dict(data)
        data.setdefault("grad_pen_batch", None)  # configs written before the field penalised every interpolate
        if "reward_logit_max" not in data and data.get("divergence") == "fkl":
            data["divergence"] = "fairl"  # before the field existed, fkl meant FAIRL's reward: resume as trained
        if "hidden" in data:
            data["hidden"] = tuple(data["hidden"])
        return cls(**data)


def with_budget(config: TrainConfig, minutes: float | None = None, env_steps: int | None = None,
                trained: dict | None = None) -> TrainConfig:
    """`config` with the budget of a training asked for now: the one budget rule of every way in (new runs through
    launch.create_training_run: `train`, the studio's Start run, FMax(...), sweeps; and a run trained on through
    the Trainer: `train --resume`, the studio's Resume, `FMax.learn`).

    `minutes` and `env_steps` (both: whichever comes first) are how much to train from where the run is, as each
    call of stable-baselines3's `learn` trains its steps: `trained` is the run's counters (env_steps, wall_s) at
    the checkpoint it continues from, None for a new run. The config records the result as its budget counted from
    the run's start (what it has trained plus them), so a later resume given no budget finishes it. Given neither,
    the config keeps its own budget (a new run without one gets DEFAULT_MINUTES)."""
    if minutes is not None and (isinstance(minutes, bool) or not isinstance(minutes, (int, float))
                                or not 0 < minutes < math.inf):
        raise UserError(f"minutes must be a finite number > 0, got {minutes!r}")
    if env_steps is not None and (isinstance(env_steps, bool) or not isinstance(env_steps, int) or env_steps < 1):
        raise UserError(f"env_steps must be an integer >= 1, got {env_steps!r}")
    if minutes is None and env_steps is None:
        if config.minutes is None and config.env_steps is None:
            return dataclasses.replace(config, minutes=DEFAULT_MINUTES)
        return config
    trained = trained or {"env_steps": 0, "wall_s": 0.0}
    return dataclasses.replace(config, minutes=None if minutes is None else trained["wall_s"] / 60 + minutes,
                               env_steps=None if env_steps is None else trained["env_steps"] + env_steps)


def parse_setting(text: str) -> tuple[str, object]:
    """One `KEY=VALUE` override (`train --set`, the studio's Settings): the value parsed as JSON when it can be
    (numbers, booleans, lists, mappings), else the plain string; dashes in KEY read as underscores."""
    key, sep, raw = text.partition("=")
    key = key.strip().replace("-", "_")
    if not sep or not key:
        raise UserError(f"a setting must be KEY=VALUE, got {text!r}")
    try:
        return key, json.loads(raw)
    except json.JSONDecodeError:
        return key, raw.strip()


def parse_settings(text: str) -> dict[str, object]:
    """`KEY=VALUE` settings, one per line (blank lines skipped), as parse_setting reads each."""
    settings: dict[str, object] = {}
    for line in text.splitlines():
        if line.strip():
            key, value = parse_setting(line.strip())
            if key in settings:
                raise UserError(f"setting {key!r} is given twice")
            settings[key] = value
    return settings


_HINTS = typing.get_type_hints(TrainConfig)
_OPTIONAL = {name for name, hint in _HINTS.items() if type(None) in typing.get_args(hint)}


def _alternatives(name: str) -> list:
    """The types field `name` may hold besides None: `float | None` -> [float], `float | dict[str, float] | None`
    -> [float, dict[str, float]], `int` -> [int]."""
    hint = _HINTS[name]
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        return [a for a in typing.get_args(hint) if a is not type(None)]
    return [hint]


def is_float_field(name: str) -> bool:
    """Whether TrainConfig field `name` holds a float (maybe also None or a mapping), so a sweep may draw it from a
    range: the type checks' own reading of the annotations."""
    return _alternatives(name)[0] is float


def _is_number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)
