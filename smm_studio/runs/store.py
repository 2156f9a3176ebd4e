"""Run folders: config, metrics, status, state-marginal snapshots and rollouts, all written atomically.

runs/<run-id>/
  config.json      the TrainConfig as JSON (written once at creation)
  target.npz       the target the run matches
  status.json      {"state", "pid", "env_steps", "total_env_steps", "deadline_s", "wall_s", "message", "updated",
                    "best", "sac_wide_matmuls": what matmul_precision came to on this CPU, "bfloat16" or "float32"}
  metrics.jsonl    one JSON object per evaluation (env_steps, sac_updates, disc_updates, wall_s, match metrics, ...)
  marginals/       latest.npz (+ step-numbered snapshots): features [N, d] of recent policy states, rollouts [E, T, d]
  checkpoints/     see smm_studio.runs.checkpoint
  tb/              TensorBoard event files: every metrics row's numbers as scalars at step env_steps
  eval/            written by `smm-studio eval`
"""

from __future__ import annotations

import json
import os
import re
import time
import zipfile
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from smm_studio.common import UserError
from smm_studio.files import atomic_write_bytes, atomic_write_json, npz_bytes
from smm_studio.targets import Target, load_target_file

STATES = ("created", "running", "finished", "stopped", "failed", "interrupted")
POLICIES = ("latest", "best")
"""A run's policies by name: its newest good checkpoint's, its best evaluation's (checkpoints/)."""
_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,99}$")


def safe_name(name: str, what: str = "name") -> str:
    """A run or target name that cannot escape its folder (no separators, no leading dot, no '..')."""
    # fullmatch: with match, "$" also accepts a trailing newline.
    if not isinstance(name, str) or not _NAME_RE.fullmatch(name) or ".." in name:
        raise UserError(
            f"invalid {what} {name!r}: use 1-100 letters, digits, '.', '_' or '-', starting with a letter or digit"
        )
    return name


def check_policy(policy: str) -> None:
    """Refuse a policy name that is not one of POLICIES (`FMax.load`, `load_agent`; the CLI's --policy choices)."""
    if policy not in POLICIES:
        raise UserError(f"policy must be one of {', '.join(map(repr, POLICIES))}, got {policy!r}")


def pid_alive(pid: int | None) -> bool:
    if not pid:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    # A zombie child of ours has exited; treat it as gone.
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return True


def _metrics_row(line: str) -> dict | None:
    """One metrics.jsonl line as a row; None for a torn or foreign line (skipped by readers)."""
    try:
        row = json.loads(line)
    except json.JSONDecodeError:
        return None
    return row if isinstance(row, dict) else None


def _best_of(status: dict) -> dict | None:
    best = status.get("best")
    if isinstance(best, dict) and all(isinstance(best.get(k), (int, float)) for k in ("env_steps", "precision",
                                                                                        "recall")):
        return best
    return None


MARGINAL_READ_ERRORS = (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile)


def _read_marginal(path: Path) -> dict:
    with np.load(path, allow_pickle=False) as z:
        return {"features": z["features"], "rollouts": z["rollouts"], "env_steps": int(z["env_steps"])}


@dataclass
class RunSummary:
    """What a run list shows."""

    run_id: str
    path: Path
    state: str
    env: str
    divergence: str
    target: str
    env_steps: int
    total_env_steps: int | None
    wall_s: float
    deadline_s: float | None
    last_metrics: dict | None
    best: dict | None = None
    """env_steps, precision and recall of the run's best evaluation (its kept policy; envs.evaluation_rank)."""

    @property
    def progress(self) -> float:
        """Fraction done in [0, 1], by env steps or by wall time, whichever budget the run has."""
        if self.state == "finished":
            return 1.0
        if self.total_env_steps:
            return min(1.0, self.env_steps / self.total_env_steps)
        if self.deadline_s:
            return min(1.0, self.wall_s / self.deadline_s)
        return 0.0

    @property
    def eta_s(self) -> float | None:
        if self.state != "running" or self.progress <= 0:
            return None
        return self.wall_s * (1 - self.progress) / self.progress


