"""A sweep's results, read from its trials' run folders (the run store is the only record): one row per trial,
written as results.csv and results.md, plotted as score.png. Nothing here imports Ray.

runs/sweeps/<name>/
  sweep.json       the validated spec, where Tune keeps its state, when it started, each driver's end
  <trial>/         an ordinary run folder, plus trial.json: its index, parameters and attempts (node, pid, times)
  results.csv, results.md, score.png
  tune/            Ray Tune's experiment state (unless --storage put it elsewhere)
"""

from __future__ import annotations

import csv
import io
import json
import math
import time
from pathlib import Path

from smm_studio.common import UserError
from smm_studio.envs import evaluation_rank, task_metrics, task_of
from smm_studio.files import atomic_write_bytes, atomic_write_json
from smm_studio.metrics import match_score
from smm_studio.runs.store import Run, safe_name
from smm_studio.sweeps.spec import SweepSpec

SWEEP_FILE = "sweep.json"
TRIAL_FILE = "trial.json"


def sweeps_root(runs_dir: Path) -> Path:
    return Path(runs_dir) / "sweeps"


def sweep_dir(runs_dir: Path, name: str) -> Path:
    return sweeps_root(runs_dir) / safe_name(name, "sweep name")


def read_sweep(path: Path) -> dict:
    """sweep.json of a sweep folder; a clear error when the folder is not a sweep."""
    try:
        data = json.loads((Path(path) / SWEEP_FILE).read_text())
    except FileNotFoundError:
        raise UserError(f"no sweep at {str(path)!r} (no {SWEEP_FILE})") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise UserError(f"sweep file {str(Path(path) / SWEEP_FILE)!r} is unreadable: {exc}") from None
    if not isinstance(data, dict) or "spec" not in data:
        raise UserError(f"sweep file {str(Path(path) / SWEEP_FILE)!r} is not a sweep record")
    return data


def write_sweep(path: Path, spec: SweepSpec, **fields) -> None:
    atomic_write_json(Path(path) / SWEEP_FILE, {"spec": spec.to_json(), **fields})


def list_sweeps(runs_dir: Path) -> list[Path]:
    root = sweeps_root(runs_dir)
    if not root.is_dir():
        return []
    return sorted(p for p in root.iterdir() if (p / SWEEP_FILE).is_file())


def trial_runs(path: Path) -> list[Run]:
    return sorted((Run(p) for p in Path(path).iterdir() if (p / "config.json").is_file()), key=lambda r: r.run_id)


def read_trial_info(run: Run) -> dict:
    try:
        info = json.loads((run.path / TRIAL_FILE).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return {}
    return info if isinstance(info, dict) else {}


def record_attempt(run: Run, index: int, params: dict, attempt: dict) -> dict:
    """Append one attempt (a process that ran the trial) to its trial.json."""
    info = read_trial_info(run) or {"index": index, "params": params, "attempts": []}
    info["attempts"].append(attempt)
    atomic_write_json(run.path / TRIAL_FILE, info)
    return info


def finish_attempt(run: Run, **fields) -> None:
    info = read_trial_info(run)
    if info.get("attempts"):
        info["attempts"][-1].update(fields)
        atomic_write_json(run.path / TRIAL_FILE, info)


def trial_row(run: Run, spec: SweepSpec) -> dict:
    """One trial's row: its swept parameters, state, node, and final and best metrics."""
    config = run.config()
    info = read_trial_info(run)
    status = run.status()
    metrics = run.metrics()
    final = metrics[-1] if metrics else None
    best = max(metrics, key=lambda r: evaluation_rank(config["env"], r)) if metrics else None  # the run's kept one
    attempts = info.get("attempts", [])
    row = {"trial": run.run_id}
    for key in spec.params:
        row[key] = config.get("target_name") if key == "target" else config.get(key)
    row |= {
        "state": status.get("state", "created"),
        "node": attempts[-1].get("node", "") if attempts else "",
        "attempts": len(attempts),
        "env_steps": final["env_steps"] if final else int(status.get("env_steps", 0)),
        "wall_s": round(float(status.get("wall_s", 0.0))),
        "final_precision": final["precision"] if final else None,
        "final_recall": final["recall"] if final else None,
        "final_score": match_score(final) if final else None,
        "best_precision": best["precision"] if best else None,
        "best_recall": best["recall"] if best else None,
        "best_score": match_score(best) if best else None,
        "best_env_steps": best["env_steps"] if best else None,
        "kl_policy_target": final.get("kl_policy_target") if final else None,
        "kl_target_policy": final.get("kl_target_policy") if final else None,
    }
    marginal = run.latest_marginal() if task_of(config.get("env")) is not None else None
    if marginal is not None:
        row |= task_metrics(config["env"], marginal["rollouts"])
    return row


def sort_key(spec: SweepSpec):
    """Best first by the sweep's metric at each trial's final evaluation; trials without one last."""
    key = "final_score" if spec.metric == "score" else spec.metric
    sign = -1 if spec.mode == "max" else 1

    def k(row):
        value = row.get(key)
        return (1, 0.0) if value is None or (isinstance(value, float) and math.isnan(value)) else (0, sign * value)

    return k


def results_table(path: Path) -> tuple[SweepSpec, list[dict]]:
    """The sweep's spec and its trials' rows, best first."""
    spec = SweepSpec.from_json(read_sweep(path)["spec"])
    rows = []
    for run in trial_runs(path):
        try:
            rows.append(trial_row(run, spec))
        except (UserError, KeyError, TypeError, ValueError):
            continue  # a trial folder half-created when its process died: no row until it runs
    return spec, sorted(rows, key=sort_key(spec))


def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.3f}" if abs(value) < 1000 else f"{value:.0f}"
    if isinstance(value, (list, tuple)):
        return "x".join(map(str, value))
    return str(value)


