"""nodes.common's callback guard: no exception of a callback reaches the executor (issue 15, 7)."""

from __future__ import annotations

import math
import uuid

from nav_msgs.msg import Odometry, Path
import pytest
from rclpy.node import Node
from std_srvs.srv import Trigger
from test_node_support import CONFIG, DISCOVERY_TIMEOUT_S, fresh_domain, ros_context, \
    spin_until
from test_trajectory_publisher import bad_plan

from wheelchair_control.can.bridge_core import RunState
from wheelchair_control.can.bridge_params import CAN_BRIDGE
from wheelchair_control.can.sim_drive import SimDriveParams
from wheelchair_control.can.sim_drives import start_sim_drives
from wheelchair_control.core.control_loop import Mode
from wheelchair_control.core.param_specs import CONTROLLER, TRAJECTORY_PUBLISHER
from wheelchair_control.core.params import params_for_node
from wheelchair_control.core.reference_publisher import State
from wheelchair_control.nodes.chair_stack import ChairStack
from wheelchair_control.nodes.common import CallbackGuard, make_executor, reliable, \
    service_guard

pytestmark = pytest.mark.ros


@pytest.fixture
def context():
    with ros_context(fresh_domain()) as ctx:
        yield ctx


@pytest.fixture
def node(context):
    node = Node('guarded', context=context)
    yield node
    node.destroy_node()


def test_an_exception_is_contained_counted_and_reacted_to(node):
    reactions = []
    guard = CallbackGuard(node, on_failure=lambda name, err: reactions.append((name, err)))

    def _on_thing(x):
        if x < 0:
            raise ValueError('negative')
        return 2 * x

    wrapped = guard(_on_thing)
    assert wrapped(3) == 6 and guard.total == 0 and reactions == []
    assert wrapped(-1) is None and wrapped(-2) is None
    assert guard.failures() == {'on_thing': 2} and guard.total == 2
    assert [name for name, _ in reactions] == ['on_thing', 'on_thing']
    assert isinstance(reactions[0][1], ValueError)


def test_a_reaction_that_fails_is_contained_and_counted(node):
    def react(name, err):
        raise RuntimeError('the reaction broke too')

    guard = CallbackGuard(node, on_failure=react)
    assert guard(lambda: 1 / 0, name='tick')() is None
    assert guard.failures() == {'tick': 1, 'tick.reaction': 1} and guard.total == 1


def test_fail_next_raises_once_inside_the_boundary(node):
    guard = CallbackGuard(node)
    calls = []
    wrapped = guard(lambda: calls.append(1), name='timer')
    guard.fail_next('timer', RuntimeError('injected'))
    wrapped()
    wrapped()
    assert calls == [1] and guard.failures() == {'timer': 1}


def test_a_failed_service_answers_false_with_the_error(node):
    guard = CallbackGuard(node)

    def _start_srv(request, response):
        response.success, response.message = True, 'started'
        return response

    def _broken_srv(request, response):
        raise KeyError('state')

    ok = guard.service(_start_srv)(Trigger.Request(), Trigger.Response())
    assert ok.success and ok.message == 'started'
    failed = guard.service(_broken_srv)(Trigger.Request(), Trigger.Response())
    assert not failed.success and failed.message == "failed: KeyError: 'state'"
    assert guard.failures() == {'broken_srv': 1}


def test_service_guard_works_with_a_guard_that_returns_nothing(node):
    # the controller's own guard returns None whatever the callback returned
    contained = []

    def own_guard(callback):
        def guarded(*args):
            try:
                callback(*args)
            except Exception as err:  # noqa: B902 - a node's boundary
                contained.append(err)
        return guarded

    def _reset_srv(request, response):
        response.success = True
        return response

    assert service_guard(own_guard, _reset_srv)(Trigger.Request(), Trigger.Response()).success
    assert contained == []


class Planner(Node):
    """Publishes plans, as Nav2 or RViz would, and hears the reference."""

    def __init__(self, **kwargs) -> None:
        super().__init__('planner', **kwargs)
        self.refs: list[Odometry] = []
        self.pub = self.create_publisher(Path, 'plan', reliable(10))
        self.create_subscription(Odometry, 'reference', self.refs.append, reliable(100))


class Localisation(Node):
    """Republishes the bridge's ``odom`` as ``pose`` (a localisation that trusts the wheels)."""

    def __init__(self, **kwargs) -> None:
        super().__init__('localisation', **kwargs)
        self._pub = self.create_publisher(Odometry, 'pose', reliable(10))
        self.create_subscription(Odometry, 'odom', self._pub.publish, reliable(10))


