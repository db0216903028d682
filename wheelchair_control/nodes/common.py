"""
What every node executable shares: the Jazzy-safe ``main()``, QoS profiles, the callback guard.

``run_node(NodeClass, args)`` is the body of each executable's ``main()``: ``rclpy.init``; the
node built inside ``try``; ``KeyboardInterrupt`` and ``ExternalShutdownException`` end it
quietly; a :class:`ConfigError` at start-up prints one line naming the parameter and exits
with status 2; ``finally`` destroys the node and calls ``rclpy.try_shutdown()``.  The node spins
on :func:`make_executor`'s executor: :class:`~.lean_executor.LeanExecutor` (a small cost per
wake), or rclpy's ``SingleThreadedExecutor`` with ``WHEELCHAIR_CONTROL_EXECUTOR=rclpy`` in the
environment.

:class:`CallbackGuard` is the callback boundary of a node: every subscription, timer, service,
guard-condition and parameter callback runs inside it, so that no exception reaches the
executor, which in ``chair_stack`` runs the controller, the bridge and the trajectory
publisher alike.  :func:`service_guard` makes a service callback of any such guard answer
``success = false`` when it failed.
"""

from __future__ import annotations

from collections import Counter
import contextlib
import functools
import gc
import logging
import os
import signal
import sys
import threading
import time
from typing import Any, Callable, Iterator, Sequence, TypeVar

import rclpy
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from wheelchair_control.can.realtime import apply_realtime
from wheelchair_control.core.errors import ConfigError
from wheelchair_control.core.params import NodeSpec
from wheelchair_control.nodes.lean_executor import LeanExecutor

#: Exit status of a node stopped by bad configuration.
EXIT_CONFIG_ERROR = 2
#: The environment variable that chooses the executor of the node executables.
EXECUTOR_ENV = 'WHEELCHAIR_CONTROL_EXECUTOR'
#: Its values.
EXECUTORS = ('lean', 'rclpy')
#: Least wall time between two error lines of one failing callback [s].
CALLBACK_ERROR_THROTTLE_S = 5.0

_Callback = TypeVar('_Callback', bound=Callable[..., Any])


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


def apply_process_realtime(node: Node, priority: int) -> None:
    """
    Put this process, every thread, under ``SCHED_FIFO`` at ``priority`` (nothing for 0).

    For a node executable whose process is its own (``realtime.priority`` of the controller and
    the trajectory publisher; the bridge's applies to its SYNC thread and one below to the
    rest).  Starved by a busier process, a node sends on inputs gone stale meanwhile and the
    chair stops late (RELIABILITY.md, the deployment's ``cpu_starvation``).  Without the right
    a warning naming what to grant, never a crash.
    """
    if priority <= 0:
        return
    warnings = apply_realtime(priority, (), priority)
    for text in warnings:
        node.get_logger().warning(text)
    if not warnings:
        node.get_logger().info(f'process under SCHED_FIFO priority {priority}')


#: The signals held off while a node stops (a terminal's group SIGINT, then launch's own).
DEFERRED_SIGNALS = (signal.SIGINT, signal.SIGTERM)


@contextlib.contextmanager
def signals_deferred() -> Iterator[list[int]]:
    """
    Hold SIGINT and SIGTERM off while the nodes stop; yield the signals that came meanwhile.

    The stop a node makes at shutdown (the bridge: ramp down, quick stop, disable; each phase
    bounded in time) must not be cut short by the next signal: ``ros2 launch`` forwards a
    second SIGINT after the terminal's, which used to raise ``KeyboardInterrupt`` inside the
    ramp and leave the last moving set-point on the bus.  A signal that comes now is noted on
    stderr and otherwise waits: the stop is bounded, so it ends anyway.  Only the main thread
    can set handlers; elsewhere this does nothing.
    """
    came: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield came
        return

    def note(signum: int, frame: Any) -> None:
        came.append(signum)
        print(f'{signal.Signals(signum).name}: stopping the drives first (bounded in time)',
              file=sys.stderr)

    previous = {sig: signal.signal(sig, note) for sig in DEFERRED_SIGNALS}
    try:
        yield came
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def freeze_heap() -> int:
    """
    Collect, then move every object alive now out of the garbage collector's sight.

    Called once the nodes are built: rclpy, canopen's object dictionaries and numpy leave about
    50,000 long-lived objects, and each full collection walked them all with the GIL held, about
    35 ms on the chair's class of computer, in whichever thread allocated last: the bridge's
    SYNC thread then sent late, and a drive's 100 ms RPDO deadline or the bridge's 0.25 s
    command watchdog could stop the chair nobody asked (BENCHMARKS.md, "The deployed chair
    under a competing load"; ``bench/bench_gc_pause.py``).  Frozen objects are never freed, which
    costs nothing here: they live as long as the process.  Returns how many were frozen.
    """
    gc.collect()
    gc.freeze()
    return gc.get_freeze_count()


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
        freeze_heap()
        executor.spin()
    except ConfigError as err:
        print(f'configuration error: {err}', file=sys.stderr)
        status = EXIT_CONFIG_ERROR
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        with signals_deferred():
            if executor is not None:
                executor.shutdown()
            for node in reversed(nodes):
                node.destroy_node()
            rclpy.try_shutdown()
    return status


