"""
Helpers of the node tests (no tests here): ROS domains, contexts, node processes, spinning.

Every ROS test keeps DDS on loopback (conftest sets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST)
and runs in a ROS domain of its own, which the processes it starts inherit.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path
import random
import signal
import subprocess
import sys
import time
from typing import Callable, Iterator, Sequence

import rclpy
from rclpy.context import Context
from rclpy.executors import Executor, SingleThreadedExecutor

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / 'config'
PACKAGE = 'wheelchair_control'
#: Wall-time limits of the waits in the tests [s] (generous: CI runners are slow).
DISCOVERY_TIMEOUT_S = 30.0
STOP_TIMEOUT_S = 10.0

_used_domains: set[int] = set()


def executable_dirs() -> list[Path]:
    """
    Return the directories to look for the package's executables in, in the order searched.

    1. ``<prefix>/lib/wheelchair_control`` of the package's install prefix in the ament index
       (``AMENT_PREFIX_PATH``): where ``colcon build`` installs them and ``ros2 run`` finds them;
    2. the directory of ``sys.executable``: a venv's console scripts (``make``, ``pip -e``);
    3. each directory on ``PATH``.
    """
    dirs: list[Path] = []
    try:
        from ament_index_python.packages import get_package_prefix
        dirs.append(Path(get_package_prefix(PACKAGE)) / 'lib' / PACKAGE)
    except (ImportError, LookupError, OSError):
        pass  # no ament index here, or the package is not in it
    dirs.append(Path(sys.executable).parent)
    dirs.extend(Path(entry) for entry in os.environ.get('PATH', '').split(os.pathsep) if entry)
    return dirs


def find_executable(name: str) -> Path:
    """Return the path of the package's executable ``name`` (see :func:`executable_dirs`)."""
    for directory in executable_dirs():
        candidate = directory / name
        if candidate.is_file() and os.access(candidate, os.X_OK):
            return candidate
    raise FileNotFoundError(f'executable {name!r} of {PACKAGE} not found in the ament index, '
                            f'{Path(sys.executable).parent} or PATH: install the package (make '
                            'venv, or colcon build and source install/setup.bash)')


def fresh_domain() -> int:
    """Return a ROS domain id (1..100) not used before by this test session."""
    rng = random.SystemRandom()
    session = int(os.environ.get('ROS_DOMAIN_ID', '0'))
    while True:
        domain = rng.randint(1, 100)
        if domain != session and domain not in _used_domains:
            _used_domains.add(domain)
            return domain


def ros_env(domain: int) -> dict[str, str]:
    """Return the environment of a node process in ``domain`` (DDS on loopback)."""
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(domain)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['PYTHONUNBUFFERED'] = '1'
    return env


@contextlib.contextmanager
def ros_context(domain: int) -> Iterator[Context]:
    """Initialise a fresh rclpy context in ``domain``; shut it down afterwards."""
    context = Context()
    rclpy.init(context=context, domain_id=domain)
    try:
        yield context
    finally:
        context.try_shutdown()


def spin_until(executor: Executor, done: Callable[[], bool], timeout_s: float,
               what: str = 'condition') -> None:
    """Spin ``executor`` until ``done()``; fail the test after ``timeout_s`` of wall time."""
    deadline = time.monotonic() + timeout_s
    while not done():
        if time.monotonic() > deadline:
            raise AssertionError(f'timed out after {timeout_s:g} s waiting for {what}')
        executor.spin_once(timeout_sec=0.02)


def spin_for(executor: Executor, seconds: float) -> None:
    """Spin ``executor`` for ``seconds`` of wall time."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.01)


def executor_for(context: Context) -> SingleThreadedExecutor:
    """Return a single-threaded executor of ``context``."""
    return SingleThreadedExecutor(context=context)


class NodeProcess:
    """
    An installed node executable run as a separate process; stopped with SIGINT.

    Output goes to ``log_dir / <name>.log``; :meth:`output` returns it for failure messages.
    """

    def __init__(self, executable: str, args: Sequence[str], domain: int, log_dir: Path,
                 name: str | None = None) -> None:
        self.name = name or executable
        self.log_path = log_dir / f'{self.name}.log'
        self._log = open(self.log_path, 'wb')
        self.process = subprocess.Popen([str(find_executable(executable)), *args],
                                        env=ros_env(domain), stdout=self._log,
                                        stderr=subprocess.STDOUT)

    def output(self) -> str:
        """Return what the process printed so far."""
        self._log.flush()
        return self.log_path.read_text(errors='replace')

    def stop(self) -> int:
        """Stop the process (SIGINT, then SIGKILL) and return its exit status."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
            try:
                self.process.wait(STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(STOP_TIMEOUT_S)
        self._log.close()
        return self.process.returncode


@contextlib.contextmanager
def node_processes() -> Iterator[list[NodeProcess]]:
    """Yield a list to append :class:`NodeProcess` es to; all are stopped at the end."""
    processes: list[NodeProcess] = []
    try:
        yield processes
    finally:
        for proc in reversed(processes):
            proc.stop()