class Run:
    """One run folder. Readers (the studio) and the single writer (its trainer) share it through atomic files."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)

    @property
    def run_id(self) -> str:
        return self.path.name

    # files
    @property
    def config_path(self) -> Path:
        return self.path / "config.json"

    @property
    def metrics_path(self) -> Path:
        return self.path / "metrics.jsonl"

    @property
    def marginals_dir(self) -> Path:
        return self.path / "marginals"

    @property
    def checkpoints_dir(self) -> Path:
        return self.path / "checkpoints"

    @property
    def tb_dir(self) -> Path:
        """TensorBoard logs (`tensorboard --logdir runs` shows every run)."""
        return self.path / "tb"

    @property
    def eval_dir(self) -> Path:
        return self.path / "eval"

    def exists(self) -> bool:
        return self.config_path.is_file()

    def config(self) -> dict:
        if not self.exists():
            raise UserError(f"{str(self.path)!r} is not a run folder (no config.json)")
        try:
            config = json.loads(self.config_path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise UserError(f"run config {str(self.config_path)!r} is unreadable: {exc}") from None
        if not isinstance(config, dict):
            raise UserError(f"run config {str(self.config_path)!r} is not a JSON object")
        return config

    def write_config(self, config: dict) -> None:
        atomic_write_json(self.config_path, config)

    def target(self) -> Target:
        """The run's target, named as its config names it (the file is always target.npz)."""
        target = load_target_file(self.path / "target.npz")
        return replace(target, name=self.config().get("target_name") or target.name)

    def write_target(self, target: Target) -> None:
        target.save(self.path / "target.npz")

    # status
    def status(self) -> dict:
        """The stored status; a 'running' run whose process is gone reads as 'interrupted'."""
        try:
            status = json.loads((self.path / "status.json").read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError):
            status = None
        if not isinstance(status, dict) or status.get("state") not in STATES:
            status = {"state": "created"}
        if not isinstance(status.get("pid"), int):
            status.pop("pid", None)
        if status["state"] == "running" and not pid_alive(status.get("pid")):
            status["state"] = "interrupted"
        return status

    def write_status(self, state: str, **fields) -> None:
        if state not in STATES:
            raise ValueError(f"unknown run state {state!r}")
        atomic_write_json(self.path / "status.json", {"state": state, "updated": time.time(), **fields})

    # metrics
    def append_metrics(self, row: dict) -> None:
        # One short line per append: a crash can at worst leave one torn last line, which metrics() skips; the
        # next append starts on a fresh line so that the torn fragment does not swallow it.
        with open(self.metrics_path, "a+b") as f:
            torn = f.tell() > 0 and os.pread(f.fileno(), 1, f.tell() - 1) != b"\n"
            f.write((("\n" if torn else "") + json.dumps(row) + "\n").encode())
            f.flush()
            os.fsync(f.fileno())

    def metrics(self) -> list[dict]:
        if not self.metrics_path.is_file():
            return []
        rows = (_metrics_row(line) for line in self.metrics_path.read_text(errors="replace").splitlines())
        return [row for row in rows if row is not None]

    def last_metrics(self) -> dict | None:
        """`metrics()[-1]` from the file's tail: what a run list needs, without parsing every row (it refreshes
        every run each second)."""
        try:
            with open(self.metrics_path, "rb") as f:
                size = f.seek(0, os.SEEK_END)
                chunk = 8192
                while True:
                    start = max(0, size - chunk)
                    f.seek(start)
                    lines = f.read(size - start).splitlines()
                    if start > 0:
                        lines = lines[1:]  # may begin mid-row
                    for line in reversed(lines):
                        row = _metrics_row(line.decode(errors="replace"))
                        if row is not None:
                            return row
                    if start == 0:
                        return None
                    chunk *= 4
        except OSError:
            return None

    def truncate_metrics(self, env_steps: int) -> None:
        """Drop rows past `env_steps` (after resuming from an older checkpoint) so curves stay monotone."""
        rows = [r for r in self.metrics() if r.get("env_steps", 0) <= env_steps]
        atomic_write_bytes(self.metrics_path, "".join(json.dumps(r) + "\n" for r in rows).encode())

    # state-marginal snapshots
    def save_marginal(self, env_steps: int, features: np.ndarray, rollouts: np.ndarray, keep_snapshot: bool) -> None:
        """features [N, d]: the states of this evaluation's episodes; rollouts [E, T, d]: the same, by episode."""
        data = npz_bytes(features=features.astype(np.float32), rollouts=rollouts.astype(np.float32),
                         env_steps=np.array(env_steps))
        atomic_write_bytes(self.marginals_dir / "latest.npz", data)
        if keep_snapshot:
            atomic_write_bytes(self.marginals_dir / f"step_{env_steps:012d}.npz", data)

    def latest_marginal(self) -> dict | None:
        """{'features', 'rollouts', 'env_steps'} of the newest snapshot, or None."""
        try:
            return _read_marginal(self.marginals_dir / "latest.npz")
        except MARGINAL_READ_ERRORS:
            return None

    def kept_marginals(self) -> list[dict]:
        """Every kept evaluation's snapshot (`save_marginal(keep_snapshot=True)`), oldest first, as latest_marginal's;
        an unreadable one is a UserError naming it."""
        out = []
        for path in sorted(self.marginals_dir.glob("step_*.npz")):
            try:
                out.append(_read_marginal(path))
            except MARGINAL_READ_ERRORS as exc:
                raise UserError(f"evaluation snapshot {str(path)!r} is unreadable: {exc}") from None
        return out

    def frame_path(self) -> Path:
        """Latest rendered frame (JPEG) of a MuJoCo run, written by the trainer when frame rendering is on."""
        return self.marginals_dir / "frame.jpg"

    def summary(self, status: dict | None = None) -> RunSummary:
        """What a run list shows (`status`: this run's `status()`, when the caller has just read it)."""
        config = self.config()
        status = self.status() if status is None else status
        last = self.last_metrics()
        return RunSummary(
            run_id=self.run_id,
            path=self.path,
            state=status.get("state", "created"),
            env=config.get("env", "?"),
            divergence=config.get("divergence", "?"),
            target=config.get("target_name", "?"),
            env_steps=int(status.get("env_steps", last.get("env_steps", 0) if last else 0)),
            total_env_steps=config.get("env_steps"),
            wall_s=float(status.get("wall_s", 0.0)),
            deadline_s=config.get("minutes") * 60.0 if config.get("minutes") else None,
            last_metrics=last,
            best=_best_of(status),
        )


