"""What a sweep runs: a search space over TrainConfig fields, from command-line grids or a TOML spec, validated in
full before anything starts. Nothing here imports Ray.

A TOML spec:

    name = "lr-scan"                 # optional; the CLI's --name wins
    # env = NAME                     # optional: an env of smm_studio.envs (default: envs.DEFAULT_ENV)
    preset = "fast"
    env_steps = 200000               # or minutes = 3 (the budget of every trial)
    samples = 4                      # Tune's num_samples: the grid is repeated, distributions re-sampled
    scheduler = "asha"               # optional early stopping, time attribute env steps
    metric = "score"                 # the match score (metrics.match_score), or a task metric of the env
    [asha]                           # optional: grace_period, reduction_factor, max_t (env steps)
    grace_period = 20000
    [params]
    target = ["infinity", "spiral"]  # a list: a grid
    seed = {grid = [0, 1, 2]}
    lr = {log_uniform = [1e-4, 1e-2]}
    reward_scale = {uniform = [0.5, 2.0]}
    temperature = {choice = [1.0, 2.0]}
    gamma = 0.9                      # a plain value: fixed
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

from smm_studio.common import UserError
from smm_studio.envs import task_modes
from smm_studio.fmax.config import DEFAULT_MINUTES, TrainConfig, is_float_field
from smm_studio.fmax.presets import PRESETS
from smm_studio.targets import Target, load_target

KINDS = ("grid", "choice", "uniform", "log_uniform")
# Fields a spec may not set: the env and preset are one per sweep, the target goes by its own key.
RESERVED = {"env": "env", "preset": "preset", "target_name": "target"}
TOP_LEVEL = {"name", "env", "preset", "minutes", "env_steps", "samples", "scheduler", "metric", "asha",
             "max_concurrent", "max_failures", "params"}
ASHA_KEYS = {"grace_period", "reduction_factor", "max_t"}
# Metric -> mode; the match score for every env, and the env's task measures (envs.task_modes).
METRICS = {"score": "max"}
# Validating every combination of discrete values is cheap (no env is built) but bounded.
MAX_COMBINATIONS_CHECKED = 4096


@dataclass
class Domain:
    """One swept field: a grid (every value), a choice (one sampled value), or a uniform / log-uniform range."""

    kind: str
    values: list

    def candidates(self) -> list:
        """Values a trial may take that validation checks: every listed value, or a range's two ends."""
        return list(self.values)

    def to_json(self) -> dict:
        return {self.kind: list(self.values)}


@dataclass
class SweepSpec:
    env: str
    preset: str = "fast"
    fixed: dict = field(default_factory=dict)
    """TrainConfig fields (and "target") every trial shares, the budget included."""
    params: dict[str, Domain] = field(default_factory=dict)
    """Swept fields: at least one grid value or sampled value each."""
    samples: int = 1
    scheduler: str | None = None
    asha: dict = field(default_factory=dict)
    metric: str = "score"
    max_concurrent: int | None = None
    max_failures: int = 3
    name: str | None = None

    @property
    def mode(self) -> str:
        return {**METRICS, **task_modes(self.env)}[self.metric]

    def to_json(self) -> dict:
        return {"env": self.env, "preset": self.preset, "fixed": self.fixed,
                "params": {k: d.to_json() for k, d in self.params.items()}, "samples": self.samples,
                "scheduler": self.scheduler, "asha": self.asha, "metric": self.metric,
                "max_concurrent": self.max_concurrent, "max_failures": self.max_failures, "name": self.name}

    @classmethod
    def from_json(cls, data: dict) -> "SweepSpec":
        data = dict(data)
        data["params"] = {k: _domain(k, v) for k, v in data["params"].items()}
        return cls(**data)

    def trial_count(self) -> int:
        grid = math.prod(len(d.values) for d in self.params.values() if d.kind == "grid")
        return grid * self.samples

    def asha_max_t(self) -> int:
        return int(self.asha.get("max_t") or self.fixed["env_steps"])


_TRAIN_FIELDS = {f.name: f for f in dataclasses.fields(TrainConfig)}
def _check_key(key: str, where: str) -> None:
    if key in RESERVED:
        raise UserError(f"{where}: {key!r} cannot be swept; set it with {RESERVED[key]!r} at the top level"
                        if key != "target_name" else f"{where}: use 'target', not 'target_name'")
    if key != "target" and key not in _TRAIN_FIELDS:
        raise UserError(f"{where}: unknown field {key!r} (not a TrainConfig field)")


