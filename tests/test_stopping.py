"""Stop requests from signals (console/stopping.py): what ends ``rehab serve`` and the bus tools."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

from console.stopping import StopRequest

ROOT = Path(__file__).resolve().parents[1]


def test_a_signal_ends_the_wait_and_the_previous_handler_comes_back():
    before = signal.getsignal(signal.SIGUSR1)
    with StopRequest((signal.SIGUSR1,)) as stop:
        assert not stop.wait(0.01)
        os.kill(os.getpid(), signal.SIGUSR1)
        assert stop.wait(30.0) and stop.is_set()
    assert signal.getsignal(signal.SIGUSR1) is before


def test_signals_landing_anywhere_in_a_wait_never_hang_it():
    """Five thousand signals a second for three seconds, landing wherever the main thread is in
    ``clear`` and ``wait``. Built on ``threading.Event``, whose ``set`` in the handler takes the
    lock those hold, the same loop hung within about a second in five runs of five; this one
    must take them all."""
    storm = textwrap.dedent(
        """
        import signal, time
        from console.stopping import StopRequest
        with StopRequest((signal.SIGALRM,)) as stop:
            signal.setitimer(signal.ITIMER_REAL, 0.0002, 0.0002)
            waits, started = 0, time.monotonic()
            while time.monotonic() - started < 3.0:
                stop.clear()  # every signal must be taken again
                waits += stop.wait(0.0)  # no sleep: the signals land inside clear and wait
            signal.setitimer(signal.ITIMER_REAL, 0.0, 0.0)
        print("waits", waits)
        """
    )
    done = subprocess.run(
        [sys.executable, "-c", storm],
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.startswith("waits ") and int(done.stdout.split()[1]) > 100
