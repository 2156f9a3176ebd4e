"""Crashes lose at most one checkpoint interval: SIGKILL during training and during a checkpoint write, damaged
checkpoint files, torn metrics and interrupted atomic writes."""

import hashlib
import io
import os
import pickle
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import torch

from smm_studio import UserError
from smm_studio.fmax.presets import preset_config
from smm_studio.fmax.trainer import Trainer
from smm_studio.runs import Run, RunStore
from smm_studio.runs.checkpoint import checkpoint_paths, load_best_policy, load_latest_checkpoint, save_checkpoint
from smm_studio.runs.store import create_run
from smm_studio.targets import make_scripted

# A checkpoint and an evaluation row after every iteration of STEP env steps.
STEP = 480
TINY = ["--set", f"warmup_steps={STEP}", "--set", f"steps_per_iter={STEP}", "--set", f"eval_every_steps={STEP}",
        "--set", "num_envs=8", "--set", "initial_disc_updates=5", "--set", "sac_updates_per_iter=10",
        "--set", "eval_episodes=4", "--set", "checkpoint_every_s=0.01", "--no-progress"]


def hashed_checkpoints(run: Run) -> list[Path]:
    return [p for p in checkpoint_paths(run.checkpoints_dir) if p.with_suffix(".sha256").is_file()]


def steps_of(path: Path) -> int:
    return int(path.stem.split("_")[1])


def resume(smm, run: Run, env_steps: int) -> subprocess.CompletedProcess:
    return smm("train", "--resume", "--run-dir", run.path, "--env-steps", env_steps, "--no-progress")


@pytest.mark.slow
def test_sigkill_during_training_then_resume_continues_the_metrics(tmp_path, smm, wait_for):
    run = Run(tmp_path / "run")
    every_s = 1.0  # several iterations (evaluation rows) per checkpoint, so a kill does lose some work
    with open(tmp_path / "train.log", "wb") as log:
        proc = subprocess.Popen(smm.argv("train", "--env-steps", 1_000_000, "--run-dir", run.path, *TINY,
                                    "--set", f"checkpoint_every_s={every_s}"), stdout=log, stderr=log)
        try:  # kill once two checkpoints exist and the run has moved past the newest
            wait_for(lambda: len(hashed_checkpoints(run)) >= 2
                     and run.metrics()[-1]["env_steps"] > steps_of(hashed_checkpoints(run)[-1]),
                     what="two checkpoints", proc=proc)
        finally:
            proc.send_signal(signal.SIGKILL)
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    assert run.status()["state"] == "interrupted"
    before = run.metrics()
    killed_at = before[-1]["env_steps"]
    newest = hashed_checkpoints(run)[-1]
    wall_at = {row["env_steps"]: row["wall_s"] for row in before}

    result = resume(smm, run, killed_at + 2 * STEP)
    assert f"resumed from {newest.name} at {steps_of(newest)} env steps" in result.stderr
    steps = [row["env_steps"] for row in run.metrics()]
    assert all(a < b for a, b in zip(steps, steps[1:])), steps
    assert steps[-1] >= killed_at + 2 * STEP > killed_at
    # At most one checkpoint interval lost: checkpoints are due every `every_s` of training time, checked after
    # each iteration, so the work since the newest one is under every_s plus one iteration.
    lost_s = wall_at[killed_at] - wall_at[steps_of(newest)]
    iteration_s = max(b["wall_s"] - a["wall_s"] for a, b in zip(before, before[1:]))
    assert 0 < lost_s <= every_s + iteration_s
    assert run.status()["state"] == "finished"


# Runs the CLI with os.fsync wrapped so that the process SIGKILLs itself inside the third checkpoint's write:
# "pt" at the fsync of the .pt temp file (before its rename), "sha256" at the hash's (after the .pt is in place).
KILL_IN_CHECKPOINT = textwrap.dedent("""
    import os, signal, sys
    from smm_studio.cli import main
    where, real_fsync, seen = sys.argv.pop(1), os.fsync, []
    def fsync(fd):
        name = os.path.basename(os.readlink(f"/proc/self/fd/{fd}"))
        if name.startswith(".ckpt_") and name.endswith(".tmp"):
            seen.append(name.split(".")[2])
            if seen.count("pt") == 3 and seen[-1] == where:
                os.kill(os.getpid(), signal.SIGKILL)
        real_fsync(fd)
    os.fsync = fsync
    sys.exit(main(sys.argv[1:]))
""")


