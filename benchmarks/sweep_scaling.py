"""Sweep scaling on this machine: env steps/s of two trials at once (one per core) against one trial alone, and
Ray's overhead per trial (from Tune starting the trial to its first env step).

Both phases are real `smm-studio sweep` runs (point-mass infinity, rkl, the `fast` preset, an env-step budget) in
one local Ray. A trial's rate is its env steps over its trainer's own clock (collection, updates, evaluations; time
spent waiting for a core included); two concurrent trials' throughput is the sum of their rates. The overhead is
measured from Tune's on_trial_start callback (driver) to the moment the trial's trainer starts stepping (recorded in
its trial.json): actor process start, imports, building the envs and networks. The same start without Ray
(`python -m smm_studio train`: process start to its first env step) is printed beside it. Needs both cores free:

    python benchmarks/sweep_scaling.py [--env-steps 150000] [--json]
    python benchmarks/sweep_scaling.py --smoke           # seconds of training: checks that it runs
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TINY = dict(warmup_steps=960, eval_every_steps=960, initial_disc_updates=5, num_envs=8, steps_per_iter=480,
            sac_updates_per_iter=10)


def sweep_phase(root: Path, name: str, seeds: list[int], env_steps: int, smoke: bool) -> list[dict]:
    from ray import tune

    from smm_studio.runs import Run
    from smm_studio.sweeps.results import read_trial_info
    from smm_studio.sweeps.spec import spec_from_flags, validate
    from smm_studio.sweeps.tune_run import run_sweep

    sets = [f"{k}={v}" for k, v in TINY.items()] if smoke else []
    spec = spec_from_flags("point-mass", ["infinity"], ["rkl"], seeds, "fast", None, env_steps, sets, name, 1, None)
    validate(spec)
    starts: dict[int, float] = {}

    class TrialStarts(tune.Callback):
        def on_trial_start(self, iteration, trials, trial, **info):
            starts.setdefault(int(trial.trial_id.rsplit("_", 1)[-1]), time.time())

    path = root / "sweeps" / name
    rows = run_sweep(spec, path, callbacks=[TrialStarts()])
    out = []
    for row in rows:
        run = Run(path / row["trial"])
        info = read_trial_info(run)
        status = run.status()
        out.append({"trial": row["trial"], "env_steps": status["env_steps"], "wall_s": status["wall_s"],
                    "rate": status["env_steps"] / status["wall_s"],
                    "overhead_s": info["attempts"][0]["training_at"] - starts[info["index"]]})
    return out


def plain_start_s(root: Path, smoke: bool) -> float:
    """`python -m smm_studio train` without Ray: process start to its first env step (status.json says running)."""
    run_dir = root / "plain"
    sets = [a for k, v in TINY.items() for a in ("--set", f"{k}={v}")]
    start = time.time()
    proc = subprocess.Popen([sys.executable, "-m", "smm_studio", "train", "--target", "infinity", "--env-steps",
                             "2880", "--run-dir", str(run_dir), "--no-progress", *sets],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    first = None
    while proc.poll() is None or first is None:
        try:
            status = json.loads((run_dir / "status.json").read_text())
        except (OSError, json.JSONDecodeError):
            status = {}
        if status.get("state") in ("running", "finished"):
            first = first or status["updated"]
            if proc.poll() is not None:
                break
        elif proc.poll() is not None:
            raise RuntimeError("the plain training run failed")
        time.sleep(0.05)
    proc.wait()
    return first - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env-steps", type=int, default=150_000, help="budget of every trial")
    parser.add_argument("--smoke", action="store_true", help="a few thousand env steps: checks that it runs")
    parser.add_argument("--json", action="store_true", help="print the figures as one JSON object (last line)")
    args = parser.parse_args()
    env_steps = 2880 if args.smoke else args.env_steps

    import ray

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        ray.init(address="local", num_cpus=os.cpu_count(), include_dashboard=False, log_to_driver=False)
        try:
            alone = sweep_phase(root, "alone", [0], env_steps, args.smoke)
            together = sweep_phase(root, "together", [0, 1], env_steps, args.smoke)
        finally:
            ray.shutdown()
        plain = plain_start_s(root, args.smoke)
    rate_alone = alone[0]["rate"]
    rate_together = sum(t["rate"] for t in together)
    overheads = [t["overhead_s"] for t in alone + together]
    figures = {"cores": os.cpu_count(), "env_steps_per_trial": env_steps,
               "rate_alone": round(rate_alone), "rate_together": round(rate_together),
               "rates_together": [round(t["rate"]) for t in together],
               "scaling": round(rate_together / rate_alone, 3),
               "overhead_s": [round(o, 2) for o in overheads], "overhead_max_s": round(max(overheads), 2),
               "plain_start_s": round(plain, 2)}
    print(f"one trial alone: {rate_alone:,.0f} env steps/s; two at once: {rate_together:,.0f} env steps/s "
          f"({' + '.join(format(t['rate'], ',.0f') for t in together)}): {figures['scaling']:.2f}x (goal >= 1.7x)")
    print(f"Ray overhead per trial, Tune's trial start to its first env step: "
          f"{', '.join(f'{o:.1f}' for o in overheads)} s (goal < 5 s); without Ray, `smm-studio train` process "
          f"start to first env step: {plain:.1f} s")
    if args.json:
        print(json.dumps(figures))


if __name__ == "__main__":
    main()
