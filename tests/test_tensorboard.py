"""Every metrics row reaches TensorBoard: read back with tensorboard's own event reader, also after a resume that
goes back to an older checkpoint (the rows it trains again replace the old ones)."""

import math

from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from smm_studio.fmax.trainer import Trainer, open_tensorboard
from smm_studio.launch import create_training_run

TINY = dict(warmup_steps=960, eval_every_steps=480, initial_disc_updates=5, num_envs=8, steps_per_iter=480,
            sac_updates_per_iter=5, eval_episodes=4, checkpoint_every_s=1e9)


def scalars(run) -> dict[str, list[tuple[int, float]]]:
    """Tag -> every (step, value) event the reader keeps, in step order (duplicates included)."""
    events = EventAccumulator(str(run.tb_dir), size_guidance={"scalars": 0})  # 0: keep every event
    events.Reload()
    return {tag: sorted((e.step, e.value) for e in events.Scalars(tag)) for tag in events.Tags()["scalars"]}


def assert_tensorboard_matches_metrics(run):
    rows = run.metrics()
    logged = scalars(run)
    numeric = {k for row in rows for k, v in row.items() if isinstance(v, (int, float)) and k != "env_steps"}
    assert numeric and set(logged) == numeric
    for key in numeric:
        assert [step for step, _ in logged[key]] == [row["env_steps"] for row in rows], key  # one event per row
        for (_, value), row in zip(logged[key], rows):
            assert math.isclose(value, row[key], rel_tol=1e-6, abs_tol=1e-6), key


def test_every_metrics_row_is_a_tensorboard_scalar_even_after_resuming_from_an_older_checkpoint(tmp_path):
    run = create_training_run(tmp_path, "infinity", env_steps=1920, overrides=TINY)
    Trainer(run).train()
    assert_tensorboard_matches_metrics(run)
    assert {"precision", "recall", "chamfer", "kl_policy_target", "disc_loss", "mean_reward"} <= set(scalars(run))

    run.write_config(run.config() | {"env_steps": 2880})
    Trainer(run, resume=True).train()
    assert [r["env_steps"] for r in run.metrics()][-3:] == [1920, 2400, 2880]
    # The newest checkpoint is lost (a crash): resuming goes back to 1920 and trains 2400 and 2880 again.
    for path in run.checkpoints_dir.glob("ckpt_000000002880.*"):
        path.unlink()
    before = dict(scalars(run)["precision"])
    run.write_config(run.config() | {"env_steps": 3360})
    trainer = Trainer(run, resume=True)
    assert trainer.agent.counters["env_steps"] == 1920
    trainer.train()
    assert_tensorboard_matches_metrics(run)
    after = dict(scalars(run)["precision"])
    assert sorted(after) == [960, 1440, 1920, 2400, 2880, 3360]
    assert {s: after[s] for s in (960, 1440, 1920)} == {s: before[s] for s in (960, 1440, 1920)}


def test_a_writer_opened_in_the_same_second_is_read_after_the_older_file(tmp_path, monkeypatch):
    # Per-process writer counters 9 then 10: by name "...10" sorts before "...9", so without care TensorBoard would
    # read the newer file first and let the older file's purge hide the newer events.
    from tensorboard.summary.writer import event_file_writer

    monkeypatch.setattr(event_file_writer._global_uid, "_value", 9)
    older = open_tensorboard(tmp_path, purge_step=1)
    for step in (1, 2, 3):
        older.add_scalar("x", 0.0, global_step=step)
    older.close()
    newer = open_tensorboard(tmp_path, purge_step=2)  # a resume from step 1 writes 2 and 3 again
    for step in (2, 3):
        newer.add_scalar("x", 1.0, global_step=step)
    newer.close()
    events = EventAccumulator(str(tmp_path), size_guidance={"scalars": 0})
    events.Reload()
    assert sorted((e.step, e.value) for e in events.Scalars("x")) == [(1, 0.0), (2, 1.0), (3, 1.0)]
