"""Bad input to the command line, end to end: every case must exit non-zero with exactly one stderr line that
names the problem, no traceback, and leave every file it could have written byte-identical.

The count of bad-input cases is `len(CLI_CASES) + len(BAD_NAMES)` here plus the library-level cases in
tests/test_targets.py.
"""

import io
import json
import os
import shutil
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import numpy as np
import pytest
from test_targets import BAD_FILES

from smm_studio import UserError
from smm_studio.fmax.config import TrainConfig
from smm_studio.fmax.presets import preset_config
from smm_studio.fmax.trainer import Learner
from smm_studio.runs import RunStore, safe_name
from smm_studio.runs.checkpoint import save_checkpoint
from smm_studio.runs.store import create_run
from smm_studio.targets import MAX_FILE_BYTES, make_scripted

# `python -m smm_studio` spends ~2.5 s importing torch; ~90 cases would take minutes on this 2-core machine. A
# zygote process imports the CLI once and forks a fresh child per case, which then runs smm_studio/__main__.py
# exactly as `python -m` would (real exit status, real stdout/stderr file descriptors, the interpreter's handling
# of SystemExit and uncaught exceptions). test_zygote_matches_python_dash_m checks the equivalence.
ZYGOTE = textwrap.dedent(r"""
    import json, os, runpy, signal, sys, time, traceback
    # The slow imports, paid once (torch._dynamo: by the first optimiser); nothing else runs here.
    import smm_studio.cli, smm_studio.fmax.trainer, torch._dynamo
    for line in sys.stdin:
        req = json.loads(line)
        pid = os.fork()
        if pid == 0:
            code = 1
            try:
                os.chdir(req["cwd"])
                os.dup2(os.open(os.devnull, os.O_RDONLY), 0)
                for fd, path in ((1, req["stdout"]), (2, req["stderr"])):
                    os.dup2(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC), fd)
                sys.stdin, sys.stdout, sys.stderr = open(0), open(1, "w"), open(2, "w")
                sys.argv = ["smm-studio", *req["args"]]
                try:
                    runpy.run_module("smm_studio", run_name="__main__", alter_sys=True)
                    code = 0
                except SystemExit as exc:
                    if exc.code is None or isinstance(exc.code, int):
                        code = exc.code or 0
                    else:
                        print(exc.code, file=sys.stderr)
                except BaseException:
                    traceback.print_exc()
                sys.stdout.flush()
                sys.stderr.flush()
            finally:
                os._exit(code)
        deadline = time.monotonic() + req["timeout"]
        while (done := os.waitpid(pid, os.WNOHANG))[0] == 0 and time.monotonic() < deadline:
            time.sleep(0.005)
        if done[0] == 0:  # a case that hangs (e.g. starts training) is killed, not waited for
            os.kill(pid, signal.SIGKILL)
            done = os.waitpid(pid, 0)
        print(os.waitstatus_to_exitcode(done[1]), flush=True)
""")


@pytest.fixture(scope="module")
def cli(tmp_path_factory):
    """cli(args, cwd) -> (exit status, stdout, stderr) of `smm-studio ARGS` run in `cwd`."""
    zygote = subprocess.Popen([sys.executable, "-c", ZYGOTE], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                              text=True)
    logs = tmp_path_factory.mktemp("logs")

    def run(args: list[str], cwd: Path, timeout: float = 30.0) -> tuple[int, str, str]:
        out, err = logs / "stdout", logs / "stderr"
        zygote.stdin.write(json.dumps({"args": args, "cwd": str(cwd), "stdout": str(out), "stderr": str(err),
                                       "timeout": timeout}) + "\n")
        zygote.stdin.flush()
        code = int(zygote.stdout.readline())
        return code, out.read_text(), err.read_text()

    yield run
    zygote.stdin.close()
    zygote.wait(timeout=10)


TINY = dict(env_steps=960, warmup_steps=960, eval_every_steps=960, initial_disc_updates=5, horizon=120,
            target_name="infinity")


