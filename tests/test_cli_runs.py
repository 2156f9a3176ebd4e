"""`smm-studio runs list / compare` and `--targets-dir`, on run stores and generator folders made here."""

import os
import textwrap

from smm_studio.launch import create_training_run


def row(env_steps, precision, recall, **extra):
    return {"env_steps": env_steps, "wall_s": env_steps / 1000, "precision": precision, "recall": recall,
            "chamfer": 1.0 - precision, **extra}


def make_store(root):
    """Three runs: one evaluated twice (its first evaluation matched best), one training, one never started."""
    a = create_training_run(root, "infinity", divergence="js", run_id="a-infinity-js", env_steps=9600)
    a.append_metrics(row(4800, 0.9, 0.8))
    a.append_metrics(row(9600, 0.7, 0.6, mass_tv=0.3, mass_tv_floor=0.08))
    a.write_status("finished", env_steps=9600, best={"env_steps": 4800, "precision": 0.9, "recall": 0.8})
    b = create_training_run(root, "spiral", run_id="b-spiral-rkl", minutes=2, overrides={"gamma": 0.95})
    b.append_metrics(row(1920, 0.25, 0.125))
    b.write_status("stopped", env_steps=1920, best={"env_steps": 1920, "precision": 0.25, "recall": 0.125})
    create_training_run(root, env="pusher-draw", run_id="c-pusher")


def test_runs_list_shows_every_run_with_latest_and_best_match(tmp_path, smm):
    make_store(tmp_path / "runs")
    result = smm("runs", "list", "--runs-dir", tmp_path / "runs")
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert lines[0].split() == ["run", "env", "target", "divergence", "state", "env", "steps", "latest", "P/R",
                                "best", "P/R", "mass", "TV/floor"]
    assert lines[2].split() == ["a-infinity-js", "point-mass", "infinity", "js", "finished", "9,600", "0.700/0.600",
                                "0.900/0.800", "@4,800", "0.300/0.080"]
    assert lines[3].split() == ["b-spiral-rkl", "point-mass", "spiral", "rkl", "stopped", "1,920", "0.250/0.125",
                                "0.250/0.125", "@1,920", "-"]  # a run from before the mass measure
    assert lines[4].split() == ["c-pusher", "pusher-draw", "pusher-sin-trace", "rkl", "created", "0", "-", "-", "-"]
    assert "no runs in" in smm("runs", "list", "--runs-dir", tmp_path / "empty").stdout


def test_runs_compare_puts_settings_and_metrics_side_by_side(tmp_path, smm):
    make_store(tmp_path / "runs")
    result = smm("runs", "compare", "a-infinity-js", tmp_path / "runs" / "b-spiral-rkl", "--runs-dir",
                 tmp_path / "runs")
    assert result.returncode == 0, result.stderr
    table = {line.split()[0] + (" " + line.split()[1] if line.startswith(("latest", "best", "budget")) else ""):
             line.split()[-2:] for line in result.stdout.splitlines()[2:]}
    assert result.stdout.splitlines()[0].split() == ["a-infinity-js", "b-spiral-rkl"]
    assert table["target_name"] == ["infinity", "spiral"] and table["horizon"] == ["120", "480"]
    assert table["gamma"] == ["0.9", "0.95"]  # a setting that differs is shown; equal ones are not
    assert "lr" not in table
    assert table["latest precision"] == ["0.7", "0.25"] and table["best precision"] == ["0.9", "0.25"]
    assert table["budget env_steps"] == ["9,600", "-"] and table["budget minutes"] == ["-", "2"]
    missing = smm("runs", "compare", "nosuch", "--runs-dir", tmp_path / "runs", check=False)
    assert missing.returncode == 2 and "is not a run folder" in missing.stderr
    assert len(missing.stderr.splitlines()) == 1


GENERATOR = textwrap.dedent('''
    """A ring for the point-mass."""
    import numpy as np

    ENV = "point-mass"
    HORIZON = 90
    DEFAULT_N = 300
    DESCRIPTION = "ring of radius 5"


    def generate(n, rng):
        a = rng.uniform(0, 2 * np.pi, n)
        return np.stack([5 * np.cos(a), 5 * np.sin(a)], axis=1)
''')


def test_targets_dir_adds_the_users_generators(tmp_path, smm):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "my_ring.py").write_text(GENERATOR)
    listed = smm("targets", "list", "--targets-dir", mine)
    assert listed.returncode == 0, listed.stderr
    assert "infinity" in listed.stdout
    ring = next(line for line in listed.stdout.splitlines() if line.startswith("my-ring"))
    assert "horizon=90" in ring and str(mine / "my_ring.py") in ring
    # The environment variable does the same; a run takes the generator's horizon.
    env = {**os.environ, "SMM_STUDIO_TARGETS_DIR": str(mine)}
    assert "my-ring" in smm("targets", "list", env=env).stdout
    made = smm("targets", "make", "my-ring", "--out", tmp_path / "ring.npz", "--n", "50", env=env)
    assert made.returncode == 0 and "50 samples" in made.stdout
    run = create_training_run(tmp_path / "runs", "my-ring", targets_dir=mine)
    assert run.config()["horizon"] == 90 and run.target().samples.shape == (300, 2)


def test_targets_dir_errors_name_the_problem(tmp_path, smm):
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "infinity.py").write_text(GENERATOR)
    for folder, message in ((tmp_path / "nowhere", "is not a folder"), (bad, "has the name of the built-in")):
        result = smm("targets", "list", "--targets-dir", folder, check=False)
        assert result.returncode == 2 and message in result.stderr and len(result.stderr.splitlines()) == 1
    (bad / "infinity.py").unlink()
    (bad / "broken.py").write_text("ENV = 'point-mass'\n")
    result = smm("targets", "list", "--targets-dir", bad, check=False)
    assert result.returncode == 2 and "does not define HORIZON, DEFAULT_N, DESCRIPTION, generate" in result.stderr
    (bad / "broken.py").write_text("raise RuntimeError('oops')\n")
    result = smm("targets", "make", "broken", "--out", tmp_path / "x.npz", "--targets-dir", bad, check=False)
    assert result.returncode == 2 and "failed to load (RuntimeError: oops)" in result.stderr


def test_the_studio_lists_and_loads_generators_from_its_targets_folder(tmp_path, monkeypatch):
    """`serve --targets-dir DIR` sets SMM_STUDIO_TARGETS_DIR to DIR; the studio's scripted-target list reads it."""
    import viser

    from smm_studio.studio import build_app
    from smm_studio.targets import TARGETS_DIR_ENV

    (tmp_path / "targets").mkdir()
    (tmp_path / "targets" / "my_ring.py").write_text(GENERATOR)
    monkeypatch.setenv(TARGETS_DIR_ENV, str(tmp_path / "targets"))
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        studio = build_app(server, tmp_path / "runs", tmp_path / "targets")
        studio.monitor.close()
        assert "my-ring" in studio.targets.scripted.options
        studio.targets.scripted.value = "my-ring"
        studio.targets.load_scripted.value = True  # a click
        assert studio.ctx.target.name == "my-ring" and studio.ctx.target.horizon == 90
        studio.close()
    finally:
        server.stop()