def _domain(key: str, raw) -> Domain:
    """A params entry as a Domain: a list is a grid, a one-key table names the kind, anything else is fixed."""
    where = f"params.{key}"
    if isinstance(raw, list):
        raw = {"grid": raw}
    if not isinstance(raw, dict):
        return Domain("grid", [raw])
    if len(raw) != 1 or next(iter(raw)) not in KINDS:
        raise UserError(f"{where}: expected a value, a list, or one of {{{', '.join(k + ' = [...]' for k in KINDS)}}}, "
                        f"got {json.dumps(raw)}")
    kind, values = next(iter(raw.items()))
    if not isinstance(values, list) or not values:
        raise UserError(f"{where}: {kind} needs a non-empty list of values")
    if kind in ("uniform", "log_uniform"):
        if key == "target" or not is_float_field(key):
            raise UserError(f"{where}: {kind} needs a float field; {key!r} is not one (use grid or choice)")
        if len(values) != 2 or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
            raise UserError(f"{where}: {kind} needs [low, high], two numbers, got {values!r}")
        low, high = map(float, values)
        if not low < high:
            raise UserError(f"{where}: {kind} needs low < high, got {values!r}")
        if kind == "log_uniform" and low <= 0:
            raise UserError(f"{where}: log_uniform needs low > 0, got {low:g}")
        values = [low, high]
    return Domain(kind, values)


def _positive_int(value, where: str) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or value < 1:
        raise UserError(f"{where} must be an integer >= 1, got {value!r}")
    return value


def spec_from_dict(data: dict, where: str = "spec") -> SweepSpec:
    """A SweepSpec from a parsed TOML table (or the CLI's flags in the same shape); validated by `validate`."""
    unknown = sorted(set(data) - TOP_LEVEL)
    if unknown:
        hint = " (put TrainConfig fields under [params])" if unknown[0] in _TRAIN_FIELDS else ""
        raise UserError(f"{where}: unknown key {unknown[0]!r}{hint}")
    params_raw = data.get("params", {})
    if not isinstance(params_raw, dict):
        raise UserError(f"{where}: params must be a table")
    env = data.get("env", TrainConfig.env)
    preset = data.get("preset", "fast")
    if preset not in PRESETS:
        raise UserError(f"{where}: unknown preset {preset!r}; choose one of: {', '.join(PRESETS)}")
    fixed, params = {}, {}
    for key, raw in params_raw.items():
        _check_key(key, where)
        domain = _domain(key, raw)
        if domain.kind == "grid" and len(domain.values) == 1:
            fixed[key] = domain.values[0]
        else:
            params[key] = domain
    for key in ("minutes", "env_steps"):
        if data.get(key) is not None:
            fixed[key] = data[key]
    if fixed.get("minutes") is None and fixed.get("env_steps") is None and not {"minutes", "env_steps"} & set(params):
        raise UserError(f"{where}: set a budget for every trial: minutes = M or env_steps = N")
    if "target" not in params and "target" not in fixed:
        if env != TrainConfig.env:
            raise UserError(f"{where}: set a target (params.target) for env {env!r}")
        fixed["target"] = TrainConfig.target_name
    scheduler = data.get("scheduler")
    if scheduler not in (None, "asha", "none"):
        raise UserError(f"{where}: scheduler must be \"asha\" or absent, got {scheduler!r}")
    scheduler = None if scheduler == "none" else scheduler
    asha = data.get("asha", {})
    if not isinstance(asha, dict) or set(asha) - ASHA_KEYS:
        raise UserError(f"{where}: [asha] takes only {', '.join(sorted(ASHA_KEYS))}")
    for key, value in asha.items():
        _positive_int(value, f"{where}: asha.{key}")
    if asha and scheduler != "asha":
        raise UserError(f"{where}: [asha] settings need scheduler = \"asha\"")
    metric = data.get("metric", "score")
    modes = {**METRICS, **task_modes(env)}
    if metric not in modes:
        raise UserError(f"{where}: metric {metric!r} is not one of {', '.join(modes)} (env {env!r})")
    max_concurrent = data.get("max_concurrent")
    return SweepSpec(env=env, preset=preset, fixed=fixed, params=params,
                     samples=_positive_int(data.get("samples", 1), f"{where}: samples"),
                     scheduler=scheduler, asha=asha, metric=metric,
                     max_concurrent=None if max_concurrent is None else _positive_int(max_concurrent,
                                                                                      f"{where}: max_concurrent"),
                     max_failures=_positive_int(data.get("max_failures", 3), f"{where}: max_failures"),
                     name=data.get("name"))


def parse_values(text: str) -> list:
    """The values of `--set KEY=V1,V2,...`: JSON when the whole list parses (so [64,64],[128,128] is two lists),
    else comma-separated, each JSON or a plain string."""
    try:
        values = json.loads(f"[{text}]")
    except json.JSONDecodeError:
        values = []
        for part in text.split(","):
            try:
                values.append(json.loads(part))
            except json.JSONDecodeError:
                values.append(part)
    return values


def spec_from_flags(env: str | None, targets: list[str], divergences: list[str], seeds: list[int], preset: str,
                    minutes: float | None, env_steps: int | None, sets: list[str], name: str | None,
                    samples: int, max_concurrent: int | None) -> SweepSpec:
    """The grid of `smm-studio sweep --target ... --divergence ... --seed ... --set KEY=V1,V2`."""
    params: dict = {"target": list(targets), "divergence": list(divergences), "seed": list(seeds)}
    for item in sets:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise UserError(f"--set expects KEY=V1,V2,..., got {item!r}")
        key = key.replace("-", "_")
        if key in params:
            raise UserError(f"--set {key}=...: use --{key}")
        params[key] = parse_values(raw)
    if env is None:  # the env of the first target, as `train` does
        env = load_target(targets[0]).env
    if minutes is None and env_steps is None:
        minutes = DEFAULT_MINUTES
    spec = spec_from_dict({"env": env, "preset": preset, "minutes": minutes, "env_steps": env_steps,
                           "params": params, "name": name, "samples": samples, "max_concurrent": max_concurrent},
                          where="--set")
    resolve_target_files(spec, Path.cwd())
    return spec


