"""
The fault campaign's localhost CAN bus and the priority of its simulated world (issue 16).

python-can's ``virtual`` bus lives inside one process; for processes to share one, the campaign
serves it on 127.0.0.1 with python-can-remote (a websocket server, never another machine).  The
bus and the simulated drives and chair stand for hardware, which does not starve with the
chair's computer: they run under ``SCHED_FIFO`` at :data:`WORLD_PRIORITY` when the process may,
above the stack's own real-time threads; the processes it starts begin at normal priority.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys

from wheelchair_control.nodes.common import poll_until

#: Priority of the world (bus server, drives, chair, sampler) under ``SCHED_FIFO``: above the
#: bridge's 80 (``config/can_bridge.yaml``) and the controller's 70.
WORLD_PRIORITY = 90


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return int(s.getsockname()[1])


def _listening(port: int) -> bool:
    try:
        socket.create_connection(('127.0.0.1', port), 0.1).close()
        return True
    except OSError:
        return False


class LocalBusServer:
    """A python-can-remote server of one ``virtual`` channel on 127.0.0.1 (a process)."""

    def __init__(self, timeout_s: float = 15.0) -> None:
        try:
            import can_remote  # noqa: F401 - the server below runs it as a module
        except ImportError as err:
            raise RuntimeError('the process deployment needs python-can-remote (pip install '
                               'python-can-remote; requirements.txt pins it, rosdep has no '
                               f'key for it): {err}') from err
        self.port = _free_port()
        self.url = f'ws://127.0.0.1:{self.port}/'
        self.process = subprocess.Popen(
            [sys.executable, '-m', 'can_remote', '--interface', 'virtual', '--channel',
             f'faults-{os.getpid()}-{self.port}', '--host', '127.0.0.1', '--port',
             str(self.port)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            preexec_fn=_world_priority)
        if not poll_until(lambda: _listening(self.port), timeout_s, 0.02):
            self.close()
            raise RuntimeError('the localhost CAN bus server did not start')

    def close(self) -> None:
        """Stop the server."""
        self.process.terminate()
        try:
            self.process.wait(5.0)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()


def _world_priority() -> None:
    """Put the calling process at :data:`WORLD_PRIORITY` if it may (a ``preexec_fn``)."""
    enter_world_priority()


def enter_world_priority() -> bool:
    """
    Put this process at ``SCHED_FIFO`` :data:`WORLD_PRIORITY`; its later threads inherit it.

    Call before rclpy starts its threads.  Not with ``SCHED_RESET_ON_FORK``: Linux resets
    every new thread with it too (a first version left the simulated drives' threads at normal
    priority).  The processes the campaign starts reset themselves (:func:`normal_priority`).
    Returns False when the process may not (the world then starves with the stack under load).
    """
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(WORLD_PRIORITY))
        return True
    except (PermissionError, OSError):
        return False


def normal_priority() -> None:
    """Put the calling process at ``SCHED_OTHER`` (a ``preexec_fn``: the stack, a load)."""
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except OSError:
        pass
