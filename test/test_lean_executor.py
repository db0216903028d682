"""
:class:`LeanExecutor` on real rclpy and DDS: what rclpy's executor does, with less per wake.

Subscriptions, timers, services, clients, tasks and guard conditions run; entities made or
destroyed while spinning are picked up; ``spin`` ends on shutdown; the node executables spin
on it unless ``WHEELCHAIR_CONTROL_EXECUTOR=rclpy``; a bad value stops them naming it.
"""

from __future__ import annotations

import signal
import subprocess
import threading
import time

from polling import wait_until
import pytest
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from std_msgs.msg import String
from std_srvs.srv import Trigger
from test_node_support import (DISCOVERY_TIMEOUT_S, find_executable, fresh_domain,
                               ros_context, ros_env, spin_for, spin_until, STOP_TIMEOUT_S)

from wheelchair_control.core.errors import ConfigError
from wheelchair_control.nodes.common import EXECUTOR_ENV, make_executor, reliable
from wheelchair_control.nodes.lean_executor import LeanExecutor

pytestmark = [pytest.mark.ros, pytest.mark.realtime]


@pytest.fixture
def rig():
    """Two nodes of one context on a LeanExecutor."""
    with ros_context(fresh_domain()) as context:
        from rclpy.node import Node
        a, b = Node('a', context=context), Node('b', context=context)
        executor = LeanExecutor(context=context)
        executor.add_node(a)
        executor.add_node(b)
        yield a, b, executor
        executor.shutdown()
        a.destroy_node()
        b.destroy_node()


def test_subscription_timer_and_service_run(rig):
    a, b, executor = rig
    got: list[str] = []
    ticks: list[int] = []
    a.create_subscription(String, 'chatter', lambda msg: got.append(msg.data), reliable(50))
    a.create_timer(0.01, lambda: ticks.append(1))
    a.create_service(Trigger, 'ask', lambda req, resp: Trigger.Response(success=True,
                                                                        message='yes'))
    pub = b.create_publisher(String, 'chatter', reliable(50))
    spin_until(executor, lambda: pub.get_subscription_count() > 0, DISCOVERY_TIMEOUT_S,
               'the subscription')
    for i in range(20):
        pub.publish(String(data=str(i)))
    spin_until(executor, lambda: len(got) == 20, DISCOVERY_TIMEOUT_S, 'the messages')
    assert got == [str(i) for i in range(20)]
    spin_for(executor, 0.2)
    assert len(ticks) > 3
    client = b.create_client(Trigger, 'ask')
    assert client.wait_for_service(timeout_sec=DISCOVERY_TIMEOUT_S)
    future = client.call_async(Trigger.Request())
    executor.spin_until_future_complete(future, timeout_sec=DISCOVERY_TIMEOUT_S)
    assert future.done() and future.result().message == 'yes'


def test_entities_made_and_destroyed_while_spinning_are_picked_up(rig):
    a, b, executor = rig
    ticks: list[str] = []
    first = a.create_timer(0.01, lambda: ticks.append('first'))
    spin_until(executor, lambda: 'first' in ticks, DISCOVERY_TIMEOUT_S, 'the first timer')

    def swap() -> None:  # a callback that destroys its own timer and makes another
        a.destroy_timer(swapper)
        a.destroy_timer(first)
        a.create_timer(0.01, lambda: ticks.append('second'))
    swapper = a.create_timer(0.02, swap)
    spin_until(executor, lambda: 'second' in ticks, DISCOVERY_TIMEOUT_S, 'the second timer')
    ticks.clear()
    spin_for(executor, 0.2)
    assert ticks and set(ticks) == {'second'}


def test_tasks_and_guard_conditions_run(rig):
    a, b, executor = rig
    done: list[str] = []
    guard = a.create_guard_condition(lambda: done.append('guard'))
    executor.create_task(lambda: done.append('task'))
    guard.trigger()
    spin_until(executor, lambda: {'task', 'guard'} <= set(done), DISCOVERY_TIMEOUT_S,
               'the task and the guard condition')


@pytest.mark.parametrize('executor_class', [SingleThreadedExecutor, LeanExecutor])
@pytest.mark.parametrize('from_thread', [False, True])
def test_spin_ends_on_shutdown_of_the_context_as_rclpy_does(executor_class, from_thread):
    """From a callback, or from another thread while the executor waits with nothing due."""
    with ros_context(fresh_domain()) as context:
        from rclpy.node import Node
        node = Node('n', context=context)
        executor = executor_class(context=context)
        executor.add_node(node)
        if from_thread:
            threading.Timer(0.2, context.shutdown).start()
        else:
            node.create_timer(0.05, context.shutdown)
        started = time.monotonic()
        try:
            executor.spin()
        except ExternalShutdownException:
            pass
        assert not context.ok() and time.monotonic() - started < STOP_TIMEOUT_S
        executor.shutdown()
        node.destroy_node()


