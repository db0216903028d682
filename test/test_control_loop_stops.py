"""
Issue 15's defects in the controller, in closed loop on a fake clock (no ROS).

The chair here is the bridge's own limiter (:class:`~wheelchair_control.can.limiter.BodyLimiter`
with the chair file's limits: it integrates each ``accel_cmd`` for its period, and stops at
zero within a step; with no command for ``cmd_timeout_s`` it ramps to zero, as the bridge's
watchdog does) moving C on the exact arc; the pose is the chair's true pose, the odometry its
velocity.  One odometry glitch before a stop reversed the chair, and a pose jump
was tracked; both are caught now, and the limits a braking stop depends on have floors.
"""

from __future__ import annotations

import math

import pytest

from wheelchair_control.can.bridge_params import bridge_config, CAN_BRIDGE
from wheelchair_control.can.limiter import BodyLimiter
from wheelchair_control.core.config import make_trajectory
from wheelchair_control.core.config_files import config_dir
from wheelchair_control.core.control_loop import ControlLoop, Mode
from wheelchair_control.core.errors import ConfigError
from wheelchair_control.core.geometry import integrate_arc
from wheelchair_control.core.param_specs import CONTROLLER, TRAJECTORY_PUBLISHER
from wheelchair_control.core.params import params_for_node
from wheelchair_control.core.trajectories import Reference

PERIOD_S = 0.1
T0, MONO0 = 1000.0, 37.0
#: Speed of a chair that counts as reversing [m/s] (the search's invariant).
REVERSE_MPS = -0.05


def chair_values():
    controller = CONTROLLER.resolve(params_for_node(
        [config_dir() / 'controller_chair.yaml'], 'controller'))
    publisher = TRAJECTORY_PUBLISHER.resolve({
        **params_for_node([config_dir() / 'trajectory_publisher_chair.yaml'],
                          'trajectory_publisher'),
        'trajectory.type': 'line', 'trajectory.speed_mps': 0.6, 'trajectory.length_m': 20.0,
        'trajectory.ramp_s': 1.0})
    bridge = bridge_config(CAN_BRIDGE.resolve(params_for_node(
        [config_dir() / 'can_bridge.yaml'], 'can_bridge')))
    return controller, publisher, bridge


class Chair:
    """ControlLoop, a line reference and the bridge's limiter as the chair (module docstring)."""

    def __init__(self, **controller_values):
        controller, publisher, bridge = chair_values()
        self.loop = ControlLoop({**controller, **controller_values})
        self.loop.on_bridge_state('enabled', now_s=T0, now_mono_s=MONO0)
        self.trajectory = make_trajectory(publisher)
        self.limiter = BodyLimiter(bridge.limits, bridge.geometry)
        self.cmd_timeout_s = bridge.cmd_timeout_s
        self.last_command_s = 0.0
        self.x = self.y = self.theta = 0.0
        self.t = 0.0
        self.speeds: list[float] = []
        self.reversed_m = 0.0

    def times(self):
        return {'now_s': T0 + self.t, 'now_mono_s': MONO0 + self.t}

    def step(self, pose=True, odom=None, pose_offset=(0.0, 0.0), send_odom=True):
        """One control period: inputs, the loop's output through the limiter, the motion."""
        stamp = T0 + self.t
        ref = self.trajectory.sample(self.t)
        self.loop.on_reference(stamp, ref.x, ref.y, ref.theta, ref.v, ref.omega,
                               **self.times())
        v = self.limiter.linear.state.velocity
        w = self.limiter.angular.state.velocity
        if send_odom:
            self.loop.on_odom(stamp, v if odom is None else odom, w, **self.times())
        out = None
        if pose:
            out = self.loop.on_pose(stamp, self.x + pose_offset[0], self.y + pose_offset[1],
                                    self.theta, **self.times())
        timed = self.loop.check_timeouts(T0 + self.t, MONO0 + self.t)
        out = out or timed
        accel = (out.command.v_dot, out.command.omega_dot) if out is not None else (0.0, 0.0)
        if out is not None:
            self.last_command_s = self.t
        stale = self.t - self.last_command_s > self.cmd_timeout_s
        for _ in range(10):  # the bridge's SYNC steps over one accel_cmd period
            sp = (self.limiter.step_towards(PERIOD_S / 10, 0.0, 0.0, stop=True) if stale
                  else self.limiter.step(PERIOD_S / 10, *accel))
            self.x, self.y, self.theta = integrate_arc(self.x, self.y, self.theta, sp.v_m_s,
                                                       sp.omega_rad_s, PERIOD_S / 10)
            self.speeds.append(sp.v_m_s)
            if sp.v_m_s < 0.0:
                self.reversed_m += -sp.v_m_s * PERIOD_S / 10
        self.t += PERIOD_S
        return out

    def track(self, seconds):
        for _ in range(round(seconds / PERIOD_S)):
            self.step()
        assert self.loop.mode is Mode.TRACKING

    @property
    def v(self):
        return self.limiter.linear.state.velocity