def table_text(rows: list[dict], markdown: bool = False) -> str:
    if not rows:
        return "(no trials yet)\n"
    columns = list(dict.fromkeys(k for row in rows for k in row))
    cells = [[_cell(row.get(c)) for c in columns] for row in rows]
    if markdown:
        lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
        lines += ["| " + " | ".join(r) + " |" for r in cells]
        return "\n".join(lines) + "\n"
    widths = [max(len(c), *(len(r[i]) for r in cells)) for i, c in enumerate(columns)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(columns, widths))]
    lines += ["  ".join(v.ljust(w) for v, w in zip(r, widths)) for r in cells]
    return "\n".join(lines) + "\n"


def write_results(path: Path) -> list[dict]:
    """results.csv, results.md and score.png from the trials' run folders; returns the rows, best first."""
    path = Path(path)
    spec, rows = results_table(path)
    if rows:
        columns = list(dict.fromkeys(k for row in rows for k in row))
        out = io.StringIO()
        writer = csv.DictWriter(out, fieldnames=columns)
        writer.writeheader()
        writer.writerows({k: _cell(v) if isinstance(v, (list, tuple)) else v for k, v in row.items()} for row in rows)
        atomic_write_bytes(path / "results.csv", out.getvalue().encode())
    info = read_sweep(path)
    header = (f"# Sweep {path.name}\n\n{len(rows)} trials, env {spec.env}, preset {spec.preset}, metric "
              f"{spec.metric} ({spec.mode}), best first. Written {time.strftime('%Y-%m-%d %H:%M:%S UTC', time.gmtime())}"
              f"{'; started ' + info['started'] if info.get('started') else ''}.\n\n")
    atomic_write_bytes(path / "results.md", (header + table_text(rows, markdown=True)).encode())
    save_score_png(path, [r["trial"] for r in rows])
    return rows


def save_score_png(path: Path, trials: list[str]) -> Path:
    """The match score (metrics.match_score) over env steps, one line per trial (in table order)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 5))
    for trial in trials:
        rows = Run(Path(path) / trial).metrics()
        if rows:
            ax.plot([r["env_steps"] for r in rows], [match_score(r) for r in rows], label=trial, lw=1.2)
    ax.set_xlabel("env steps")
    ax.set_ylabel("match score: -(KL(target||policy) + KL(policy||target))")
    ax.set_title(f"sweep {Path(path).name}")
    if trials:
        ax.legend(fontsize=6, loc="lower right", ncol=2 if len(trials) > 12 else 1)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=90)
    plt.close(fig)
    atomic_write_bytes(Path(path) / "score.png", buffer.getvalue())
    return Path(path) / "score.png"

