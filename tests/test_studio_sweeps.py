"""The studio's Sweeps section on a sweep written to the run store (no Ray needed: the studio reads run folders only),
and the run list's summary cache."""

from __future__ import annotations

import os
import signal
import time

import pytest
import viser

from smm_studio.runs import RunStore
from smm_studio.launch import create_training_run
from smm_studio.studio import build_app
from smm_studio.sweeps.results import write_sweep
from smm_studio.sweeps.spec import spec_from_dict, trial_arguments, trial_name
from smm_studio.studio.sweeps_panel import trial_run_id

# Per evaluation precision, recall and each kNN KL: final match scores -0.5 and -1.2, so infinity ranks first
# although spiral's precision and recall were higher before.
EVALUATIONS = {"infinity": [(0.3, 0.4, 1.0), (0.6, 0.5, 0.25)], "spiral": [(0.9, 0.8, 0.1), (0.2, 0.95, 0.6)]}


@pytest.fixture
def app(tmp_path):
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    studio = build_app(server, tmp_path / "runs", tmp_path / "targets")
    studio.monitor.close()  # tests call poll() themselves
    yield studio
    studio.close()
    server.stop()


def make_sweep(runs_dir, name="demo"):
    spec = spec_from_dict({"env": "point-mass", "env_steps": 20000, "params": {"target": ["infinity", "spiral"]}})
    path = runs_dir / "sweeps" / name
    path.mkdir(parents=True)
    write_sweep(path, spec)
    for index, target in enumerate(["infinity", "spiral"]):
        run = create_training_run(RunStore(path), run_id=trial_name(index, {"target": target}, spec),
                                  **trial_arguments(spec, {"target": target}))
        tgt = run.target()
        for k, (p, r, kl) in enumerate(EVALUATIONS[target]):
            run.append_metrics({"env_steps": 9600 * (k + 1), "precision": p, "recall": r, "kl_target_policy": kl,
                                "kl_policy_target": kl})
        run.write_status("finished", env_steps=19200, wall_s=10.0)
        features = tgt.samples[:200]
        run.save_marginal(19200, features, features[None, :120], keep_snapshot=False)
    return path


def test_sweeps_section_lists_trials_best_first_and_overlays_picked_ones(app, tmp_path):
    make_sweep(tmp_path / "runs")
    app.monitor.poll(full=True)
    panel = app.sweeps
    assert panel.sweep.value == "demo"
    assert "2 of 2 trials" in panel.summary.content and "2 finished" in panel.summary.content
    table = panel.table.content.splitlines()
    assert table[2].startswith("| 1 | 000-infinity |") and table[3].startswith("| 2 | 001-spiral |")
    best, second = trial_run_id("demo", "000-infinity"), trial_run_id("demo", "001-spiral")
    assert list(panel.checks) == [best, second]
    assert panel.checks[best].label == "#1 000-infinity (-0.50)"
    assert app.runs.rows == {}  # trials are not top-level runs

    panel.checks[second].value = True  # a browser ticking it
    assert app.monitor.shown == {second} and app.monitor.focus_run.value == second
    app.monitor.poll(full=True)
    assert second in app.monitor.overlays and app.monitor.overlays[second].root is not None
    assert second in app.monitor.focus_run.options  # still focusable after the list refresh
    assert "| sweeps/demo/001-spiral | finished | 19,200 | 0.2 | 0.95 |" in app.monitor.table.content

    panel.compare.value = True  # "Compare the best 3": both trials, best focused
    assert app.monitor.shown == {best, second} and app.monitor.focus_run.value == best
    app.monitor.poll(full=True)
    rows = app.monitor.table.content.splitlines()[2:]
    assert len(rows) == 2 and all(r.startswith("| sweeps/demo/") for r in rows)

    app.monitor.set_shown(second, False)  # hidden from the monitor side: the sweep's checkbox follows
    assert panel.checks[second].value is False and second not in app.monitor.overlays


def test_run_list_rereads_a_run_only_when_its_files_change(tmp_path):
    store = RunStore(tmp_path / "runs")
    path = make_sweep(tmp_path / "runs")
    run_id = trial_run_id("demo", "001-spiral")
    first = store.summary(run_id)
    assert store.summary(run_id) is first  # unchanged files: the cached summary
    run = store.find(run_id)
    run.append_metrics({"env_steps": 28800, "precision": 0.7, "recall": 0.7})
    again = store.summary(run_id)
    assert again is not first and again.last_metrics["env_steps"] == 28800
    # A running run whose process dies reads as interrupted, though no file changed.
    child = os.fork()
    if child == 0:
        time.sleep(60)
        os._exit(0)
    try:
        run.write_status("running", pid=child, env_steps=28800, wall_s=12.0)
        running = store.summary(run_id)
        assert running.state == "running"
    finally:
        os.kill(child, signal.SIGKILL)
        os.waitpid(child, 0)
    assert store.summary(run_id) is running and running.state == "interrupted"
    assert store.summaries() == [] and path.is_dir()  # sweep trials are not top-level runs


@pytest.mark.parametrize("run_id", ["sweeps/../x", "sweeps/a/..", "other/a/b", "sweeps/a/b/c", "a/b"])
def test_trial_ids_cannot_escape_the_store(tmp_path, run_id):
    from smm_studio import UserError

    with pytest.raises(UserError, match="invalid"):
        RunStore(tmp_path / "runs").find(run_id)