class NodeLogHandler(logging.Handler):
    """
    Hand the algorithm layer's Python log records to a node's logger (so to ``/rosout``).

    The ROS-free classes log with :mod:`logging` (the bridge's FAULT, watchdog stops and
    joystick takeovers among them); without this they are bare stderr lines that rqt_console
    and bags never see.  The record's level maps onto the node logger's severities, and the
    node logger's own level decides what is shown.
    """

    def __init__(self, node_logger: Any) -> None:
        super().__init__(logging.DEBUG)
        self._log = node_logger

    def emit(self, record: logging.LogRecord) -> None:
        """Forward one record (never raises: logging must not break a control loop)."""
        try:
            message = record.getMessage()
            level = record.levelno
            if level >= logging.ERROR:
                self._log.error(message)
            elif level >= logging.WARNING:
                self._log.warning(message)
            elif level >= logging.INFO:
                self._log.info(message)
            else:
                self._log.debug(message)
        except Exception:  # noqa: B902 - a log line lost, never an exception in a callback
            self.handleError(record)


def forward_logging(node: Node, *names: str) -> Callable[[], None]:
    """
    Route the Python loggers ``names`` (and their children) to ``node``'s logger.

    Their records then reach ``/rosout`` under the node's name instead of stderr only (they no
    longer propagate to the root logger, which would print them twice).  Returns the function
    that undoes it (call it when the node is destroyed).
    """
    handler = NodeLogHandler(node.get_logger())
    saved = []
    for name in names:
        logger = logging.getLogger(name)
        saved.append((logger, logger.level, logger.propagate))
        logger.addHandler(handler)
        logger.setLevel(logging.DEBUG)
        logger.propagate = False

    def undo() -> None:
        for logger, level, propagate in saved:
            logger.removeHandler(handler)
            logger.setLevel(level)
            logger.propagate = propagate
    return undo