@pytest.fixture(scope="module")
def template(tmp_path_factory) -> Path:
    """What each case's folder starts with: runs in several states, a good target, files a command might write."""
    root = tmp_path_factory.mktemp("template")
    store = RunStore(root / "runs")
    target = make_scripted("infinity", n=200)
    config = preset_config("fast", "point-mass", **TINY).to_json()
    create_run(store, config, target, run_id="fresh")  # no checkpoint yet
    damaged = create_run(store, config, target, run_id="damaged")
    damaged.checkpoints_dir.mkdir()
    (damaged.checkpoints_dir / "ckpt_000000000960.pt").write_bytes(b"\0" * 100)
    (damaged.checkpoints_dir / "ckpt_000000000960.sha256").write_text("0" * 64)
    (damaged.checkpoints_dir / "best_policy.pt").write_bytes(b"\0" * 100)
    (damaged.checkpoints_dir / "best_policy.sha256").write_text("0" * 64)
    checkpointed = create_run(store, config, target, run_id="checkpointed")  # a good checkpoint, never evaluated
    save_checkpoint(checkpointed.checkpoints_dir, 0, Learner(TrainConfig.from_json(config), target).state_dict())
    create_run(store, config, target, run_id="badconfig").config_path.write_text("{not json")
    create_run(store, config, target, run_id="oldconfig").write_config(config | {"retired_field": 1})
    (create_run(store, config, target, run_id="badtarget").path / "target.npz").write_bytes(os.urandom(500))
    target.save(root / "good.npz")
    (root / "out.npz").write_bytes(b"an earlier output that must survive")
    (root / "notarun").mkdir()
    (root / "notarun" / "notes.txt").write_text("someone's files")
    (root / "adir.npz").mkdir()
    (root / "adir.onnx").mkdir()
    (root / "afile").write_text("a plain file")
    return root


def snapshot(root: Path) -> dict[str, bytes | None]:
    """Every file's bytes and every folder (None), by relative path."""
    return {str(p.relative_to(root)): None if p.is_dir() else p.read_bytes() for p in sorted(root.rglob("*"))}


# Files built when a case runs (too big or slow to build at collection).
def zip_bomb(path: Path) -> None:
    """A small file whose samples array unpacks to 76 MiB, beyond the 64 MiB limit."""
    np.savez_compressed(path, samples=np.zeros((5_000_000, 2)), env=np.array("point-mass"))


def huge_header(path: Path) -> None:
    """A 100-byte samples member whose .npy header claims 16 TiB, which numpy would try to allocate."""
    member = io.BytesIO()
    np.lib.format.write_array_header_1_0(member, {"descr": "<f8", "fortran_order": False, "shape": (2**40, 2)})
    env = io.BytesIO()
    np.save(env, np.array("point-mass"))
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("samples.npy", member.getvalue() + b"\0" * 100)
        archive.writestr("env.npy", env.getvalue())


def oversized(path: Path) -> None:
    with open(path, "wb") as f:  # sparse: costs no disk
        f.truncate(MAX_FILE_BYTES + 1)


def case(name, args, message, files=None, marks=()):
    return pytest.param(args, message, files or {}, id=name, marks=marks)


