"""The launcher's stop: SIGTERM to all, and a recording fcu is given time to finish its file."""

from __future__ import annotations

import signal
import subprocess
import sys

from gcs import launcher
from gcs.launcher import Child, _stop

# A child that, like a recording fcu, takes a while to finish after SIGTERM and then exits 0.
SLOW_TO_STOP = (
    "import signal, sys, time\n"
    "def term(*_):\n"
    "    time.sleep(2.5)\n"
    "    sys.exit(0)\n"
    "signal.signal(signal.SIGTERM, term)\n"
    "print('up', flush=True)\n"
    "time.sleep(60)\n"
)


def _spawn(name: str, stop_s: float) -> Child:
    proc = subprocess.Popen([sys.executable, "-c", SLOW_TO_STOP], stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None and proc.stdout.readline() == "up\n"
    return Child(name, proc, stop_s=stop_s)


def test_a_child_given_time_finishes_on_its_own_and_a_child_without_is_killed(capsys):
    patient = _spawn("fcu", stop_s=launcher.RECORDING_STOP_S)
    hasty = _spawn("sim", stop_s=1.0)
    _stop([patient, hasty])
    assert patient.proc.returncode == 0  # finished writing, not killed
    assert hasty.proc.returncode == -signal.SIGKILL
    assert "waiting up to" in capsys.readouterr().err


def test_children_that_exit_at_once_are_not_waited_for_or_announced(capsys):
    quick = [
        Child(f"sim{i}", subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"]))
        for i in range(3)
    ]
    _stop(quick)
    assert [c.proc.returncode for c in quick] == [-signal.SIGTERM] * 3
    assert capsys.readouterr().err == ""


def test_recording_stop_time_exceeds_the_recorders_own_wait_for_its_worker():
    from logs import recorder

    assert launcher.RECORDING_STOP_S > recorder._REPLY_TIMEOUT_S