@pytest.mark.parametrize('glitch_mps', [1.3, 1.5, 3.0, 9.0])
def test_one_odometry_glitch_before_a_stop_does_not_reverse_the_chair(glitch_mps):
    """
    Item 4: one odometry sample of 1.5 / 3.0 / 9.0 m/s just before the pose was lost.

    Before: the gate admitted up to 10 m/s and the open-loop braking started from it: the chair
    stopped, then reversed 0.15 / 0.49 / 1.67 m at up to -0.4 m/s.  Now a sample beyond what
    the wheels can do (``odom.max_linear_velocity``) is dropped, and one within it (1.3 m/s)
    is forgotten at the next sample: the braking estimate never stays above an encoder
    velocity of the same sign.
    """
    chair = Chair()
    chair.track(6.0)
    assert chair.v == pytest.approx(0.6, abs=0.05)
    chair.step(odom=glitch_mps)  # the glitch, then the pose is gone
    for _ in range(60):
        chair.step(pose=False)
    assert min(chair.speeds) > REVERSE_MPS and chair.reversed_m < 0.01
    assert abs(chair.v) < 0.02 and chair.loop.mode is Mode.IDLE
    if glitch_mps > 1.4:
        assert chair.loop.counters()['odom.absurd'] == 1


@pytest.mark.parametrize('jump', [(2.0, 0.0), (-2.0, 0.0), (0.0, 5.0)],
                         ids=['2 m ahead', '2 m behind', '5 m sideways'])
def test_a_localisation_jump_latches_a_stop(jump):
    """
    Item 5: a pose jump while tracking at 0.6 m/s.

    Before: 2 m ahead reversed at -0.40 m/s, 2 m behind drove at 1.0 m/s, 5 m sideways at
    1.0 m/s and 1.1 rad/s, and tracking went on (the resume tolerance was checked at resume).
    """
    chair = Chair()
    chair.track(6.0)
    v_fault = chair.v
    start = len(chair.speeds)
    for _ in range(50):
        chair.step(pose_offset=jump)
    after = chair.speeds[start:]
    assert max(after) <= v_fault + 0.05 and min(after) > REVERSE_MPS
    assert chair.loop.mode is Mode.IDLE and abs(chair.v) < 0.02
    assert chair.loop.latched_stop is not None
    assert chair.loop.pose_stops == 1
    assert max(abs(w) for w in (chair.limiter.angular.state.velocity,)) < 0.05
    for _ in range(10):  # the jumped pose goes on: no resume without a request
        chair.step(pose_offset=jump)
    assert chair.loop.mode is Mode.IDLE and abs(chair.v) < 0.02


def test_a_small_localisation_correction_is_tracked_on():
    """A 0.1 m correction (AMCL) is within max_pose_jump_m: tracking goes on."""
    chair = Chair()
    chair.track(6.0)
    for _ in range(20):
        chair.step(pose_offset=(0.1, 0.05))
    assert chair.loop.mode is Mode.TRACKING and chair.loop.pose_stops == 0


@pytest.mark.parametrize('name, value', [
    ('limits.linear.max_deceleration', 0.01), ('limits.angular.max_acceleration', 0.01),
    ('braking_timeout_s', 60.0), ('input_timeout_s', 5.0),
    ('max_tracking_error_m', 0.2)])  # below resume_position_tolerance_m
def test_the_limits_of_a_braking_stop_have_floors_and_ceilings(name, value):
    """Item 2: deceleration 0.01 with braking_timeout_s 60 braked 61 s over 23 m."""
    controller, _, _ = chair_values()
    with pytest.raises(ConfigError, match=name):
        CONTROLLER.resolve({**controller, name: value})
    assert CONTROLLER.by_name()['input_timeout_s'].read_only