def test_coroutine_callbacks_are_refused(rig):
    a, b, executor = rig

    async def later() -> None:
        pass
    a.create_timer(0.01, later)
    with pytest.raises(TypeError, match='coroutine'):
        spin_for(executor, 1.0)


def test_the_executables_choose_by_environment(monkeypatch):
    monkeypatch.delenv(EXECUTOR_ENV, raising=False)
    with ros_context(fresh_domain()) as context:
        assert isinstance(make_executor(context), LeanExecutor)
        monkeypatch.setenv(EXECUTOR_ENV, 'rclpy')
        chosen = make_executor(context)
        assert type(chosen) is SingleThreadedExecutor
        monkeypatch.setenv(EXECUTOR_ENV, 'events')
        with pytest.raises(ConfigError, match=EXECUTOR_ENV):
            make_executor(context)


def test_a_bad_executor_choice_stops_an_executable_naming_it():
    env = ros_env(fresh_domain())
    env[EXECUTOR_ENV] = 'events'
    proc = subprocess.run([str(find_executable('controller'))], env=env, capture_output=True,
                          text=True, timeout=DISCOVERY_TIMEOUT_S)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert EXECUTOR_ENV in proc.stderr and 'Traceback' not in proc.stderr


def test_an_executable_on_it_stops_on_sigint(tmp_path):
    from test_node_support import NodeProcess
    proc = NodeProcess('trajectory_publisher', [], fresh_domain(), tmp_path)
    try:
        # up: it logs the trajectory at start
        wait_until(lambda: 'trajectory' in proc.output(), DISCOVERY_TIMEOUT_S, period_s=0.1)
        assert proc.process.poll() is None, proc.output()
        started = time.monotonic()
        proc.process.send_signal(signal.SIGINT)
        status = proc.process.wait(STOP_TIMEOUT_S)
        assert status == 0 and time.monotonic() - started < STOP_TIMEOUT_S, proc.output()
    finally:
        proc.stop()


def test_a_task_awaiting_a_service_call_completes_without_spinning_hot(rig):
    a, b, executor = rig
    a.create_service(Trigger, 'ask', lambda req, resp: Trigger.Response(success=True))
    client = b.create_client(Trigger, 'ask')
    assert client.wait_for_service(timeout_sec=DISCOVERY_TIMEOUT_S)
    answers: list[bool] = []

    async def ask() -> None:
        response = await client.call_async(Trigger.Request())
        answers.append(response.success)
    executor.create_task(ask)
    spin_until(executor, lambda: answers == [True], DISCOVERY_TIMEOUT_S, 'the awaited answer')
    wakes = executor.wakes
    spin_for(executor, 0.5)  # nothing pending: the executor sleeps in its wait
    assert executor.wakes - wakes < 60


def test_the_rclpy_internals_it_relies_on_are_there():
    """
    Fails when rclpy changes an internal the lean executor uses (issue 17 item 9).

    The lean executor keeps rclpy's own names: the base class's guard conditions, task list
    and lock, shutdown flag and context, ``_spin_once_impl`` as the one place ``spin`` and
    ``spin_once`` come through, the pybind ``WaitSet``, the entities' ``handle`` methods, the
    subscription's callback type and the future's ``_set_executor``.  On rclpy >= 7.7 the base
    class's ``spin_until_future_complete`` goes through ``_spin_once_until_future_complete``
    instead: this test names the version it was checked against.
    """
    import inspect

    import rclpy
    from rclpy.executors import Executor
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
    from rclpy.subscription import Subscription
    from rclpy.task import Future

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        for name in ('_guard', '_sigint_gc', '_tasks', '_tasks_lock', '_is_shutdown',
                     '_context'):
            assert hasattr(executor, name), name
        executor.shutdown()
    finally:
        rclpy.try_shutdown(context=context)
    assert hasattr(_rclpy, 'WaitSet') and hasattr(_rclpy, 'InvalidHandle')
    for name in ('add_subscription', 'add_timer', 'add_guard_condition', 'wait',
                 'get_ready_entities', 'clear_entities'):
        assert hasattr(_rclpy.WaitSet, name), name
    assert hasattr(Subscription, 'CallbackType')
    assert hasattr(Subscription.CallbackType, 'MessageOnly')
    assert hasattr(Future, '_set_executor')
    source = inspect.getsource(Executor.spin_until_future_complete)
    # rclpy 7.1 spins futures through spin_once_until_future_complete, >= 7.7 through
    # _spin_once_until_future_complete: the lean executor gives both, one method
    name = ('_spin_once_until_future_complete' if '_spin_once_until_future_complete' in source
            else 'spin_once_until_future_complete')
    assert name in source
    assert (LeanExecutor._spin_once_until_future_complete
            is LeanExecutor.spin_once_until_future_complete)


