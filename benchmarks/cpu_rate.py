"""The rate helpers the throughput benchmarks share."""

from __future__ import annotations

import time
from typing import Callable

import torch


def cpu_rate(fn: Callable[[], object], items_per_call: int, seconds: float) -> float:
    """Items per second of this thread's CPU time (`time.thread_time`) over calls of `fn` for at least `seconds`,
    after one warm-up call. CPU time, not wall-clock: on a shared machine the wall clock only says how much of a core
    the benchmark was given."""
    fn()
    n, start = 0, time.thread_time()
    while True:
        fn()
        n += items_per_call
        elapsed = time.thread_time() - start
        if elapsed >= seconds:
            return n / elapsed


def matmul_rate(rows: int, width: int, seconds: float, dtype: torch.dtype = torch.float32) -> float:
    """FLOP/s of a [rows, width] x [width, width] matmul on this thread: the rate behind the FLOP bounds."""
    x, w = torch.randn(rows, width, dtype=dtype), torch.randn(width, width, dtype=dtype)
    return cpu_rate(lambda: x @ w, 2.0 * rows * width * width, seconds)
