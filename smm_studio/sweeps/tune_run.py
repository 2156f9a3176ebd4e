"""Ray Tune underneath a sweep: the search space, the scheduler, retries and resuming are Tune's; each trial is
one ordinary run folder trained in the Tune worker's process, reporting every evaluation to Tune as it happens."""

from __future__ import annotations

import os
import socket
import sys
import time
from pathlib import Path

from smm_studio.common import UserError
from smm_studio.metrics import match_score
from smm_studio.sweeps.results import finish_attempt, read_sweep, record_attempt, write_results, write_sweep
from smm_studio.sweeps.spec import SweepSpec, trial_arguments, trial_name

RAY_REQUIREMENT = "ray[tune]==2.61.0"
TUNE_DIR = "tune"


def import_tune():
    """ray.tune, or a UserError saying what to install."""
    try:
        from ray import tune
    except ImportError:
        raise UserError(f"sweeps need Ray Tune: pip install '{RAY_REQUIREMENT}' "
                        f"(or pip install -e '.[sweep]')") from None
    return tune


def _node_label() -> str:
    import ray

    node_id = ray.get_runtime_context().get_node_id()
    return f"{socket.gethostname()}:{node_id[:8]}"


def report_row(run, row: dict) -> dict:
    """What Tune receives for one evaluation: its match metrics, the match score and, for MuJoCo tasks, the task
    metrics of the evaluation's rollouts."""
    from smm_studio.envs import task_metrics, task_of

    metrics = {k: v for k, v in row.items() if isinstance(v, (int, float))}
    metrics["score"] = match_score(row)
    config = run.config()
    if task_of(config["env"]) is not None:
        marginal = run.latest_marginal()
        if marginal is not None:
            metrics |= task_metrics(config["env"], marginal["rollouts"])
    return metrics


def run_trial(params: dict, spec_json: dict, sweep_path: str) -> None:
    """Tune's trainable: train (or continue) this trial's run folder, reporting each evaluation."""
    from ray import tune

    from smm_studio.fmax.adam import skip_dynamo_import
    from smm_studio.fmax.trainer import BudgetSpentError, Trainer
    from smm_studio.launch import create_training_run
    from smm_studio.runs import Run, RunStore

    skip_dynamo_import()  # a trial's process never compiles
    spec = SweepSpec.from_json(spec_json)
    index = int(tune.get_context().get_trial_id().rsplit("_", 1)[-1])
    run = Run(Path(sweep_path) / trial_name(index, params, spec))
    resume = run.exists()  # a retry after a crash, or the trial of a resumed sweep: continue the run folder
    if not resume:  # made the way every run is made
        run = create_training_run(RunStore(run.path.parent), run_id=run.path.name, **trial_arguments(spec, params))
    try:
        trainer = Trainer(run, resume=resume)
    except BudgetSpentError:  # finished before (Tune had not saved that when its driver died): report, no training
        last = run.last_metrics()
        if last is not None:
            tune.report(report_row(run, last))
        return
    record_attempt(run, index, params, {"node": _node_label(), "pid": os.getpid(), "started": time.time(),
                                        "resumed_from_env_steps": trainer.agent.counters["env_steps"]
                                        if trainer.resumed_from else None})
    reported = []

    def on_progress(counters: dict, row: dict | None) -> None:
        if row is None or (reported and reported[-1] is row):
            return
        reported.append(row)
        try:
            tune.report(report_row(run, row))
        except SystemExit:  # Tune stopping the trial (ASHA): checkpoint and stop like SIGTERM would
            trainer.request_stop()

    trainer.on_progress = on_progress
    finish_attempt(run, training_at=time.time())  # the first env step follows at once
    last = trainer.train()
    finish_attempt(run, ended=time.time(), state=run.status().get("state"))
    if not trainer.stop_requested:
        final = last if last is not None and (not reported or reported[-1] is not last) else None
        if final is None and not reported:  # nothing new this attempt (its budget was already spent)
            final = run.last_metrics()
        if final is not None:
            tune.report(report_row(run, final))


def check_not_running(path: Path) -> None:
    """Refuse to resume while a trial of the sweep still trains (two processes must never share a run folder)."""
    from smm_studio.sweeps.results import trial_runs

    for run in trial_runs(path):
        status = run.status()
        if status["state"] == "running":
            raise UserError(f"trial {run.run_id} of sweep {Path(path).name!r} is still running (pid "
                            f"{status.get('pid')}); wait for it or stop it before --resume")


