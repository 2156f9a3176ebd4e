"""What several test files share: the CLI in a subprocess, polling for a condition, and skipping where no OpenGL
backend renders."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest


class Cli:
    """`smm-studio` in a subprocess of this test's Python (the package under test, not whatever is on PATH)."""

    @staticmethod
    def argv(*args) -> list[str]:
        """The command line, for Popen."""
        return [sys.executable, "-m", "smm_studio", *map(str, args)]

    def __call__(self, *args, cwd=None, env=None, check: bool = True, timeout: float = 300):
        """Run it to its end; `check` fails the test (with the end of stderr) unless it exited 0."""
        result = subprocess.run(self.argv(*args), capture_output=True, text=True, cwd=cwd, env=env, timeout=timeout)
        if check:
            assert result.returncode == 0, result.stderr[-3000:]
        return result


@pytest.fixture(scope="session")
def smm() -> Cli:
    return Cli()


def _wait_for(predicate, timeout: float = 90.0, what: str = "condition", proc: subprocess.Popen | None = None):
    """Poll `predicate` until it returns something truthy and return that; fail after `timeout` seconds, or at
    once when `proc` (the process that should make it true) has exited."""
    deadline = time.monotonic() + timeout
    while not (value := predicate()):
        if proc is not None:
            assert proc.poll() is None, f"process exited early with status {proc.returncode} (waiting for {what})"
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.05)
    return value


@pytest.fixture(scope="session")
def wait_for():
    return _wait_for


@pytest.fixture(scope="session")
def gl_backend():
    """Skip (with the reason) where no OpenGL backend works at all, as on a machine without EGL libraries."""
    from smm_studio import UserError
    from smm_studio.envs.frames import FrameRenderer

    try:
        with FrameRenderer("pusher-draw", 32, 24):
            pass
    except UserError as error:
        pytest.skip(str(error))