CLI_CASES = [
    # target files passed to train, one per kind of damage (the library-level tests check the same messages)
    *(case(f"target file: {kind}", ["train", "--target", f"{kind.replace(' ', '-')}.npz"], message,
           {f"{kind.replace(' ', '-')}.npz": data}) for kind, (data, message) in BAD_FILES.items()),
    case("target file: over 64 MiB", ["train", "--target", "big.npz"], "the limit is 64 MiB", {"big.npz": oversized}),
    case("target file: zip bomb", ["train", "--target", "bomb.npz"], "unpacks to 76 MiB", {"bomb.npz": zip_bomb}),
    case("target file: header claims 16 TiB", ["train", "--target", "claim.npz"], "truncated",
         {"claim.npz": huge_header}),
    case("target file: text without .npz suffix", ["train", "--target", "data.csv"], "not a valid .npz",
         {"data.csv": b"x,y\n1,2\n"}),
    case("target file: a folder", ["train", "--target", "adir.npz"], "is not a file"),
    case("target file: missing path", ["train", "--target", "nope.npz"], "'nope.npz' does not exist"),
    case("target file: for another env", ["train", "--env", "pusher-draw", "--target", "good.npz"],
         "is for env 'point-mass', not 'pusher-draw'"),
    case("target name: unknown", ["train", "--target", "no-such-target"], "'no-such-target' is neither"),
    case("target name: for another env", ["train", "--env", "pusher-draw", "--target", "infinity"],
         "is for env 'point-mass'"),
    # what to train
    case("unknown env", ["train", "--env", "mars-rover"], "'mars-rover'"),
    case("unknown divergence", ["train", "--divergence", "kl-ish"], "unknown divergence 'kl-ish'"),
    case("unknown preset", ["train", "--preset", "turbo"], "'turbo'"),
    case("non-numeric seed", ["train", "--seed", "abc"], "'abc'"),
    # budgets
    case("--minutes 0", ["train", "--minutes", "0"], "got 0"),
    case("--minutes -1", ["train", "--minutes", "-1"], "got -1"),
    case("--minutes abc", ["train", "--minutes", "abc"], "'abc'"),
    case("--minutes inf", ["train", "--minutes", "inf"], "got inf"),
    case("--minutes nan", ["train", "--minutes", "nan"], "got nan"),
    case("--env-steps 0", ["train", "--env-steps", "0"], "got 0"),
    case("--env-steps -5", ["train", "--env-steps", "-5"], "got -5"),
    case("--env-steps 1.5", ["train", "--env-steps", "1.5"], "'1.5'"),
    case("--minutes with --env-steps", ["train", "--minutes", "1", "--env-steps", "960"], "not allowed with"),
    # --set overrides
    case("--set num_envs=0", ["train", "--set", "num_envs=0"], "num-envs must be >= 1, got 0"),
    case("--set lr=-1", ["train", "--set", "lr=-1"], "lr must be > 0, got -1"),
    case("--set gamma=1.5", ["train", "--set", "gamma=1.5"], "gamma must be in (0, 1)"),
    case("--set buffer_size=-3", ["train", "--set", "buffer_size=-3"], "buffer-size must be >= 1, got -3"),
    case("--set checkpoint_every_s=0", ["train", "--set", "checkpoint_every_s=0"], "checkpoint-every-s must be > 0"),
    case("--set num_envs beyond steps_per_iter", ["train", "--set", "num_envs=5000"], "num-envs cannot exceed"),
    case("--set nosuch=1", ["train", "--set", "nosuch=1"], "unknown config field 'nosuch'"),
    case("--set without =", ["train", "--set", "lr"], "--set expects key=value"),
    case("--set hidden=abc", ["train", "--set", "hidden=abc"], "hidden"),
    case("--set lr=abc", ["train", "--set", "lr=abc"], "lr"),
    case("--set num_envs=1.5", ["train", "--set", "num_envs=1.5"], "num-envs"),
    case("--set env=mars-rover", ["train", "--set", "env=mars-rover"], "env"),
    case("--set divergence=kl-ish", ["train", "--set", "divergence=kl-ish"], "unknown divergence 'kl-ish'"),
    case("--set grad_pen_batch=0", ["train", "--set", "grad_pen_batch=0"], "grad-pen-batch must be >= 1, got 0"),
    case("--set support_radius=0", ["train", "--set", "support_radius=0"], "support-radius must be > 0, got 0"),
    case("--set group_support_radius=-1", ["train", "--set", "group_support_radius=-1"],
         "group-support-radius must be > 0, got -1"),
    case("--set group_support_radius={object: 0}", ["train", "--set", 'group_support_radius={"object": 0}'],
         "group-support-radius of group 'object' must be > 0, got 0"),
    case("--set group_support_radius={object: a}", ["train", "--set", 'group_support_radius={"object": "a"}'],
         "group-support-radius must be a number or a mapping {name: number}"),
    case("--set group_support_radius={}", ["train", "--set", "group_support_radius={}"],
         "group-support-radius names no group"),
    case("--set policy_average_steps=0", ["train", "--set", "policy_average_steps=0"],
         "policy-average-steps must be >= 1, got 0"),
    case("--set disc_updates_late=-1", ["train", "--set", "disc_updates_late=-1"],
         "disc-updates-late must be >= 0, got -1"),
    case("--set disc_updates_late_from=-5", ["train", "--set", "disc_updates_late_from=-5"],
         "disc-updates-late-from must be >= 0, got -5"),
    case("--set disc_accuracy_cap=0.4", ["train", "--set", "disc_accuracy_cap=0.4"],
         "disc-accuracy-cap must be in [0.5, 1]"),
    case("--set disc_accuracy_cap=1.5", ["train", "--set", "disc_accuracy_cap=1.5"],
         "disc-accuracy-cap must be in [0.5, 1]"),
    case("--set disc_accuracy_cap_from=-1", ["train", "--set", "disc_accuracy_cap_from=-1"],
         "disc-accuracy-cap-from must be >= 0, got -1"),
    case("--set policy_mixture_from=-1", ["train", "--set", "policy_mixture_from=-1"],
         "policy-mixture-from must be >= 0, got -1"),
    case("--set policy_mixture=0", ["train", "--set", "policy_mixture=0"],
         "policy-mixture must be >= 1 (members), got 0"),
    case("--set policy_mixture=2.5", ["train", "--set", "policy_mixture=2.5"],
         "policy-mixture must be an integer, got 2.5"),
    case("--set off_support_slope=-1", ["train", "--set", "off_support_slope=-1"],
         "off-support-slope must be >= 0, got -1"),
    case("--set group_support_radius={block: ...}", ["train", "--env", "fetch-push", "--set",
                                                     'group_support_radius={"block": 0.005}'],
         "names no feature group 'block'"),
    case("--set group_support_radius=0.003 (fetch-box)", ["train", "--env", "fetch-push", "--set",
                                                          "group_support_radius=0.003"],
         "object_x, object_y at radius 0.003 puts 16.5% of the target's own samples off the support"),
    case("--set reward_logit_max=20", ["train", "--set", "reward_logit_max=20"],
         "reward-logit-max must be in (-logit-clamp, logit-clamp], got 20"),
    case("--set reward_logit_min=-11", ["train", "--set", "reward_logit_min=-11"],
         "reward-logit-min must be in [-logit-clamp, logit-clamp), got -11"),
    case("--set reward_logit_min=1 reward_logit_max=0.5",
         ["train", "--set", "reward_logit_min=1", "--set", "reward_logit_max=0.5"],
         "reward-logit-min (1) must be below reward-logit-max (0.5)"),
    case("--set env_threads=0", ["train", "--set", "env_threads=0"], "env-threads must be >= 1, got 0"),
    case("--set n_step=0", ["train", "--set", "n_step=0"], "n-step must be >= 1, got 0"),
    case("--set grad_pen_every=0", ["train", "--set", "grad_pen_every=0"], "grad-pen-every must be >= 1, got 0"),
    case("--set matmul_precision=float16", ["train", "--set", "matmul_precision=float16"],
         "matmul-precision must be one of auto, float32, bfloat16, got 'float16'"),
    # run folders given to train
    case("--resume without --run-dir", ["train", "--resume"], "--resume needs an existing run folder"),
    case("--resume on a missing folder", ["train", "--resume", "--run-dir", "nowhere"], "'nowhere' is not one"),
    case("--run-dir with checkpoints, no --resume", ["train", "--run-dir", "runs/damaged"], "pass --resume"),
    case("--resume, every checkpoint damaged", ["train", "--resume", "--run-dir", "runs/damaged"],
         "every checkpoint"),
    case("--resume, unreadable config", ["train", "--resume", "--run-dir", "runs/badconfig"], "unreadable"),
    case("--resume, config with an unknown field", ["train", "--resume", "--run-dir", "runs/oldconfig"],
         "retired_field"),
    case("--resume with --set", ["train", "--resume", "--run-dir", "runs/fresh", "--set", "nosuch=1"], "--set"),
    case("--run-dir a non-empty non-run folder", ["train", "--run-dir", "notarun"], "not empty"),
    case("--run-dir a plain file's child", ["train", "--run-dir", "afile/run"], "cannot create run folder"),
    case("--run-dir ..", ["train", "--run-dir", "runs/.."], "invalid run name '..'"),
    case("--run-dir .", ["train", "--run-dir", "."], "invalid run name ''"),
    case("--runs-dir a plain file", ["train", "--runs-dir", "afile"], "cannot create run folder"),
    # eval and render
    case("eval: not a run", ["eval", "notarun"], "not a run folder"),
    case("eval: missing folder", ["eval", "nowhere"], "not a run folder"),
    case("eval: no checkpoint yet", ["eval", "runs/fresh"], "no usable checkpoint"),
    case("eval: every checkpoint damaged", ["eval", "runs/damaged"], "every checkpoint"),
    case("eval: no best policy yet", ["eval", "runs/fresh", "--policy", "best"], "no evaluated policy yet"),
    case("eval: damaged best policy", ["eval", "runs/damaged", "--policy", "best"],
         "best_policy.pt' is incomplete or corrupted"),
    case("eval: unknown --policy", ["eval", "runs/fresh", "--policy", "newest"], "invalid choice: 'newest'"),
    case("eval: unreadable config", ["eval", "runs/badconfig"], "unreadable"),
    case("eval: damaged target.npz", ["eval", "runs/badtarget"], "not a valid .npz"),
    case("eval --episodes 0", ["eval", "runs/fresh", "--episodes", "0"], "got 0"),
    case("eval --radius -1", ["eval", "runs/fresh", "--radius", "-1"], "got -1"),
    case("render: --out not a video", ["render", "runs/fresh", "--out", "video.txt"], "'video.txt'"),
    case("render: not a run", ["render", "notarun", "--out", "v.mp4"], "not a run folder"),
    case("render: no checkpoint yet", ["render", "runs/fresh", "--out", "v.mp4"], "no usable checkpoint"),
    case("render: damaged best policy", ["render", "runs/damaged", "--out", "v.mp4", "--policy", "best"],
         "best_policy.pt' is incomplete or corrupted"),
    case("render --episodes -1", ["render", "runs/fresh", "--out", "v.mp4", "--episodes", "-1"], "got -1"),
    # export
    case("export: not a run", ["export", "notarun"], "not a run folder"),
    case("export: missing folder", ["export", "nowhere"], "not a run folder"),
    case("export: no checkpoint yet", ["export", "runs/fresh"], "has no checkpoint yet"),
    case("export: every checkpoint damaged", ["export", "runs/damaged"], "every checkpoint"),
    case("export: no best policy yet", ["export", "runs/checkpointed", "--policy", "best"], "no evaluated policy yet"),
    case("export: unknown --format", ["export", "runs/checkpointed", "--format", "tflite"],
         "invalid choice: 'tflite'"),
    case("export: --out not .onnx", ["export", "runs/checkpointed", "--out", "policy.pt"],
         "the onnx model's file name must end in .onnx, got 'policy.pt'"),
    case("export: torchscript --out not .pt", ["export", "runs/checkpointed", "--format", "torchscript", "--out",
                                               "policy.onnx"], "must end in .pt"),
    case("export: --out a folder", ["export", "runs/checkpointed", "--out", "adir.onnx"], "it is a folder"),
    case("export: --out under a file", ["export", "runs/checkpointed", "--out", "afile/policy.onnx"],
         "cannot write 'afile/policy.onnx': 'afile' is a file, not a folder"),
    case("export --episodes 0", ["export", "runs/checkpointed", "--episodes", "0"], "got 0"),
    # targets make
    case("targets make: unknown name", ["targets", "make", "nosuch", "--out", "out.npz"], "unknown target 'nosuch'"),
    case("targets make: --out not .npz", ["targets", "make", "infinity", "--out", "t.txt"], "'t.txt'"),
    case("targets make: --out a folder", ["targets", "make", "infinity", "--out", "adir.npz"], "Is a directory"),
    case("targets make: --out under a file", ["targets", "make", "infinity", "--out", "afile/t.npz"],
         "cannot write target file"),
    case("targets make: --n 5", ["targets", "make", "infinity", "--out", "out.npz", "--n", "5"], "got 5"),
    case("targets make: --n beyond the limit", ["targets", "make", "infinity", "--out", "out.npz", "--n", "200001"],
         "got 200001"),
    case("targets make: --n 0", ["targets", "make", "infinity", "--out", "out.npz", "--n", "0"], "got 0"),
    case("targets make: --n abc", ["targets", "make", "infinity", "--out", "out.npz", "--n", "abc"], "'abc'"),
    case("unknown command", ["frobnicate"], "'frobnicate'"),
]