def load_spec_file(path: Path) -> SweepSpec:
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib
    try:
        data = tomllib.loads(Path(path).read_text())
    except OSError as exc:
        raise UserError(f"cannot read sweep spec {str(path)!r}: {exc.strerror}") from None
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise UserError(f"{Path(path).name}: invalid TOML: {exc}") from None
    spec = spec_from_dict(data, where=Path(path).name)
    resolve_target_files(spec, Path(path).parent)
    return spec


def resolve_target_files(spec: SweepSpec, base: Path) -> None:
    """Target files as absolute paths (relative to `base`): Ray's workers run in folders of their own."""
    def resolve(value):
        return str((base / value).resolve()) if isinstance(value, str) and value.endswith(".npz") else value

    if "target" in spec.params:
        spec.params["target"].values = [resolve(v) for v in spec.params["target"].values]
    else:
        spec.fixed["target"] = resolve(spec.fixed["target"])


def trial_arguments(spec: SweepSpec, params: dict) -> dict:
    """`create_training_run`'s arguments for one trial (`params`: the sampled values of the swept fields)."""
    fields = {**spec.fixed, **params}
    args = {"target": fields.pop("target"), "env": spec.env, "preset": spec.preset}
    if not isinstance(args["target"], str):
        raise UserError(f"target must be a name or a .npz path, got {args['target']!r}")
    seed = fields.get("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool):
        raise UserError(f"seed must be an integer, got {seed!r}")
    for key in ("divergence", "seed", "minutes", "env_steps"):
        if key in fields:
            args[key] = fields.pop(key)
    return args | {"overrides": fields}


def trial_config(spec: SweepSpec, params: dict, targets: dict | None = None) -> tuple[TrainConfig, Target]:
    """The validated TrainConfig and the target one trial's run would get, without writing it. `targets` caches
    loaded targets by (name, seed) across calls."""
    from smm_studio.launch import training_config

    args = trial_arguments(spec, params)
    if targets is not None:
        key = (args["target"], args.get("seed", 0))
        if key not in targets:
            targets[key] = load_target(key[0], env=spec.env, seed=key[1])
        args["target"] = targets[key]
    return training_config(**args)


def validate(spec: SweepSpec) -> None:
    """Fail with one line naming the problem before anything starts: every field, type and value a trial can get,
    alone and (up to MAX_COMBINATIONS_CHECKED) combined."""
    from smm_studio.envs import ENV_NAMES

    if spec.env not in ENV_NAMES:
        raise UserError(f"unknown env {spec.env!r}; choose one of: {', '.join(ENV_NAMES)}")
    if spec.name is not None:
        sweep_name(spec.name)
    targets: dict = {}
    # Each value alone first (so the message names it), the other swept fields at their preset values.
    base = {"target": spec.params["target"].values[0]} if "target" in spec.params else {}
    for key, domain in spec.params.items():
        for value in domain.candidates():
            try:
                trial_config(spec, {**base, key: value}, targets)
            except UserError as exc:
                raise UserError(f"params.{key} = {json.dumps(value)}: {exc}") from None
    if not spec.params:
        trial_config(spec, {}, targets)
    combos = list(itertools.islice(itertools.product(*(d.candidates() for d in spec.params.values())),
                                   MAX_COMBINATIONS_CHECKED))
    for combo in combos:
        params = dict(zip(spec.params, combo))
        try:
            trial_config(spec, params, targets)
        except UserError as exc:
            raise UserError(f"params {json.dumps(params)}: {exc}") from None
    if spec.scheduler == "asha":
        budget_fixed = spec.fixed.get("env_steps") is not None
        if not budget_fixed and not spec.asha.get("max_t"):
            raise UserError("scheduler \"asha\" needs [asha] max_t (env steps) when trials have no fixed env_steps")


def sweep_name(name: str) -> str:
    from smm_studio.runs.store import safe_name

    return safe_name(name, "sweep name")


def _label(value) -> str:
    if isinstance(value, float):
        return f"{value:.3g}"
    if isinstance(value, str) and value.endswith(".npz"):
        return Path(value).stem
    return str(value) if not isinstance(value, list) else "x".join(map(str, value))


def trial_name(index: int, params: dict, spec: SweepSpec) -> str:
    """A trial's run-folder name: its index, then the values of the swept fields (numbers after their field)."""
    parts = [f"{index:03d}"]
    for key in spec.params:
        value = params[key]
        parts.append(_label(value) if isinstance(value, str) else f"{key.replace('_', '')}{_label(value)}")
    name = re.sub(r"[^A-Za-z0-9._-]", "_", "-".join(parts))
    return name[:100]