@pytest.mark.slow
@pytest.mark.parametrize("where", ["pt", "sha256"])
def test_sigkill_during_a_checkpoint_write_falls_back_to_the_previous_one(tmp_path, where, smm):
    run = Run(tmp_path / "run")
    killed = subprocess.run([sys.executable, "-c", KILL_IN_CHECKPOINT, where, "train", "--env-steps", "1000000",
                             "--run-dir", str(run.path), *TINY], capture_output=True, text=True, timeout=300)
    assert killed.returncode == -signal.SIGKILL, killed.stderr
    temp, *files = sorted(p.name for p in run.checkpoints_dir.iterdir() if not p.name.startswith("best_policy."))
    assert load_best_policy(run.checkpoints_dir)["env_steps"] <= 3 * STEP  # the evaluations' best, complete
    assert temp.startswith(f".ckpt_{3 * STEP:012d}.{where}.") and temp.endswith(".tmp")  # the write the kill cut short
    good = [f"ckpt_{STEP * i:012d}.{ext}" for i in (1, 2) for ext in ("pt", "sha256")]
    # Killed at the hash, the third .pt is already in place, without its hash.
    assert files == good + ([f"ckpt_{3 * STEP:012d}.pt"] if where == "sha256" else [])
    found = load_latest_checkpoint(run.checkpoints_dir)
    assert found[0].name == f"ckpt_{2 * STEP:012d}.pt" and found[1]["counters"]["env_steps"] == 2 * STEP

    result = resume(smm, run, 3 * STEP)
    assert f"resumed from ckpt_{2 * STEP:012d}.pt" in result.stderr
    steps = [row["env_steps"] for row in run.metrics()]
    assert all(a < b for a, b in zip(steps, steps[1:])) and steps[-1] >= 3 * STEP
    # The temp file and the unhashed .pt are gone; only complete checkpoints remain.
    assert all(p.with_suffix(".sha256").is_file() for p in checkpoint_paths(run.checkpoints_dir))
    assert not list(run.checkpoints_dir.glob(".*"))


class Payload:
    """Unpickling this opens (creates) the marker file: code execution if a loader unpickles it."""

    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return open, (self.marker, "w")


def torch_bytes(obj) -> bytes:
    buffer = io.BytesIO()
    torch.save(obj, buffer)
    return buffer.getvalue()


def with_hash(data: bytes) -> tuple[bytes, bytes]:
    return data, hashlib.sha256(data).hexdigest().encode()


