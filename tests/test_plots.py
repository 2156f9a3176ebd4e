"""The eval plot: a PNG written atomically, also when two processes write the same run's plot at once."""

import multiprocessing

import numpy as np

from smm_studio.plots import save_marginal_png


def _write_plots(path, times: int) -> None:
    rng = np.random.default_rng()
    for _ in range(times):
        save_marginal_png(path, rng.normal(size=(200, 4)), rng.normal(size=(200, 4)), ("a_x", "a_y", "b_x", "b_y"))


def test_two_processes_writing_one_plot_both_succeed_and_leave_no_temp_files(tmp_path):
    """Two `smm-studio eval`s of one run write its eval/marginal.png; each write must use a temp file of its own."""
    path = tmp_path / "eval" / "marginal.png"
    context = multiprocessing.get_context("spawn")
    writers = [context.Process(target=_write_plots, args=(path, 8)) for _ in range(2)]
    for writer in writers:
        writer.start()
    for writer in writers:
        writer.join(timeout=120)
    assert [w.exitcode for w in writers] == [0, 0]
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert [p.name for p in path.parent.iterdir()] == ["marginal.png"]
