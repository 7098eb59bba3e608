"""Viewing a composed graph from inside its process, as the in-process recorder records it:
the control thread's side (the viewer process is :mod:`.sink`). It imports nothing of the
viewer's own (foxglove, the bridge): the graph's process stays as light as without it."""
from __future__ import annotations

import json
import subprocess
import sys

from pmlsm_msgs_py.contract import topics
from pmlsm_msgs_py.recording.tap import Decimator, ProcessRecorder
from pmlsm_msgs_py.recording.writer_process import run_as_usual
from pmlsm_msgs_py.core.errors import OperationError

#: Where a viewer listens by default (loopback only: pass ``--host`` to serve a network).
DEFAULT_HOST, DEFAULT_PORT = '127.0.0.1', 8765
#: The default display rate of each control topic, Hz (``--full-rate``: every message).
DEFAULT_RATE_HZ = 100.0
#: The viewer process's niceness. Not idle CPU time only, as the bag writer's: on a loaded
#: machine a viewer on idle time never got to start its server (two CPU hogs, 2026-12-18);
#: at nice 10 it takes a tenth of a busy core's share at most, and a lagging view drops
#: batches instead of making the graph wait.
VIEWER_NICE = 10


def view_decimator(rate_hz: float) -> Decimator:
    """A viewer's decimation: ``rate_hz`` messages per topic and second (0: all), the faults all."""
    return Decimator(rate_hz, exempt=frozenset({topics.FAULTS}))


class ViewTap(ProcessRecorder):
    """The in-process tap of a viewer (module docstring); ``rate_hz`` 0 is full rate."""

    label = 'viewer'
    process_name = 'viewer'

    def __init__(self, topic_names: list[str], host: str = DEFAULT_HOST, port: int = DEFAULT_PORT,
                 rate_hz: float = DEFAULT_RATE_HZ) -> None:
        self.host, self.port, self.rate_hz = host, port, rate_hz
        config = json.dumps({'host': host, 'port': port})
        self._start([sys.executable, '-m', 'pmlsm_sim.view.sink', config], topic_names, lossy=True,
                    decimator=view_decimator(rate_hz), nice=VIEWER_NICE)

    def summary(self) -> str:
        rate = f'{self.rate_hz:g} Hz per topic' if self.rate_hz > 0 else 'full rate'
        return (f'streamed to Foxglove on ws://{self.host}:{self.port} at {rate}; {self.dropped} messages not '
                'streamed (decimated, or the viewer behind)')

    def close(self, timeout_s: float = 3.0) -> dict[str, int]:
        """End the stream now (a view, not a bag): what the viewer has not taken is dropped,
        the pipe is closed, and the viewer has ``timeout_s`` to stop and give its counts (a
        stop of the graph must not wait for a viewer behind on a loaded machine).

        :raises RuntimeError: the viewer failed, or did not stop in time (it is killed).
        """
        with self._send_lock:
            self._closed = True
            self._lost += len(self._pending) + sum(self._unsent_counts)
            self._pending.clear()
            self._unsent.clear()
            self._unsent_counts.clear()
            self._unsent_bytes = 0
        run_as_usual(self._process.pid)
        try:
            out, _ = self._process.communicate(timeout=timeout_s)     # closes the pipe: its end
        except subprocess.TimeoutExpired:
            self._process.kill()
            self._process.wait()
            raise OperationError(f'viewer: it did not stop within {timeout_s:g} s and was killed') from None
        return self._sink_counts(out)

