"""The task registry (each env spec's `task`) agrees with itself and with its readers: each task's measures are what
its function returns, each has a mode, a sweep may optimise each, and the studio plots each."""

from __future__ import annotations

import numpy as np
import pytest

from smm_studio.envs import (ENV_NAMES, describe_task, evaluation_rank, get_spec, task_metrics, task_modes, task_of,
                             tasks)


def test_the_envs_with_a_task_are_the_paper_tasks():
    assert sorted(tasks()) == ["fetch-push", "pusher-push"]


@pytest.mark.parametrize("env", sorted(tasks()))
def test_a_tasks_measures_are_the_keys_its_function_returns_each_with_a_mode(env):
    task = task_of(env)
    rollouts = np.random.default_rng(0).normal(size=(3, 5, len(get_spec(env).feature_names)))
    row = task_metrics(env, rollouts)
    assert set(row) == set(task.modes) and task_modes(env) == task.modes
    assert set(task.modes.values()) <= {"max", "min"}
    assert describe_task(env, row) == task.describe(row) != ""


def test_envs_without_a_task_have_no_measures():
    for env in set(ENV_NAMES) - set(tasks()):
        assert task_metrics(env, np.zeros((1, 2, 2))) == {} and task_modes(env) == {}
        assert describe_task(env, {"precision": 1.0}) == ""
    assert describe_task("pusher-push", {"precision": 1.0}) == ""  # a row from before its task was measured
    assert task_of("an-env-from-elsewhere") is None and describe_task("an-env-from-elsewhere", {}) == ""


def test_sweeps_and_the_studio_read_every_measure_from_the_registry():
    from smm_studio.studio.monitor import TABLE, TASK_PLOTS
    from smm_studio.sweeps.spec import spec_from_dict

    for env, task in tasks().items():
        assert [name for name, _ in TASK_PLOTS[task.title]] == list(task.modes)
        assert task.headline in TABLE
        for metric, mode in task.modes.items():
            spec = spec_from_dict({"env": env, "minutes": 1, "metric": metric, "params": {"target": "x"}})
            assert spec.mode == mode


def test_evaluations_rank_by_the_tasks_headline_then_by_the_match_score():
    def row(push, box, kl):
        return {"push_success": push, "block_in_box": box, "kl_target_policy": kl, "kl_policy_target": kl}

    rows = [row(0.5, 0.9, 0.1), row(0.9, 0.5, 2.0), row(0.9, 0.5, 1.0), row(0.6, 0.9, 0.5)]
    best = {env: rows.index(max(rows, key=lambda r: evaluation_rank(env, r))) for env in ENV_NAMES}
    assert best == {"point-mass": 0, "pusher-draw": 0, "pusher-push": 2, "fetch-push": 0}
    assert evaluation_rank("point-mass", rows[0]) == (-0.2,)
