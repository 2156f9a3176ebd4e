"""The built wheel is a complete package: installed into a fresh virtual environment (the running interpreter's own
site-packages for the dependencies, `--no-deps` for the wheel, so nothing is downloaded), run from an unrelated
folder, it lists the packaged targets, trains on Pusher Draw (its MJCF model from the wheel), evaluates and renders."""

import json
import os
import shutil
import site
import subprocess
import sys
import sysconfig
import venv
from pathlib import Path

import pytest

from smm_studio import REPO_ROOT

pytestmark = pytest.mark.slow  # builds the wheel and installs it into a fresh venv

# What a build needs from the checkout (anything else, such as runs/ or a stale build/, stays out).
SOURCES = ("pyproject.toml", "setup.py", "MANIFEST.in", "README.md", "smm_studio", "assets", "targets")


def dependency_dirs() -> list[str]:
    """The running interpreter's own site-packages (a plain Python's, a venv's or a conda env's), without the checkout.

    `system_site_packages=True` would reach the *base* interpreter's site-packages, which inside a venv holds none of
    the dependencies."""
    dirs = [*site.getsitepackages(), sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]]
    if site.ENABLE_USER_SITE:
        dirs.append(site.getusersitepackages())
    unique = dict.fromkeys(str(Path(d).resolve()) for d in dirs if Path(d).is_dir())
    return [d for d in unique if Path(d) != REPO_ROOT.resolve()]


def run(cmd, **kwargs):
    result = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, timeout=600, **kwargs)
    assert result.returncode == 0, f"{cmd}\n{result.stdout}\n{result.stderr}"
    return result


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(python, smm-studio script, folder) of a fresh venv holding only the built wheel."""
    import setuptools
    from setuptools.dist import Distribution

    try:  # built into setuptools >= 70.1; older ones need the `wheel` package, which pip would download
        Distribution().get_command_class("bdist_wheel")
    except Exception:  # noqa: BLE001 - distutils raises its own error types for a missing command
        pytest.skip(f"setuptools {setuptools.__version__} cannot build a wheel offline (needs >= 70.1 or `wheel`)")
    root = tmp_path_factory.mktemp("wheel")
    source = root / "source"
    source.mkdir()
    for name in SOURCES:
        src = REPO_ROOT / name
        if src.is_dir():
            shutil.copytree(src, source / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        else:
            shutil.copy2(src, source / name)
    run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index", "-q",
         "-w", root / "dist", source])
    (wheel,) = (root / "dist").glob("smm_studio-*.whl")
    venv.create(root / "venv", with_pip=True)
    bin_dir = root / "venv" / "bin"
    venv_site = run([bin_dir / "python", "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"]).stdout
    # Path lines of a .pth file go after the venv's own site-packages, so the wheel's copy is the one imported; the
    # dependencies' own .pth files are read too (site.addsitedir), as they are in the running interpreter.
    (Path(venv_site.strip()) / "_smm_studio_test_deps.pth").write_text(
        "".join(f"import site; site.addsitedir({d!r})\n" for d in dependency_dirs()))
    run([bin_dir / "python", "-m", "pip", "install", "-q", "--no-deps", "--no-index", wheel])
    return bin_dir / "python", bin_dir / "smm-studio", root


def test_the_installed_package_is_imported_and_finds_its_data_inside_itself(installed):
    python, _, root = installed
    elsewhere = root / "elsewhere"
    elsewhere.mkdir(exist_ok=True)
    out = run([python, "-c", "import json, smm_studio; print(json.dumps([smm_studio.__file__, "
               "str(smm_studio.data_dir('assets')), str(smm_studio.data_dir('targets'))]))"], cwd=elsewhere)
    package, assets, targets = (Path(p) for p in json.loads(out.stdout))
    site = root / "venv" / "lib"
    assert site in package.parents and REPO_ROOT not in package.parents
    assert assets == package.parent / "_data" / "assets" and (assets / "pusher_draw.xml").is_file()
    assert "MIT License" in (assets / "LICENSE-gymnasium").read_text()  # the models' licence travels with them
    assert targets == package.parent / "_data" / "targets" and (targets / "infinity.py").is_file()


def test_targets_list_train_eval_render_from_an_unrelated_folder(installed):
    _, smm, root = installed
    work = root / "work"
    work.mkdir()
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    env.pop("SMM_STUDIO_TARGETS_DIR", None)
    listed = run([smm, "targets", "list"], cwd=work, env=env).stdout
    in_checkout = {p.stem.replace("_", "-") for p in (REPO_ROOT / "targets").glob("*.py") if p.stem[0] != "_"}
    assert {line.split()[0] for line in listed.splitlines()} == in_checkout >= {"infinity", "pusher-sin-trace"}
    tiny = ["--set", "horizon=50", "--set", "num_envs=4", "--set", "steps_per_iter=200", "--set", "warmup_steps=400",
            "--set", "eval_every_steps=400", "--set", "initial_disc_updates=5", "--set", "sac_updates_per_iter=5",
            "--set", "eval_episodes=4"]
    run([smm, "train", "--target", "pusher-sin-trace", "--env-steps", "800", "--run-dir", "runs/draw",
         "--no-progress", *tiny], cwd=work, env=env)
    config = json.loads((work / "runs" / "draw" / "config.json").read_text())
    assert (config["env"], config["target_name"]) == ("pusher-draw", "pusher-sin-trace")
    metrics = json.loads(run([smm, "eval", "runs/draw", "--episodes", "3", "--json"], cwd=work, env=env).stdout)
    assert metrics["env_steps"] >= 800 and 0 <= metrics["precision"] <= 1 and metrics["episodes"] == 3
    video = run([smm, "render", "runs/draw", "--out", "draw.gif"], cwd=work, env=env)
    if "MUJOCO_GL" in video.stderr and "not usable" in video.stderr:  # no EGL on this machine
        pytest.skip(video.stderr.strip())
    assert (work / "draw.gif").read_bytes()[:6] == b"GIF89a"