_SUMMARY_FILES = ("config.json", "status.json", "metrics.jsonl")


def _file_stamps(folder: str) -> tuple | None:
    """(mtime_ns, size) of a run folder's summary files; None when it has no config.json (not a run)."""
    stamps = []
    for name in _SUMMARY_FILES:
        try:
            st = os.stat(os.path.join(folder, name))
        except OSError:
            if name == "config.json":
                return None
            stamps.append(None)
        else:
            stamps.append((st.st_mtime_ns, st.st_size))
    return tuple(stamps)


class RunStore:
    """A folder of run folders."""

    def __init__(self, root: str | os.PathLike = "runs"):
        self.root = Path(root)
        # run folder -> (stamps of config/status/metrics, summary, trainer pid): a run list refreshed every second
        # re-reads only the runs whose files changed (three stat() calls for each of the others; plain strings,
        # not Paths: pathlib's own overhead was most of a 500-run refresh).
        self._summaries: dict[str, tuple[tuple, RunSummary, int | None]] = {}

    def run(self, run_id: str) -> Run:
        return Run(self.root / safe_name(run_id, "run name"))

    def find(self, run_id: str) -> Run:
        """A run by the id the studio shows: a run's folder name, or a sweep trial's "sweeps/<sweep>/<trial>"."""
        parts = run_id.split("/") if isinstance(run_id, str) else []
        if len(parts) == 3 and parts[0] == "sweeps":
            return Run(self.root / "sweeps" / safe_name(parts[1], "sweep name") / safe_name(parts[2], "run name"))
        return self.run(run_id)

    def summary(self, run_id: str) -> RunSummary | None:
        """The summary of run `run_id` (see `find`), re-read only when one of its files changed; None when it is
        not a run folder. A running run's process is checked every time: its death changes no file."""
        return self._summary_at(os.fspath(self.find(run_id).path), run_id)

    def _summary_at(self, folder: str, run_id: str) -> RunSummary | None:
        stamps = _file_stamps(folder)
        if stamps is None:
            return None
        cached = self._summaries.get(folder)
        if cached is not None and cached[0] == stamps:
            _, summary, pid = cached
            if summary.state == "running" and not pid_alive(pid):
                summary.state = "interrupted"
            return summary
        run = Run(folder)
        status = run.status()
        summary = run.summary(status)
        summary.run_id = run_id
        self._summaries[folder] = (stamps, summary, status.get("pid"))
        return summary

    def new_run_id(self, env: str, divergence: str, target: str) -> str:
        stamp = time.strftime("%Y%m%d-%H%M%S")
        base = re.sub(r"[^A-Za-z0-9._-]", "_", f"{stamp}-{env}-{target}-{divergence}")[:90]
        run_id, i = base, 1
        while (self.root / run_id).exists():
            i += 1
            run_id = f"{base}-{i}"
        return run_id

    def runs(self) -> list[Run]:
        if not self.root.is_dir():
            return []
        return sorted((Run(p) for p in self.root.iterdir() if (p / "config.json").is_file()), key=lambda r: r.run_id)

    def summaries(self) -> list[RunSummary]:
        """Every run folder's summary, by run id (sweep trials, one level down, are not listed)."""
        try:
            names = sorted(e.name for e in os.scandir(self.root) if e.is_dir() and _NAME_RE.fullmatch(e.name)
                           and ".." not in e.name)
        except OSError:
            return []
        out = []
        root = os.fspath(self.root)
        for name in names:
            try:
                summary = self._summary_at(os.path.join(root, name), name)
            except (UserError, TypeError, ValueError):
                continue  # a half-created or damaged folder; skip it rather than break the list
            if summary is not None:
                out.append(summary)
        if len(self._summaries) > len(names):  # forget deleted runs (trials of sweeps are kept: not listed here)
            keep = {os.path.join(root, n) for n in names}
            self._summaries = {k: v for k, v in self._summaries.items() if k in keep or os.path.dirname(k) != root}
        return out


def create_run(store: RunStore, config: dict, target: Target, run_id: str | None = None) -> Run:
    """A new run folder holding `config` as given and its own copy of the target; nothing is started. Use
    smm_studio.launch.create_training_run, which builds the config from a preset; this is its last step (and
    tests' shortcut)."""
    # `is None`, not falsiness: an empty name (from `--run-dir /` or `.`) is refused, not replaced by a new one.
    run_id = safe_name(run_id, "run name") if run_id is not None else store.new_run_id(
        config["env"], config["divergence"], config["target_name"]
    )
    run = store.run(run_id)
    if run.path.exists() and (not run.path.is_dir() or any(run.path.iterdir())):
        raise UserError(f"run folder {str(run.path)!r} already exists and is not empty; choose a new or empty folder")
    try:
        run.path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"cannot create run folder {str(run.path)!r}: {exc.strerror}") from None
    run.write_target(target)
    run.write_config(config)
    run.write_status("created", env_steps=0)
    return run