@pytest.mark.parametrize("args, message, files", CLI_CASES)
def test_bad_input_is_refused_in_one_line_and_touches_nothing(cli, template, tmp_path, args, message, files):
    work = tmp_path / "work"
    shutil.copytree(template, work)
    for name, content in files.items():
        content(work / name) if callable(content) else (work / name).write_bytes(content)
    before = snapshot(work)
    code, out, err = cli(args, work)
    assert "Traceback" not in out + err
    assert code != 0 and out == ""
    assert len(err.splitlines()) == 1, err
    assert message in err
    assert snapshot(work) == before


BAD_NAMES = ["../../x", "..", "a/../b", "/abs", "/etc/passwd", ".hidden", "", "x" * 101, "a\0b", "a/b", "a\\b",
             "name\n", " padded", "ünïcode", "a..b", "-leading-dash"]


@pytest.mark.parametrize("name", BAD_NAMES, ids=repr)
def test_run_and_target_names_cannot_escape_their_folder(tmp_path, name):
    with pytest.raises(UserError, match="invalid run name"):
        RunStore(tmp_path / "runs").run(name)
    with pytest.raises(UserError, match="invalid target name"):
        safe_name(name, "target name")


@pytest.mark.parametrize("name", ["run-1", "a.b_c", "2026-01-01-point-mass", "x" * 100])
def test_good_names_stay_inside_the_store(tmp_path, name):
    assert RunStore(tmp_path / "runs").run(name).path.parent == tmp_path / "runs"


def test_zygote_matches_python_dash_m(cli, template, tmp_path):
    """The harness above is equivalent to a real `python -m smm_studio` for a UserError and an argparse error."""
    for args in (["train", "--target", "nope.npz"], ["train", "--minutes", "0"]):
        real = subprocess.run([sys.executable, "-m", "smm_studio", *args], cwd=template, capture_output=True,
                              text=True, timeout=60)
        assert cli(args, template) == (real.returncode, real.stdout, real.stderr)