# -- rclpy's semantics for waitables, exceptions and callback groups (issue 17 item 9) -------

class AwaitingWaitable:
    """A waitable on a guard condition whose ``execute`` awaits ``future`` (an action's goal)."""

    @staticmethod
    def make(node, future, group=None):
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        from rclpy.waitable import NumberOfEntities, Waitable

        class _Awaiting(Waitable):

            def __init__(self) -> None:
                super().__init__(group or node.default_callback_group)
                with node.context.handle:
                    self.guard = _rclpy.GuardCondition(node.context.handle)
                self.index = None
                self.started = 0
                self.finished = 0

            def add_to_wait_set(self, wait_set):
                self.index = wait_set.add_guard_condition(self.guard)

            def is_ready(self, wait_set):
                return self.index is not None and wait_set.is_ready('guard_condition',
                                                                    self.index)

            def take_data(self):
                return None

            async def execute(self, taken_data):
                self.started += 1
                await future
                self.finished += 1

            def get_num_entities(self):
                return NumberOfEntities(0, 1, 0, 0, 0, 0)

        waitable = _Awaiting()
        node.add_waitable(waitable)
        return waitable


EXECUTORS = [SingleThreadedExecutor, LeanExecutor]


@pytest.fixture(params=EXECUTORS, ids=lambda c: c.__name__)
def one_node(request):
    """One node on each executor in turn."""
    with ros_context(fresh_domain()) as context:
        from rclpy.node import Node
        node = Node('waitables', context=context)
        executor = request.param(context=context)
        executor.add_node(node)
        yield node, executor
        executor.shutdown()
        node.destroy_node()


def test_a_waitable_awaiting_an_unfinished_future_goes_on_later_without_hanging(one_node):
    from rclpy.task import Future
    node, executor = one_node
    future = Future()
    waitable = AwaitingWaitable.make(node, future)
    waitable.guard.trigger_guard_condition()
    done = threading.Event()

    def spin_a_while() -> None:
        for _ in range(20):
            executor.spin_once(timeout_sec=0.01)
        done.set()
    thread = threading.Thread(target=spin_a_while, daemon=True)
    thread.start()
    assert done.wait(5.0), 'spin_once hung on the awaiting waitable'
    assert (waitable.started, waitable.finished) == (1, 0)
    future.set_result(True)
    spin_until(executor, lambda: waitable.finished == 1, 5.0, 'the waitable to finish')


def test_a_held_exclusive_group_keeps_its_other_callbacks_waiting(one_node):
    from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
    from rclpy.task import Future
    node, executor = one_node
    group = MutuallyExclusiveCallbackGroup()
    future = Future()
    waitable = AwaitingWaitable.make(node, future, group)
    ticks: list[int] = []
    node.create_timer(0.01, lambda: ticks.append(1), callback_group=group)
    other: list[int] = []
    node.create_timer(0.01, lambda: other.append(1))  # another group: runs meanwhile
    waitable.guard.trigger_guard_condition()
    spin_until(executor, lambda: waitable.started == 1, 5.0, 'the waitable to start')
    held_from = len(ticks)
    spin_for(executor, 0.3)
    assert len(ticks) == held_from  # the group is held by the awaiting waitable
    assert len(other) >= 5
    future.set_result(True)
    spin_until(executor, lambda: len(ticks) > held_from, 5.0, 'the group to be free')
    assert waitable.finished == 1


def test_a_raising_callback_does_not_lose_a_guard_condition_ready_with_it(one_node):
    node, executor = one_node
    guarded: list[int] = []
    guard = node.create_guard_condition(lambda: guarded.append(1))

    def boom() -> None:
        raise RuntimeError('a failing callback')
    timer = node.create_timer(0.01, boom)
    guard.trigger()
    time.sleep(0.05)  # the timer is due too: both are ready in the next wake
    with pytest.raises(RuntimeError):
        executor.spin_once(timeout_sec=0.5)
    timer.cancel()
    for _ in range(5):  # rclpy's executor runs the rest of that wake on the next spins
        executor.spin_once(timeout_sec=0.05)
    assert guarded == [1]