@pytest.mark.realtime
@pytest.mark.slow
def test_a_failing_callback_does_not_end_the_chair_stacks_executor():
    channel = f'chair-stack-guard-{uuid.uuid4().hex}'
    drives = start_sim_drives(channel, [1, 2], params=[SimDriveParams(),
                                                       SimDriveParams(mounted_inverted=True)])
    bridge = params_for_node([CONFIG / 'can_bridge_sim.yaml'], CAN_BRIDGE.node_name)
    bridge.update({'can.channel': channel, 'autostart': True})
    overrides = {
        CAN_BRIDGE.node_name: bridge,
        CONTROLLER.node_name: params_for_node([CONFIG / 'controller_chair.yaml'],
                                              CONTROLLER.node_name),
        TRAJECTORY_PUBLISHER.node_name: {
            **params_for_node([CONFIG / 'trajectory_publisher_chair.yaml'],
                              TRAJECTORY_PUBLISHER.node_name),
            'wait_for_start': False, 'trajectory.type': 'line', 'trajectory.length_m': 50.0},
    }
    try:
        with ros_context(fresh_domain()) as context:
            stack = ChairStack(context=context, overrides=overrides)
            localisation = Localisation(context=context)
            planner = Planner(context=context)
            executor = make_executor(context)
            for n in stack.nodes + [localisation, planner]:
                executor.add_node(n)
            controller, trajectory = stack.controller, stack.trajectory
            try:
                spin_until(executor, lambda: controller.loop.mode is Mode.TRACKING
                           and controller.loop.steps > 20, DISCOVERY_TIMEOUT_S, 'tracking')
                # the plans: before the fix their ValueError / MemoryError left
                # spin_once and ended the executor of all three nodes
                for case in ('nan_orientation', 'infinite_yaw', 'huge_coordinates'):
                    planner.pub.publish(bad_plan(case))
                # (a newer plan supersedes one not built yet: each is refused or superseded)
                counts = trajectory.core.counters
                spin_until(executor, lambda: counts()['plans_refused']
                           + counts()['plans_superseded'] >= 3, DISCOVERY_TIMEOUT_S,
                           'the refusals')
                assert counts()['plans_refused'] >= 1 and trajectory.plans == 0
                # an exception inside a callback: the reference timer, then a plan
                steps = controller.loop.steps
                trajectory.guard.fail_next('tick', RuntimeError('injected into the timer'))
                spin_until(executor, lambda: trajectory.guard.total >= 1,
                           DISCOVERY_TIMEOUT_S, 'the failing tick')
                assert trajectory.state is State.PAUSED  # its reaction: slow to a stop
                trajectory.guard.fail_next('on_plan', MemoryError('injected into a plan'))
                planner.pub.publish(bad_plan('none'))
                spin_until(executor, lambda: trajectory.guard.total >= 2,
                           DISCOVERY_TIMEOUT_S, 'the failing plan')
                assert counts()['plans_refused.error'] == 1
                # the other nodes go on: the controller steps, the bridge stays enabled, the
                # publisher keeps publishing the (pausing) reference
                heard = len(planner.refs)
                spin_until(executor, lambda: controller.loop.steps > steps + 30
                           and len(planner.refs) > heard + 10, DISCOVERY_TIMEOUT_S,
                           'the stack going on')
                assert stack.bridge.run_state is RunState.ENABLED, stack.bridge.fault_reason
                assert trajectory.guard.failures() == {'tick': 1, 'on_plan': 1}
                assert math.isfinite(planner.refs[-1].twist.twist.linear.x)
            finally:
                executor.shutdown()
                planner.destroy_node()
                localisation.destroy_node()
                stack.destroy()
    finally:
        drives.stop()


def test_the_algorithm_layers_log_records_reach_rosout_under_the_node(context, node):
    """Issue 17, 4: the bridge's FAULT and watchdog stops were bare stderr lines."""
    import logging

    from rcl_interfaces.msg import Log

    from wheelchair_control.nodes.common import forward_logging

    probe = Node('rosout_probe', context=context)
    seen = []
    probe.create_subscription(Log, '/rosout', seen.append, 100)
    executor = make_executor(context)
    executor.add_node(node)
    executor.add_node(probe)
    undo = forward_logging(node, 'wheelchair_control.can')
    logger = logging.getLogger('wheelchair_control.can.bridge_core')
    marker = uuid.uuid4().hex
    try:
        def logged():
            logger.error('FAULT, stopping both drives: %s', marker)
            return any(marker in m.msg for m in seen)
        spin_until(executor, logged, DISCOVERY_TIMEOUT_S, 'the record on /rosout')
        record = next(m for m in seen if marker in m.msg)
        assert record.name == node.get_name() and record.level == Log.ERROR
        assert record.msg == f'FAULT, stopping both drives: {marker}'
    finally:
        undo()
        executor.shutdown()
        probe.destroy_node()
    assert logging.getLogger('wheelchair_control.can').propagate  # undone
