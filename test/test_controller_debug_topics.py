"""``debug_topics_every``: the debug topics on every Nth step, ``accel_cmd`` on every one."""

from __future__ import annotations

from geometry_msgs.msg import AccelStamped, TwistStamped, Vector3Stamped
import pytest
from rclpy.parameter import Parameter
from std_msgs.msg import Float64MultiArray
from test_node_controller import ScriptedChair
from test_node_support import (DISCOVERY_TIMEOUT_S, executor_for, fresh_domain, ros_context,
                               spin_until)

from wheelchair_control.core.control_loop import Mode
from wheelchair_control.nodes.common import reliable
from wheelchair_control.nodes.controller import Controller

pytestmark = [pytest.mark.ros, pytest.mark.realtime]

STEPS = 40


@pytest.mark.parametrize('every', [1, 4, 0])
def test_debug_topics_come_every_nth_step(every):
    with ros_context(fresh_domain()) as context:
        controller = Controller(context=context, parameter_overrides=[
            Parameter('debug_topics_every', value=every)])
        chair = ScriptedChair(context=context)
        counts = {'accel_cmd': 0, 'velocity_target': 0, 'tracking_error': 0, 'adaptation': 0}

        def counter(name):
            def count(msg) -> None:
                counts[name] += 1
            return count
        qos = reliable(100)
        chair.create_subscription(AccelStamped, 'accel_cmd', counter('accel_cmd'), qos)
        for name, kind in (('velocity_target', TwistStamped), ('tracking_error', Vector3Stamped),
                           ('adaptation', Float64MultiArray)):
            chair.create_subscription(kind, f'controller/{name}', counter(name), qos)
        executor = executor_for(context)
        executor.add_node(controller)
        executor.add_node(chair)
        try:
            spin_until(executor, lambda: controller.loop.mode is Mode.TRACKING,
                       DISCOVERY_TIMEOUT_S, 'tracking')
            start = dict(counts)
            spin_until(executor, lambda: counts['accel_cmd'] - start['accel_cmd'] >= STEPS,
                       DISCOVERY_TIMEOUT_S, f'{STEPS} commands')
            executor.spin_once(timeout_sec=0.05)
            steps = counts['accel_cmd'] - start['accel_cmd']
            for name in ('velocity_target', 'tracking_error', 'adaptation'):
                got = counts[name] - start[name]
                if every == 0:
                    assert got == 0, name
                else:
                    # every Nth step, give or take the step in flight at each end
                    assert abs(got - steps / every) <= 2, (name, got, steps)
        finally:
            executor.shutdown()
            controller.destroy_node()
            chair.destroy_node()