def _scheduler(spec: SweepSpec):
    if spec.scheduler != "asha":
        return None
    from ray.tune.schedulers import ASHAScheduler

    return ASHAScheduler(time_attr="env_steps", max_t=spec.asha_max_t(),
                         grace_period=spec.asha.get("grace_period", max(1, spec.asha_max_t() // 16)),
                         reduction_factor=spec.asha.get("reduction_factor", 2))


def _param_space(spec: SweepSpec) -> dict:
    tune = import_tune()
    make = {"grid": tune.grid_search, "choice": tune.choice,
            "uniform": lambda v: tune.uniform(*v), "log_uniform": lambda v: tune.loguniform(*v)}
    return {key: make[d.kind](list(d.values)) for key, d in spec.params.items()}


def check_address(address: str) -> None:
    """A HOST:PORT that nothing answers fails at once (Ray itself would retry for minutes)."""
    if address == "auto":
        return
    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit():
        raise UserError(f"--address must be auto or HOST:PORT, got {address!r}")
    try:
        socket.create_connection((host, int(port)), timeout=5).close()
    except OSError as exc:
        raise UserError(f"no Ray head answers at {address} ({exc.strerror or exc}); "
                        f"start one with `ray start --head`") from None


def _init_ray(address: str | None) -> None:
    import ray

    if address:
        check_address(address)
        try:
            ray.init(address=address, log_to_driver=True)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise UserError(f"cannot join the Ray cluster at {address!r}: {exc}") from None
    else:  # a private local Ray, one trial per core ("local": never a cluster that `ray start` left running)
        ray.init(address="local", num_cpus=os.cpu_count(), include_dashboard=False, log_to_driver=True)


def experiment_path(path: Path, name: str, storage: str | None) -> str:
    return str(Path(path) / TUNE_DIR) if storage is None else storage.rstrip("/") + "/" + name


def run_sweep(spec: SweepSpec, path: Path, address: str | None = None, storage: str | None = None,
              resume: bool = False, callbacks: list | None = None) -> list[dict]:
    """Run (or, with resume, continue) the sweep whose folder is `path`; write and return its results. Uses the
    Ray this process is already connected to, if any (and then leaves it running); `callbacks`: Tune callbacks."""
    tune = import_tune()
    import ray

    path = Path(path).resolve()
    name = path.name
    # Tune saves its experiment state at most every 10 s by default; a driver killed in between would forget
    # trials that had finished (their run folders would then only be re-opened, not re-trained). The state is small.
    os.environ.setdefault("TUNE_GLOBAL_CHECKPOINT_S", "2")
    if resume:
        info = read_sweep(path)
        storage = info.get("storage")
        address = address or info.get("address")
    elif (path / "sweep.json").exists():
        raise UserError(f"sweep {name!r} already exists in {str(path.parent)!r}; "
                        f"continue it with --resume {name} or choose another --name")
    own_ray = not ray.is_initialized()
    if own_ray:
        _init_ray(address)  # before anything is written: an unreachable cluster leaves no sweep behind
    try:
        if not resume:
            path.mkdir(parents=True, exist_ok=True)
            write_sweep(path, spec, storage=storage, address=address,
                        started=time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()))
        trainable = tune.with_resources(
            tune.with_parameters(run_trial, spec_json=spec.to_json(), sweep_path=str(path)), {"cpu": 1})
        exp = experiment_path(path, name, storage)
        # A driver killed before Tune saved its state leaves nothing to restore: start again (trial folders are
        # reused, so finished trials do not train again).
        if resume and tune.Tuner.can_restore(exp):
            tuner = tune.Tuner.restore(exp, trainable, resume_unfinished=True, resume_errored=True)
        else:
            run_config = tune.RunConfig(
                name=TUNE_DIR if storage is None else name,
                storage_path=str(path) if storage is None else storage,
                failure_config=tune.FailureConfig(max_failures=spec.max_failures), verbose=1, callbacks=callbacks)
            tuner = tune.Tuner(trainable, param_space=_param_space(spec), run_config=run_config,
                               tune_config=tune.TuneConfig(metric="score" if spec.metric == "score" else spec.metric,
                                                           mode=spec.mode, num_samples=spec.samples,
                                                           scheduler=_scheduler(spec),
                                                           max_concurrent_trials=spec.max_concurrent,
                                                           # A trial after the first in a worker skips its
                                                           # imports (torch) and kernel loading.
                                                           reuse_actors=True))
        grid = tuner.fit()
        failed = [r for r in grid if r.error is not None]
        if failed:
            print(f"warning: {len(failed)} trial(s) failed after {spec.max_failures} retries", file=sys.stderr)
    finally:
        if own_ray:
            ray.shutdown()
    info = read_sweep(path)
    info.setdefault("drivers", []).append({"ended": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()),
                                        "resumed": resume, "address": address})
    write_sweep(path, spec, **{k: v for k, v in info.items() if k != "spec"})
    return write_results(path)
