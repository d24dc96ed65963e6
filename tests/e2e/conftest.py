"""Fixtures that start a real `sim` process on an ephemeral loopback port (e2e only)."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

_LISTENING = re.compile(r"^sim: listening on tcp:(?P<host>[0-9.]+):(?P<port>\d+)$")


@dataclass
class SimProcess:
    """A running `python -m sim serve` and where it listens; `stop()` returns its stderr."""

    proc: subprocess.Popen
    host: str
    port: int
    stderr_path: Path

    @property
    def address(self) -> str:
        return f"tcp:{self.host}:{self.port}"

    def stop(self) -> tuple[int, str]:
        """SIGTERM, wait, and return (exit status, everything it wrote to stderr)."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=10.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return self.proc.returncode, self.stderr_path.read_text()


def start_sim(*args: str) -> SimProcess:
    """Start `python -m sim serve --port 0 --speed max ARGS` and wait for its listening line."""
    stderr_file = tempfile.NamedTemporaryFile(  # noqa: SIM115 - lives as long as the process
        prefix="sim-e2e-", suffix=".stderr", delete=False
    )
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [sys.executable, "-m", "sim", "serve", "--port", "0", "--speed", "max", *args],
        stdout=subprocess.PIPE,
        stderr=stderr_file,
        stdin=subprocess.DEVNULL,
        text=True,
        env=env,
        cwd=Path(__file__).resolve().parents[2],
    )
    assert proc.stdout is not None
    line = proc.stdout.readline().strip()  # blocks until the line or exit
    match = _LISTENING.match(line)
    if match is None:
        proc.kill()
        proc.wait()
        err = Path(stderr_file.name).read_text()
        raise RuntimeError(f"sim did not start: stdout {line!r}, stderr:\n{err}")
    return SimProcess(proc, match["host"], int(match["port"]), Path(stderr_file.name))


@pytest.fixture
def sim_process() -> Iterator:
    """Factory: `sim_process(*args)` starts a sim; every one started is stopped at teardown."""
    started: list[SimProcess] = []

    def factory(*args: str) -> SimProcess:
        sim = start_sim(*args)
        started.append(sim)
        return sim

    yield factory
    for sim in started:
        sim.stop()
        sim.stderr_path.unlink(missing_ok=True)
