"""The `smm-studio` command line: argument parsing only; the work happens in the modules it calls."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from smm_studio.common import UserError


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return value


def _override(text: str) -> tuple[str, object]:
    """--set key=value (parse_setting: the value parsed as JSON when it can be)."""
    from smm_studio.fmax.config import parse_setting

    try:
        return parse_setting(text)
    except UserError as exc:
        raise argparse.ArgumentTypeError(f"--set expects key=value, got {text!r}") from exc


TARGETS_DIR_HELP = ("a folder of your own target generators (*.py modules like those of `targets list`), listed "
                    "beside the packaged ones (default: $SMM_STUDIO_TARGETS_DIR)")


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line naming the problem, like every other input error (no usage block)
        self.exit(2, f"{self.prog}: error: {message}\n")


POLICY_HELP = ("the newest checkpoint's policy, or the best evaluation's (the task's own figure first where the env "
               "has a task, then the lowest kNN KL both ways; default: latest)")


def build_parser() -> argparse.ArgumentParser:
    from smm_studio.envs import ENV_NAMES
    from smm_studio.fmax.divergence_labels import DIVERGENCE_LABELS
    from smm_studio.fmax.config import DEFAULT_MINUTES
    from smm_studio.fmax.presets import PRESETS
    from smm_studio.runs.store import POLICIES

    parser = _Parser(prog="smm-studio", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    train = sub.add_parser("train", help="train a policy to match a target's state marginal",
                           epilog="SAC's update runs as compiled C++ where a C++ compiler is available (built once, "
                                  "cached in ~/.cache/smm-studio/kernels); SMM_STUDIO_KERNELS=0 runs the same update "
                                  "in plain torch calls.")
    train.add_argument("--env", choices=ENV_NAMES, default=None, help="environment (default: the target's env)")
    train.add_argument("--target", default=None,
                       help="scripted target name (see `targets list`) or a .npz file (default: the env's default "
                            "target; infinity without --env)")
    train.add_argument("--targets-dir", type=Path, default=None, help=TARGETS_DIR_HELP)
    train.add_argument("--divergence", default="rkl",
                       help="; ".join(f"{k}: {label}" for k, label in DIVERGENCE_LABELS.items()))
    train.add_argument("--preset", default="fast", choices=PRESETS, help="hyperparameter preset (default: fast)")
    train.add_argument("--seed", type=int, default=0, help="seeds torch, the envs and the scripted target")
    budget = train.add_mutually_exclusive_group()
    budget.add_argument("--minutes", type=_positive_float,
                        help=f"wall-clock budget (default without either budget: {DEFAULT_MINUTES:g} minutes)")
    budget.add_argument("--env-steps", type=_positive_int, help="env-step budget")
    train.add_argument("--run-dir", type=Path, help="run folder (default: a new folder under --runs-dir)")
    train.add_argument("--runs-dir", type=Path, default=Path("runs"), help="where new runs go (default: runs/)")
    train.add_argument("--resume", action="store_true",
                       help="continue the run in --run-dir from its last checkpoint: --minutes or --env-steps train "
                            "that much MORE from there (as on a new run, the budget counts from where the run is); "
                            "without them it finishes the run's own budget, and a run that has spent it is an error "
                            "(exit 2)")
    train.add_argument("--set", dest="overrides", type=_override, action="append", default=[], metavar="KEY=VALUE",
                       help="override any TrainConfig field, e.g. --set reward_scale=2 (repeatable)")
    train.add_argument("--no-progress", action="store_true", help="no progress bar (for logs)")

    evaluate = sub.add_parser("eval", help="roll out a trained policy and measure its match to the target")
    evaluate.add_argument("run_dir", type=Path, help="a run folder")
    evaluate.add_argument("--episodes", type=_positive_int, default=50)
    evaluate.add_argument("--deterministic", action="store_true", help="mean actions (default: stochastic rollouts)")
    evaluate.add_argument("--seed", type=int, default=12345,
                          help="seeds the evaluation episodes' starts and the policy's action noise")
    evaluate.add_argument("--draws", type=_positive_int, default=1,
                          help="independent draws of --episodes each, at seeds SEED, SEED+1, ...: every metric is "
                               "the mean over the draws, each draw's own listed too (one draw of 50 episodes is noisy)")
    evaluate.add_argument("--radius", type=_positive_float, default=None,
                          help="precision/recall radius (default: run's)")
    evaluate.add_argument("--json", action="store_true", help="print the metrics as one JSON object")
    evaluate.add_argument("--policy", choices=POLICIES, default="latest", help=POLICY_HELP)

    render = sub.add_parser("render", help="render a trained MuJoCo policy's rollouts to a video")
    render.add_argument("run_dir", type=Path, help="a run folder of a MuJoCo env")
    render.add_argument("--out", type=Path, required=True, help="output .mp4 or .gif")
    render.add_argument("--episodes", type=_positive_int, default=1)
    render.add_argument("--seed", type=int, default=0, help="episode e starts from reset(seed + e)")
    render.add_argument("--policy", choices=POLICIES, default="latest", help=POLICY_HELP)

    export = sub.add_parser("export", help="write a run's policy as an ONNX or TorchScript model that runs without "
                                           "smm-studio (RUN/export/ by default)",
                            epilog="The model maps the env's raw observations to the actions it takes (deterministic "
                                   "unless --stochastic: tanh of the policy's mean); MODEL.json beside it describes "
                                   "both. ONNX needs the export extra: pip install 'smm-studio[export]'.")
    export.add_argument("run_dir", type=Path, help="a run folder")
    export.add_argument("--format", choices=("onnx", "torchscript"), default="onnx", help="(default: onnx)")
    export.add_argument("--policy", choices=POLICIES, default="latest", help=POLICY_HELP)
    export.add_argument("--out", type=Path, default=None,
                        help="the model file, .onnx or .pt (default: RUN/export/policy-POLICY.onnx or .pt)")
    export.add_argument("--stochastic", action="store_true",
                        help="export the policy's own sampling, the policy whose state marginal was matched: the "
                             "model takes a second input, noise [batch, act_dim] of standard normal draws, and "
                             "returns tanh(mean + std * noise) (default: the deterministic tanh(mean))")
    export.add_argument("--episodes", type=_positive_int, default=None,
                        help="episodes of the exported policy evaluated into its metadata (default: the run's "
                             "eval_episodes)")
    export.add_argument("--seed", type=int, default=12345, help="seeds that evaluation's episodes, as eval --seed")

    targets = sub.add_parser("targets", help="list or generate scripted targets")
    target_commands = targets.add_subparsers(dest="targets_command", required=True)
    target_list = target_commands.add_parser("list", help="list the scripted targets")
    target_list.add_argument("--targets-dir", type=Path, default=None, help=TARGETS_DIR_HELP)
    make = target_commands.add_parser("make", help="write a scripted target to a .npz file")
    make.add_argument("name", help="a scripted target (see `targets list`)")
    make.add_argument("--targets-dir", type=Path, default=None, help=TARGETS_DIR_HELP)
    make.add_argument("--out", type=Path, required=True)
    make.add_argument("--n", type=_positive_int, default=None, help="sample count (default: the paper's)")
    make.add_argument("--seed", type=int, default=0, help="seed of the generator")

    runs = sub.add_parser("runs", help="list or compare the runs in a run store")
    run_commands = runs.add_subparsers(dest="runs_command", required=True)
    run_list = run_commands.add_parser("list", help="every run: env, target, divergence, state, env steps, latest "
                                                    "and best match")
    run_list.add_argument("--runs-dir", type=Path, default=Path("runs"), help="the run store (default: runs/)")
    compare = run_commands.add_parser("compare", help="a side-by-side table of runs' settings and latest metrics")
    compare.add_argument("runs", nargs="+", metavar="RUN", help="run folders, or run ids inside --runs-dir")
    compare.add_argument("--runs-dir", type=Path, default=Path("runs"), help="where run ids are looked up")

    serve = sub.add_parser("serve", help="start the browser studio")
    serve.add_argument("--host", default="127.0.0.1", help="interface to bind (default: loopback only)")
    serve.add_argument("--port", type=int, default=8080, help="(default: 8080; a busy port moves to the next free one)")
    serve.add_argument("--runs-dir", type=Path, default=Path("runs"), help="the run store (default: runs/)")
    serve.add_argument("--targets-dir", type=Path, default=Path("user_targets"),
                       help="your targets folder: saved targets and their sketch specs go there, and generator "
                            "modules (*.py) there are listed as scripted targets (default: user_targets/)")
    _add_sweep_parser(sub)
    return parser


def cmd_train(args) -> int:
    from smm_studio.api import progress_bar
    from smm_studio.fmax.adam import skip_dynamo_import
    from smm_studio.fmax.trainer import Trainer
    from smm_studio.launch import create_training_run
    from smm_studio.runs import Run
    from smm_studio.runs.checkpoint import checkpoint_paths

    skip_dynamo_import()  # this process never compiles
    more = {}  # an existing run's budget: that much more training from where it is (fmax.config.with_budget)
    if args.run_dir is not None and Run(args.run_dir).exists():
        run = Run(args.run_dir)
        if checkpoint_paths(run.checkpoints_dir) and not args.resume:
            raise UserError(f"run {str(run.path)!r} already has checkpoints; pass --resume to continue it")
        if args.overrides or args.target or args.env or args.targets_dir:
            raise UserError(f"--set, --target, --env and --targets-dir cannot change the existing run "
                            f"{str(run.path)!r}; only --minutes or --env-steps extend it")
        more = {"minutes": args.minutes, "env_steps": args.env_steps}
    else:
        if args.resume:
            raise UserError(f"--resume needs an existing run folder; {str(args.run_dir)!r} is not one")
        store, run_id = (args.run_dir.parent, args.run_dir.name) if args.run_dir is not None else (args.runs_dir, None)
        run = create_training_run(store, args.target, env=args.env, divergence=args.divergence, preset=args.preset,
                                  seed=args.seed, minutes=args.minutes, env_steps=args.env_steps,
                                  overrides=dict(args.overrides), run_id=run_id, targets_dir=args.targets_dir)
        reach = run.target().reach()
        if reach.worth_a_warning():
            print(f"warning: {reach.warning(run.config()['metric_radius'])}", file=sys.stderr)
    trainer = Trainer(run, resume=args.resume, **more)  # may still refuse a spent run: nothing printed yet
    trainer.on_progress = None if args.no_progress else progress_bar(trainer.config)
    print(f"run folder: {run.path}", file=sys.stderr)
    if trainer.agent.sac.bfloat16_layers and trainer.config.matmul_precision == "auto":
        print("SAC's wide hidden layers run in bfloat16 on this CPU, which multiplies it faster than float32 "
              "(--set matmul_precision=float32 keeps float32)", file=sys.stderr)
    if trainer.resumed_from is not None:
        print(f"resumed from {trainer.resumed_from.name} at {trainer.agent.counters['env_steps']} env steps",
              file=sys.stderr)
    row = trainer.train()
    if row:
        print(f"last evaluation at {row['env_steps']} env steps, {row['wall_s']:.0f} s: "
              f"precision {row['precision']:.3f}, recall {row['recall']:.3f} (radius {row['radius']}), "
              f"chamfer {row['chamfer']:.3f}", file=sys.stderr)
    return 0


def cmd_eval(args) -> int:
    import numpy as np

    from smm_studio.api import evaluate_agent
    from smm_studio.fmax.trainer import load_agent
    from smm_studio.plots import save_marginal_png
    from smm_studio.runs import Run
    from smm_studio.files import atomic_write_bytes, npz_bytes

    run = Run(args.run_dir)
    run.config()  # a clear error when this is not a run folder
    agent = load_agent(run.path, args.policy)
    target = run.target()
    metrics, rollouts = evaluate_agent(agent, target, args.episodes, args.deterministic, seed=args.seed,
                                       radius=args.radius, draws=args.draws)
    metrics = {"policy": args.policy} | metrics
    features = rollouts.reshape(-1, rollouts.shape[-1])
    atomic_write_bytes(run.eval_dir / "states.npz",
                       npz_bytes(features=features, feature_names=np.array(target.feature_names)))
    atomic_write_bytes(run.eval_dir / "metrics.json", json.dumps(metrics, indent=1).encode())
    png = save_marginal_png(run.eval_dir / "marginal.png", target.samples, features, target.feature_names,
                            title=f"{run.run_id}: precision {metrics['precision']:.2f}, recall {metrics['recall']:.2f}")
    if args.json:
        print(json.dumps(metrics))
    else:
        per_draw = metrics.pop("per_draw", None)
        shares, weights = metrics.pop("stroke_shares", None), metrics.pop("stroke_weights", None)
        for key, value in metrics.items():
            if not isinstance(value, float):
                print(f"{key:>18}: {value}")
            elif per_draw and key != "radius":
                print(f"{key:>18}: {value:.4f}  (draws: {', '.join(f'{draw[key]:.4f}' for draw in per_draw)})")
            else:
                print(f"{key:>18}: {value:.4f}")
        if shares is not None:
            print(f"{'stroke shares':>18}: the policy's on the drawing / the drawing's")
            for name, share in shares.items():
                print(f"{name:>18}: {share:.4f} / {weights[name]:.4f}")
        print(f"states: {run.eval_dir / 'states.npz'}\nplot:   {png}")
    return 0


def cmd_render(args) -> int:
    from smm_studio.fmax.trainer import load_agent
    from smm_studio.render import render_rollouts
    from smm_studio.runs import Run

    if args.out.suffix.lower() not in (".mp4", ".gif"):
        raise UserError(f"--out must end in .mp4 or .gif, got {args.out.name!r}")
    run = Run(args.run_dir)
    config = run.config()
    agent = load_agent(run.path, args.policy)
    out = render_rollouts(config["env"], config["horizon"], agent.act, run.target().samples, args.out,
                          episodes=args.episodes, seed=args.seed)
    print(out)
    return 0


def cmd_export(args) -> int:
    from smm_studio.api import FMax

    path = FMax.load(args.run_dir, args.policy).export(args.out, format=args.format, stochastic=args.stochastic,
                                                        episodes=args.episodes, seed=args.seed)
    metadata = json.loads(path.with_suffix(".json").read_text())
    e = metadata["evaluation"]
    print(f"wrote {path} ({path.stat().st_size / 1024:.0f} KiB) and {path.with_suffix('.json').name}: "
          f"{metadata['env']} policy at {metadata['env_steps']:,} env steps, {metadata['output']['head']}; over "
          f"{e['episodes']} episodes: precision {e['precision']:.3f}, recall {e['recall']:.3f}")
    return 0


def cmd_targets(args) -> int:
    from smm_studio.common import data_dir
    from smm_studio.targets import make_scripted, scripted_targets

    if args.targets_command == "list":
        packaged = data_dir("targets")
        for name, info in scripted_targets(args.targets_dir).items():
            mine = "" if info["path"].parent == packaged else f" [{info['path']}]"
            print(f"{name:<18} env={info['env']:<12} horizon={info['horizon']:<4} n={info['default_n']:<6} "
                  f"{info['description']}{mine}")
        return 0
    target = make_scripted(args.name, n=args.n, seed=args.seed, targets_dir=args.targets_dir)
    if args.out.suffix != ".npz":
        raise UserError(f"--out must end in .npz, got {args.out.name!r}")
    target.save(args.out)
    print(f"wrote {args.out}: {len(target.samples)} samples of {', '.join(target.feature_names)} for {target.env}")
    return 0


def _table(header: list[str], rows: list[list[str]]) -> str:
    widths = [max(len(str(cell)) for cell in column) for column in zip(header, *rows)]
    lines = [header, ["-" * w for w in widths], *rows]
    return "\n".join("  ".join(str(cell).ljust(w) for cell, w in zip(line, widths)).rstrip() for line in lines)


def _pair(first, second) -> str:
    """Two figures as "0.812/0.640" (precision/recall, mass TV/floor); "-" where there are none."""
    return "-" if first is None else f"{first:.3f}/{second:.3f}"


def cmd_runs(args) -> int:
    from smm_studio.runs import Run, RunStore

    if args.runs_command == "list":
        summaries = RunStore(args.runs_dir).summaries()
        if not summaries:
            print(f"no runs in {args.runs_dir}")
            return 0
        rows = []
        for s in summaries:
            last, best = s.last_metrics or {}, s.best or {}
            rows.append([s.run_id, s.env, s.target, s.divergence, s.state, f"{s.env_steps:,}",
                         _pair(last.get("precision"), last.get("recall")),
                         _pair(best.get("precision"), best.get("recall"))
                         + (f" @{best['env_steps']:,}" if best else ""),
                         _pair(last.get("mass_tv"), last.get("mass_tv_floor"))])
        print(_table(["run", "env", "target", "divergence", "state", "env steps", "latest P/R", "best P/R",
                      "mass TV/floor"], rows))
        return 0
    runs = []
    for name in args.runs:
        path = Path(name)
        run = Run(path if path.is_dir() or os.sep in name else args.runs_dir / name)
        run.config()  # a clear error when it is not a run folder
        runs.append(run)
    configs = [run.config() for run in runs]
    lasts = [run.last_metrics() or {} for run in runs]
    bests = [run.summary().best or {} for run in runs]
    settings = ["env", "target_name", "divergence", "preset", "seed", "horizon", "minutes", "env_steps"]
    # Settings that differ between the runs come next (what makes them differ), then the metrics.
    differing = sorted(k for k in set().union(*configs) - set(settings)
                       if len({json.dumps(c.get(k), sort_keys=True) for c in configs}) > 1)
    metric_keys = [k for k in dict.fromkeys(k for last in lasts for k in last)
                   if all(isinstance(last.get(k, 0), (int, float)) for last in lasts)]
    rows = [[("budget " + k) if k in ("minutes", "env_steps") else k, *(_value_text(c.get(k)) for c in configs)]
            for k in settings + differing]
    rows.append(["state", *(run.status().get("state", "created") for run in runs)])
    rows += [[f"latest {k}", *(_value_text(last.get(k)) for last in lasts)] for k in metric_keys]
    rows += [[f"best {k}", *(_value_text(best.get(k)) for best in bests)] for k in ("precision", "recall", "env_steps")]
    print(_table(["", *(run.run_id for run in runs)], rows))
    return 0


def _value_text(value) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, int) and not isinstance(value, bool):
        return f"{value:,}"
    return str(value)


def cmd_serve(args) -> int:
    from smm_studio.studio.app import serve
    from smm_studio.targets import TARGETS_DIR_ENV

    if args.targets_dir.is_dir():  # the studio lists the generators there (a new folder has none yet)
        os.environ[TARGETS_DIR_ENV] = str(args.targets_dir.resolve())

    serve(host=args.host, port=args.port, runs_dir=args.runs_dir, targets_dir=args.targets_dir)
    return 0


def _add_sweep_parser(sub) -> None:
    from smm_studio.envs import ENV_NAMES
    from smm_studio.fmax.config import DEFAULT_MINUTES
    from smm_studio.fmax.presets import PRESETS

    sweep = sub.add_parser("sweep", help="many runs from one command (grids or a TOML search space) on Ray Tune",
                           epilog="Every trial is a run folder under RUNS_DIR/sweeps/NAME/; results.csv, results.md "
                                  "and score.png go beside them. The TOML spec and running on a cluster: "
                                  "docs/sweeps.md (the documentation's Sweeps and clusters page).")
    sweep.add_argument("spec", nargs="?", type=Path, help="a TOML sweep spec (instead of the grid flags)")
    sweep.add_argument("--env", choices=ENV_NAMES, default=None, help="environment (default: the first target's)")
    sweep.add_argument("--target", nargs="+", default=None, help="targets (a grid)")
    sweep.add_argument("--divergence", nargs="+", default=None, help="divergences (a grid; default: rkl)")
    sweep.add_argument("--seed", nargs="+", type=int, default=None, help="seeds (a grid; default: 0)")
    sweep.add_argument("--preset", choices=PRESETS, default=None, help="hyperparameter preset (default: fast)")
    budget = sweep.add_mutually_exclusive_group()
    budget.add_argument("--minutes", type=_positive_float,
                        help=f"wall-clock budget of each trial (default: {DEFAULT_MINUTES:g})")
    budget.add_argument("--env-steps", type=_positive_int, help="env-step budget of each trial")
    sweep.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=V1,V2,...",
                       help="a grid over any TrainConfig field (repeatable)")
    sweep.add_argument("--samples", type=_positive_int, default=None,
                       help="repeat the grid / draw the distributions this many times (default: 1)")
    sweep.add_argument("--max-concurrent", type=_positive_int, default=None,
                       help="at most this many trials at once (default: one per free core)")
    sweep.add_argument("--name", default=None, help="sweep name (default: <time>-<env>)")
    sweep.add_argument("--runs-dir", type=Path, default=Path("runs"), help="the run store (default: runs/)")
    sweep.add_argument("--address", default=None, metavar="auto|HOST:PORT",
                       help="join a running Ray cluster (default: a local Ray, one trial per core)")
    sweep.add_argument("--storage", default=None, metavar="PATH_OR_URL",
                       help="where Tune keeps its state (shared storage on a cluster; default: the sweep folder)")
    action = sweep.add_mutually_exclusive_group()
    action.add_argument("--resume", metavar="NAME", default=None, help="continue an interrupted sweep")
    action.add_argument("--show", metavar="NAME", default=None, help="print a sweep's results, best first")


def cmd_sweep(args) -> int:
    import time

    from smm_studio.sweeps.results import results_table, sweep_dir, table_text
    from smm_studio.sweeps.spec import SweepSpec, load_spec_file, spec_from_flags, validate

    grid_flags = [f for f in ("target", "divergence", "seed", "env", "preset", "minutes", "env_steps")
                  if getattr(args, f) is not None] + (["set"] if args.sets else [])
    if args.show or args.resume:
        if args.spec or grid_flags:
            raise UserError(f"--{'show' if args.show else 'resume'} takes a sweep name only, not "
                            f"{'a spec' if args.spec else '--' + grid_flags[0].replace('_', '-')}")
        path = sweep_dir(args.runs_dir, args.show or args.resume)
        if args.show:
            spec, rows = results_table(path)
            print(table_text(rows))
            return 0
        from smm_studio.sweeps.results import read_sweep
        from smm_studio.sweeps.tune_run import check_not_running, run_sweep

        spec = SweepSpec.from_json(read_sweep(path)["spec"])
        check_not_running(path)
        rows = run_sweep(spec, path, address=args.address, resume=True)
    else:
        if args.spec is not None:
            if grid_flags:
                raise UserError(f"--{grid_flags[0].replace('_', '-')} cannot be combined with a spec file; "
                                f"put it in {args.spec.name}")
            spec = load_spec_file(args.spec)
        else:
            if not args.target:
                raise UserError("give a TOML spec or at least --target")
            spec = spec_from_flags(args.env, args.target, args.divergence or ["rkl"], args.seed or [0],
                                   args.preset or "fast", args.minutes, args.env_steps, args.sets, None, 1, None)
        spec.name = args.name or spec.name or f"{time.strftime('%Y%m%d-%H%M%S')}-{spec.env}"
        spec.samples = args.samples or spec.samples
        spec.max_concurrent = args.max_concurrent or spec.max_concurrent
        validate(spec)
        from smm_studio.sweeps.tune_run import check_address, import_tune, run_sweep

        import_tune()  # before anything is written: without Ray, say what to install
        if args.address:
            check_address(args.address)
        path = sweep_dir(args.runs_dir, spec.name)
        print(f"sweep {spec.name}: {spec.trial_count()} trial(s) in {path}", file=sys.stderr)
        rows = run_sweep(spec, path, address=args.address, storage=args.storage)
    print(table_text(rows))
    print(f"results: {path / 'results.md'}, {path / 'results.csv'}, {path / 'score.png'}", file=sys.stderr)
    return 0


COMMANDS = {"train": cmd_train, "eval": cmd_eval, "render": cmd_render, "export": cmd_export, "targets": cmd_targets,
            "runs": cmd_runs, "serve": cmd_serve, "sweep": cmd_sweep}


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return COMMANDS[args.command](args)
    except UserError as exc:
        print(f"smm-studio {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