GOOD_STATE = {"counters": {"env_steps": 960}, "weights": torch.arange(1000.0)}
GOOD_BYTES = torch_bytes(GOOD_STATE)
GOOD_HASH = hashlib.sha256(GOOD_BYTES).hexdigest().encode()
FLIPPED = bytearray(GOOD_BYTES)
FLIPPED[len(FLIPPED) // 2] ^= 0x01

DAMAGED = {  # name -> (.pt bytes, .sha256 bytes or None for no hash file)
    "truncated": (GOOD_BYTES[: len(GOOD_BYTES) // 2], GOOD_HASH),
    "truncated, rehashed": with_hash(GOOD_BYTES[: len(GOOD_BYTES) // 2]),
    "bit flip": (bytes(FLIPPED), GOOD_HASH),
    "zero bytes": (b"", GOOD_HASH),
    "zero bytes, rehashed": with_hash(b""),
    "missing hash": (GOOD_BYTES, None),
    "empty hash": (GOOD_BYTES, b""),
    "garbage hash": (GOOD_BYTES, b"not a hash at all"),
    "binary hash": (GOOD_BYTES, bytes(range(256))),
    "random bytes, rehashed": with_hash(os.urandom(4096)),
    "not a dict, rehashed": with_hash(torch_bytes([1, 2, 3])),
}


def write_checkpoint(directory: Path, env_steps: int, data: bytes, digest: bytes | None) -> None:
    directory.mkdir(parents=True, exist_ok=True)
    (directory / f"ckpt_{env_steps:012d}.pt").write_bytes(data)
    if digest is not None:
        (directory / f"ckpt_{env_steps:012d}.sha256").write_bytes(digest)


@pytest.mark.parametrize("kind", DAMAGED)
def test_a_damaged_newest_checkpoint_falls_back_to_the_previous_good_one(tmp_path, capsys, kind):
    save_checkpoint(tmp_path, 960, GOOD_STATE)
    write_checkpoint(tmp_path, 1920, *DAMAGED[kind])
    path, state = load_latest_checkpoint(tmp_path)
    assert path.name == f"ckpt_{960:012d}.pt" and torch.equal(state["weights"], GOOD_STATE["weights"])
    assert f"ckpt_{1920:012d}.pt" in capsys.readouterr().err


@pytest.mark.parametrize("pickler", ["torch.save", "pickle.dumps"])
def test_a_pickle_payload_is_never_executed(tmp_path, pickler):
    marker = tmp_path / "pwned"
    payload = torch_bytes(Payload(marker)) if pickler == "torch.save" else pickle.dumps(Payload(marker), protocol=2)
    pickle.loads(payload) if pickler == "pickle.dumps" else torch.load(io.BytesIO(payload), weights_only=False)
    assert marker.exists()  # the payload is live: unpickling it does run code
    marker.unlink()
    save_checkpoint(tmp_path / "ckpt", 960, GOOD_STATE)
    write_checkpoint(tmp_path / "ckpt", 1920, *with_hash(payload))  # a valid hash: only weights_only stops it
    path, _ = load_latest_checkpoint(tmp_path / "ckpt")
    assert path.name == f"ckpt_{960:012d}.pt"
    assert not marker.exists()


def test_every_checkpoint_damaged_is_an_error_and_none_at_all_is_a_fresh_start(tmp_path):
    assert load_latest_checkpoint(tmp_path / "none") is None
    for i, kind in enumerate(("truncated", "bit flip", "missing hash"), start=1):
        write_checkpoint(tmp_path / "bad", 960 * i, *DAMAGED[kind])
    with pytest.raises(UserError, match="every checkpoint .* is incomplete or corrupted"):
        load_latest_checkpoint(tmp_path / "bad")


def test_saving_after_a_fallback_drops_the_damaged_newer_checkpoint(tmp_path):
    save_checkpoint(tmp_path, 960, GOOD_STATE)
    write_checkpoint(tmp_path, 2880, *DAMAGED["missing hash"])
    (tmp_path / f".ckpt_{2880:012d}.sha256.x.tmp").write_bytes(b"leftover")
    # Resumed from 960, the run checkpoints again at 1920: keep 960 and 1920, drop the damaged 2880 and the temp.
    save_checkpoint(tmp_path, 1920, GOOD_STATE)
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"ckpt_{s:012d}.{e}" for s in (960, 1920)
                                                          for e in ("pt", "sha256")]
    save_checkpoint(tmp_path, 2880, GOOD_STATE)
    assert [p.name for p in checkpoint_paths(tmp_path)] == [f"ckpt_{s:012d}.pt" for s in (1920, 2880)]


def test_a_torn_last_metrics_line_is_skipped_and_the_next_row_kept(tmp_path):
    run = Run(tmp_path)
    run.append_metrics({"env_steps": 960})
    with open(run.metrics_path, "a") as f:
        f.write('{"env_steps": 19')  # the kill came mid-append
    assert run.metrics() == [{"env_steps": 960}]
    run.append_metrics({"env_steps": 1920})
    assert run.metrics() == [{"env_steps": 960}, {"env_steps": 1920}]
    run.truncate_metrics(960)
    assert run.metrics() == [{"env_steps": 960}]


def test_kept_marginals_come_oldest_first_and_a_damaged_one_is_named_while_latest_reads_as_none(tmp_path):
    import numpy as np
    run = Run(tmp_path)
    run.marginals_dir.mkdir(parents=True)
    for steps, keep in ((960, True), (1920, False), (2880, True)):
        features = np.full((4, 2), steps, np.float32)
        run.save_marginal(steps, features, features.reshape(2, 2, 2), keep_snapshot=keep)
    kept = run.kept_marginals()
    assert [m["env_steps"] for m in kept] == [960, 2880] and kept[1]["features"][0, 0] == 2880
    assert run.latest_marginal()["env_steps"] == 2880
    for damage in (b"not an archive", (run.marginals_dir / "latest.npz").read_bytes()[:40]):  # a torn zip too
        (run.marginals_dir / "step_000000002880.npz").write_bytes(damage)
        (run.marginals_dir / "latest.npz").write_bytes(damage)
        with pytest.raises(UserError, match="step_000000002880.npz.*unreadable"):
            run.kept_marginals()
        assert run.latest_marginal() is None


def test_last_metrics_reads_the_newest_whole_row_from_the_tail(tmp_path):
    run = Run(tmp_path)
    assert run.last_metrics() is None
    rows = [{"env_steps": 480 * i, "pad": "x" * 700} for i in range(1, 60)]  # 42 KB: several tail chunks
    for row in rows:
        run.append_metrics(row)
    assert run.last_metrics() == rows[-1] == run.metrics()[-1]
    with open(run.metrics_path, "a") as f:
        f.write('{"env_steps": 19')  # torn
    assert run.last_metrics() == rows[-1]
    with open(run.metrics_path, "a") as f:
        f.write("x" * 20_000)  # a long torn tail: the reader widens its window
    assert run.last_metrics() == rows[-1]


def dead_pid() -> int:
    child = subprocess.Popen(["true"])
    child.wait()
    return child.pid


def test_resume_of_a_run_killed_before_its_first_checkpoint_keeps_metrics_monotone(tmp_path):
    config = preset_config("fast", "point-mass", env_steps=STEP, warmup_steps=STEP, steps_per_iter=STEP,
                           eval_every_steps=STEP, num_envs=8, initial_disc_updates=5, sac_updates_per_iter=10,
                           eval_episodes=4)
    run = create_run(RunStore(tmp_path), config.to_json(), make_scripted("infinity", n=500))
    run.append_metrics({"env_steps": 960})
    run.append_metrics({"env_steps": 1920})
    run.write_status("running", pid=dead_pid(), env_steps=1920)
    assert run.status()["state"] == "interrupted"
    Trainer(run, resume=True).train()
    steps = [row["env_steps"] for row in run.metrics()]
    assert all(a < b for a, b in zip(steps, steps[1:])), steps


# Replaces a file with atomic_write_bytes, SIGKILLed at the fsync before the rename.
KILL_IN_ATOMIC_WRITE = textwrap.dedent("""
    import os, signal, sys
    from pathlib import Path
    from smm_studio.files import atomic_write_bytes
    os.fsync = lambda fd: os.kill(os.getpid(), signal.SIGKILL)
    atomic_write_bytes(Path(sys.argv[1]), b"new" * 1_000_000)
""")


def test_sigkill_during_an_atomic_write_leaves_the_old_file(tmp_path):
    path = tmp_path / "target.npz"
    make_scripted("infinity", n=100).save(path)
    before = path.read_bytes()
    killed = subprocess.run([sys.executable, "-c", KILL_IN_ATOMIC_WRITE, str(path)], timeout=60)
    assert killed.returncode == -signal.SIGKILL
    assert path.read_bytes() == before
    leftovers = [p for p in tmp_path.iterdir() if p != path]
    assert [p.name.startswith(".target.npz.") and p.suffix == ".tmp" for p in leftovers] == [True]


def test_damaged_run_folders_do_not_break_the_run_list(tmp_path):
    """What a studio restart lists: every readable run, damaged ones as far as they can be read, never an error."""
    store = RunStore(tmp_path)
    config = preset_config("fast", "point-mass", env_steps=STEP).to_json()
    target = make_scripted("infinity", n=100)
    runs = {name: create_run(store, config, target, run_id=name) for name in
            ("good", "status-list", "status-garbage", "pid-text", "torn-metrics", "config-list", "minutes-text")}
    (runs["status-list"].path / "status.json").write_text("[]")
    (runs["status-garbage"].path / "status.json").write_bytes(b"\xff\xfe{")
    runs["pid-text"].write_status("running", pid="abc")
    runs["torn-metrics"].append_metrics({"env_steps": STEP})
    with open(runs["torn-metrics"].metrics_path, "a") as f:
        f.write('{"env_st')
    runs["config-list"].config_path.write_text("[]")
    runs["minutes-text"].write_config(config | {"minutes": "abc"})
    (tmp_path / "not-a-run").mkdir()
    states = {s.run_id: s.state for s in store.summaries()}
    assert states == {"good": "created", "status-list": "created", "status-garbage": "created",
                      "pid-text": "interrupted", "torn-metrics": "created"}
    assert runs["torn-metrics"].summary().last_metrics == {"env_steps": STEP}