def test_the_worst_braking_stop_the_parameters_allow_is_bounded():
    """At the floors, from the wheels' top speed: the stop ends before braking_timeout_s."""
    spec = CONTROLLER.by_name()
    decel = spec['limits.linear.max_deceleration'].min_value
    top_mps = 8.0 * 0.17  # limits.wheel.max_velocity x the chair's wheel radius
    assert top_mps / decel < spec['braking_timeout_s'].max_value
    assert math.isfinite(spec['input_timeout_s'].max_value)


class _Standing:
    """A reference that stands still (before a start, after an end, a held plan)."""

    def __init__(self, ref: Reference) -> None:
        self.ref = ref

    def sample(self, t: float) -> Reference:
        return self.ref


@pytest.mark.parametrize('past_m', [0.0, 0.03, 0.06])
def test_at_rest_at_a_reference_that_stands_still_the_chair_stays(past_m):
    """
    At a held reference the chair stays (hold_at_rest); the paper's law backs it up.

    Issue 15's search: the law's -v_b and its last-centimetre corrections backed the chair up.
    """
    held, law = Chair(), Chair(hold_at_rest=False)
    for chair in (held, law):
        a_m = chair.loop.controller.config.a_m
        # the reference's C point past_m behind the chair's C (at 0)
        chair.trajectory = _Standing(Reference(0.0, a_m - past_m, 0.0, 0.0, 0.0, 0.0,
                                               x_c=-past_m, y_c=0.0))
        for _ in range(50):
            chair.step()
    assert held.loop.mode is Mode.TRACKING and held.loop.holds > 0
    assert max(abs(v) for v in held.speeds) == 0.0
    assert math.hypot(held.x, held.y) == 0.0
    # without it, the law moves the chair (the bias compensation alone: -v_b)
    assert max(abs(v) for v in law.speeds) > 0.005


@pytest.mark.parametrize('short_m', [0.03, 0.06])
def test_at_rest_short_of_a_reference_that_stopped_the_chair_goes_on_to_it(short_m):
    """
    A chair that came to rest short of the end of its path covers the rest, then holds.

    Issue 18: the feed-forward lead brakes the chair early, and it came to rest 5-6 cm short of
    a sharp-cornered path's end; the hold at rest kept it there.  It holds once the law asks
    for less than ``standstill_velocity`` (K_x * x_e: within 1 cm at the chair file's K_x 1).
    """
    chair = Chair()
    a_m = chair.loop.controller.config.a_m
    chair.trajectory = _Standing(Reference(0.0, short_m + a_m, 0.0, 0.0, 0.0, 0.0,
                                           x_c=short_m, y_c=0.0))
    for _ in range(100):
        chair.step()
    assert chair.loop.mode is Mode.TRACKING and chair.loop.holds > 0
    assert min(chair.speeds) >= 0.0  # forward only, never past it and back
    k_x = chair.loop.controller.config.itc_gains.k_x
    still = chair.loop._values['standstill_velocity']
    assert abs(chair.x - short_m) <= 1.5 * still / k_x
    # at rest and held in the last second: the hold brakes what is left of its speed
    assert max(abs(v) for v in chair.speeds[-100:]) < 1e-6


def test_on_late_odometry_the_law_runs_on_the_predicted_velocity():
    """
    Encoders 0.4 s late while the chair speeds up: the chair does not outrun its reference.

    On the last encoder velocity as it was, the law saw nothing of what it commanded and pushed
    on (the deployment's can_bridge_odom_lost with issue 18's chair file: +0.055 m/s); the
    velocity its commands predict (as braking uses) keeps it under the reference.
    """
    chair = Chair()
    chair.track(0.6)  # on the line's ramp
    start = len(chair.speeds)
    for _ in range(4):
        chair.step(send_odom=False)
    reference_mps = chair.trajectory.sample(chair.t).v
    assert max(chair.speeds[start:]) <= reference_mps  # before: 0.620 m/s against 0.600
    assert chair.loop.late_odom_steps >= 3
    assert chair.loop.mode is Mode.TRACKING  # within input_timeout_s: it rides through