class CallbackGuard:
    """
    The callback boundary of ``node``: an exception of a guarded callback never escapes it.

    ``guard(callback)`` returns the callback to give rclpy.  When the callback raises an
    ``Exception``, the wrapper returns ``None`` and instead: counts it (:meth:`failures`, by
    the callback's name), logs it with the node's logger at ERROR (the first failure of each
    callback at once, then at most one line every ``throttle_s`` with the count meanwhile),
    and calls ``on_failure(name, err)``, the node's safe reaction.  An exception of the
    reaction is logged and counted too (as ``'<name>.reaction'``), never raised.
    ``KeyboardInterrupt`` and ``SystemExit`` pass (they are not ``Exception`` s).

    :meth:`fail_next` is the seam of tests and fault campaigns: the next call of a guarded
    callback of that name raises the given exception inside the boundary.

    Parameters
    ----------
    node:
        Whose logger reports the failures.
    on_failure:
        The safe reaction: called with the callback's name and the exception.
    throttle_s:
        Least wall time between two log lines of one callback [s].

    """

    def __init__(self, node: Node, on_failure: Callable[[str, Exception], None] | None = None,
                 throttle_s: float = CALLBACK_ERROR_THROTTLE_S) -> None:
        self._node = node
        self._on_failure = on_failure
        self._throttle_s = throttle_s
        self._lock = threading.Lock()
        self._counts: Counter[str] = Counter()
        self._logged: dict[str, tuple[float, int]] = {}
        self._inject: dict[str, Exception] = {}

    def __call__(self, callback: _Callback, name: str | None = None) -> _Callback:
        """Return ``callback`` run inside the boundary (``name``: default its ``__name__``)."""
        label = self._label(callback, name)

        @functools.wraps(callback)
        def guarded(*args: Any, **kwargs: Any) -> Any:
            try:
                self._raise_injected(label)
                return callback(*args, **kwargs)
            except Exception as err:  # noqa: B902 - the callback boundary, by design
                self.contain(label, err)
                return None
        return guarded  # type: ignore[return-value]

    def service(self, callback: Callable[[Any, Any], Any], name: str | None = None
                ) -> Callable[[Any, Any], Any]:
        """
        Return the service ``callback`` inside the boundary; it always returns a response.

        When it failed: the response rclpy passed in, with ``success = false`` and the error
        in ``message`` where the service type has them (``std_srvs/Trigger``, ``SetBool``).
        """
        label = self._label(callback, name)

        @functools.wraps(callback)
        def serve(request: Any, response: Any) -> Any:
            try:
                self._raise_injected(label)
                return callback(request, response)
            except Exception as err:  # noqa: B902 - the callback boundary, by design
                self.contain(label, err)
                return failed_response(response, err)
        return serve

    @staticmethod
    def _label(callback: Callable[..., Any], name: str | None) -> str:
        return name or getattr(callback, '__name__', repr(callback)).lstrip('_')

    def _raise_injected(self, label: str) -> None:
        injected = self._inject.pop(label, None)
        if injected is not None:
            raise injected

    def contain(self, name: str, err: Exception) -> None:
        """Count, log (throttled) and react to ``err`` of callback ``name``."""
        with self._lock:
            self._counts[name] += 1
            count = self._counts[name]
            last, logged_count = self._logged.get(name, (-float('inf'), 0))
            now = time.monotonic()
            due = now - last >= self._throttle_s
            if due:
                self._logged[name] = (now, count)
        if due:
            since = count - logged_count - 1
            more = f' ({since} more failure(s) since the last line)' if since > 0 else ''
            self._node.get_logger().error(
                f'callback {name} failed ({count} so far){more}: {type(err).__name__}: {err}')
        if self._on_failure is None:
            return
        try:
            self._on_failure(name, err)
        except Exception as again:  # noqa: B902 - nothing left to try at the boundary
            with self._lock:
                self._counts[f'{name}.reaction'] += 1
            self._node.get_logger().error(
                f'the reaction to the failure of {name} failed too: '
                f'{type(again).__name__}: {again}', throttle_duration_sec=self._throttle_s)

    def failures(self) -> dict[str, int]:
        """Return the failures so far by callback name (and ``'<name>.reaction'``)."""
        with self._lock:
            return dict(self._counts)

    @property
    def total(self) -> int:
        """Return how many callbacks failed (their reactions not counted)."""
        with self._lock:
            return sum(v for k, v in self._counts.items() if not k.endswith('.reaction'))

    def fail_next(self, name: str, err: Exception) -> None:
        """Make the next call of the guarded callback ``name`` raise ``err`` (tests, faults)."""
        self._inject[name] = err


def service_guard(guard: Callable[[Callable[..., Any]], Callable[..., Any]],
                  callback: Callable[[Any, Any], Any]) -> Callable[[Any, Any], Any]:
    """
    Return a service callback run through ``guard`` that always returns a response.

    ``guard`` is a node's own wrapper that runs the callback and contains its exception (the
    controller's, the bridge's); :meth:`CallbackGuard.service` is this for a
    :class:`CallbackGuard`.  When ``callback`` failed, :func:`failed_response`.
    """
    @functools.wraps(callback)
    def serve(request: Any, response: Any) -> Any:
        answered: list[Any] = []
        failure: list[Exception] = []

        @functools.wraps(callback)
        def run(request: Any, response: Any) -> None:
            try:
                answered.append(callback(request, response))
            except Exception as err:  # noqa: B902 - noted for the response, then re-raised
                failure.append(err)
                raise
        guard(run)(request, response)
        if answered:
            return answered[0]
        return failed_response(response, failure[0] if failure else None)
    return serve


def failed_response(response: Any, err: Exception | None) -> Any:
    """Return ``response`` saying ``success = false`` and why, where its type has the fields."""
    if hasattr(response, 'success'):
        response.success = False
    if hasattr(response, 'message'):
        why = f'{type(err).__name__}: {err}' if err is not None else 'see the log'
        response.message = f'failed: {why}'
    return response
