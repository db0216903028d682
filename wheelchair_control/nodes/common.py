"""
What every node executable shares: the Jazzy-safe ``main()`` and QoS profiles.

``run_node(NodeClass, args)`` is the body of each executable's ``main()``: ``rclpy.init``; the
node built inside ``try``; ``KeyboardInterrupt`` and ``ExternalShutdownException`` end it
quietly; a :class:`ConfigError` at start-up prints one line naming the parameter and exits
with status 2; ``finally`` destroys the node and calls ``rclpy.try_shutdown()``.  The node spins
on :func:`make_executor`'s executor: :class:`~.lean_executor.LeanExecutor` (a small cost per
wake), or rclpy's ``SingleThreadedExecutor`` with ``WHEELCHAIR_CONTROL_EXECUTOR=rclpy`` in the
environment.
"""

from __future__ import annotations

import os
import sys
import time
from typing import Any, Callable, Sequence

import rclpy
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from wheelchair_control.core.errors import ConfigError
from wheelchair_control.core.params import NodeSpec
from wheelchair_control.nodes.lean_executor import LeanExecutor

#: Exit status of a node stopped by bad configuration.
EXIT_CONFIG_ERROR = 2
#: The environment variable that chooses the executor of the node executables.
EXECUTOR_ENV = 'WHEELCHAIR_CONTROL_EXECUTOR'
#: Its values.
EXECUTORS = ('lean', 'rclpy')


def make_executor(context: Any = None) -> Executor:
    """
    Return the executor of a node executable: ``$WHEELCHAIR_CONTROL_EXECUTOR``, default lean.

    ``lean``: :class:`~.lean_executor.LeanExecutor`; ``rclpy``: rclpy's
    ``SingleThreadedExecutor``.  Another value raises :class:`ConfigError` naming the variable.
    """
    choice = os.environ.get(EXECUTOR_ENV, 'lean').strip().lower() or 'lean'
    if choice not in EXECUTORS:
        raise ConfigError(f'{EXECUTOR_ENV}={choice!r}: expected one of {", ".join(EXECUTORS)}')
    if choice == 'rclpy':
        return SingleThreadedExecutor(context=context)
    return LeanExecutor(context=context)


def poll_until(predicate: Callable[[], bool], timeout_s: float, period_s: float = 0.01) -> bool:
    """Poll ``predicate`` every ``period_s`` [s] until it holds or ``timeout_s`` [s] passes."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(period_s)
    return predicate()


def reliable(depth: int) -> QoSProfile:
    """Return a reliable, volatile QoS of ``depth``: every topic of the package but the latched."""
    return QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def latched() -> QoSProfile:
    """Return the transient-local QoS of ``reference_path`` and the status topics (depth 1)."""
    return QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def usage(spec: NodeSpec, summary: str) -> str:
    """Return the ``--help`` text of a node executable: what it does and every parameter."""
    lines = [f'usage: {spec.node_name} [--ros-args --params-file FILE.yaml -p NAME:=VALUE ...]',
             '', summary, '', 'parameters:']
    for p in spec.params:
        flag = ' (read-only)' if p.read_only else ''
        lines.append(f'  {p.name} ({p.type}, default {p.default!r}){flag}: {p.describe()}')
    return '\n'.join(lines)


def run_node(factory: Callable[[], Node], args: Sequence[str] | None = None,
             spec: NodeSpec | None = None, summary: str = '') -> int:
    """
    Initialise rclpy, spin the node that ``factory`` builds until shut down; return the status.

    Parameters
    ----------
    factory:
        Builds the node (called after ``rclpy.init``).
    args:
        Command-line arguments (``None``: ``sys.argv``), ``--ros-args`` included.
    spec, summary:
        For ``--help`` (before any ``--ros-args``): print :func:`usage` and return 0.

    """
    argv = list(sys.argv if args is None else args)
    own = argv[:argv.index('--ros-args')] if '--ros-args' in argv else argv
    if spec is not None and ('--help' in own or '-h' in own):
        print(usage(spec, summary))
        return 0
    return spin_nodes(argv, lambda: [factory()])


def spin_nodes(argv: Sequence[str], build: Callable[[], Sequence[Node]]) -> int:
    """
    Initialise rclpy with ``argv``, spin the nodes ``build`` returns until shut down.

    One executor (:func:`make_executor`) runs them all; they are destroyed in reverse order.
    A :class:`ConfigError` prints one line and returns :data:`EXIT_CONFIG_ERROR`; SIGINT or an
    external shutdown returns 0.
    """
    rclpy.init(args=list(argv))
    nodes: Sequence[Node] = ()
    executor = None
    status = 0
    try:
        executor = make_executor()
        nodes = build()
        for node in nodes:
            executor.add_node(node)
        executor.spin()
    except ConfigError as err:
        print(f'configuration error: {err}', file=sys.stderr)
        status = EXIT_CONFIG_ERROR
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if executor is not None:
            executor.shutdown()
        for node in reversed(nodes):
            node.destroy_node()
        rclpy.try_shutdown()
    return status
