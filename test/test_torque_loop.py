"""
Profile torque (mode 4) holds the chair (issue 15, item 6): the speed loop on a fake clock.

``Chair`` is a first-principles model of the chair on a slope (mass, yaw inertia, wheel and
motor inertia, wheel radius, gear, rated torque, slope, rolling resistance): per-mille torques
in, wheel speeds out.  ``SlopeRig`` steps it with :class:`BridgeCore` and the fake drives of
``test_bridge_core``: at each SYNC the drives take the RPDO's torque and sample their wheel
speed, which the bridge sees in the next period (one SYNC period of feedback delay).  Outside
Operation Enabled the drives' brakes hold the wheels.  Deterministic: no ROS, no bus, no sleeping.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
import math

import pytest
from test_bridge_core import FakeDrive, FakeMaster, PERIOD_S

from wheelchair_control.can.bridge_core import BridgeCore, RunState
from wheelchair_control.can.bridge_params import bridge_config, CAN_BRIDGE
from wheelchair_control.can.cia402 import State
from wheelchair_control.can.drive import Feedback
from wheelchair_control.can.joystick import JoystickCommand
from wheelchair_control.can.limiter import WheelSetpoint
from wheelchair_control.can.torque_loop import check_params, TorqueLoop, WheelSpeeds
from wheelchair_control.core.errors import ConfigError

GRAVITY = 9.81
#: A 10 % slope [deg].
TEN_PERCENT_DEG = math.degrees(math.atan(0.1))


@dataclass(frozen=True)
class ChairParams:
    """
    The true chair (SI units); the defaults are the bridge's nominal ones.

    ``slope_deg`` > 0: the chair faces downhill (gravity pulls it forward); < 0: uphill.
    """

    mass_kg: float = 120.0
    yaw_inertia_kg_m2: float = 8.0
    wheel_radius_m: float = 0.17
    wheel_separation_m: float = 0.55
    gear_ratio: float = 20.0
    motor_rated_torque_nm: float = 2.0
    wheel_inertia_kg_m2: float = 0.01  # each wheel with its motor's rotor, at the wheel
    slope_deg: float = 0.0
    rolling_coefficient: float = 0.0  # none: the worst case for holding and for a runaway


class Chair:
    """
    The chair's rigid-body motion along the slope line, driven by its two wheel torques.

    ``derivative(v, omega, torques)`` is the plant, ``advance`` integrates it (semi-implicit
    Euler, 1 ms sub-steps); ``held``: the drives' brakes lock the wheels.
    """

    SUBSTEPS = 10

    def __init__(self, params: ChairParams) -> None:
        self.p = params
        self.v = 0.0
        self.omega = 0.0
        self.x = 0.0
        self.heading = 0.0

    def wheel_torques_nm(self, permille: tuple[float, float],
                         signs: tuple[float, float]) -> tuple[float, float]:
        p = self.p
        return tuple(s * q / 1000.0 * p.motor_rated_torque_nm * p.gear_ratio
                     for q, s in zip(permille, signs))

    def derivative(self, v: float, omega: float,
                   torques_nm: tuple[float, float]) -> tuple[float, float]:
        p = self.p
        r, b = p.wheel_radius_m, p.wheel_separation_m
        slope = math.radians(p.slope_deg)
        mass = p.mass_kg + 2.0 * p.wheel_inertia_kg_m2 / r ** 2
        inertia = p.yaw_inertia_kg_m2 + 2.0 * p.wheel_inertia_kg_m2 * (0.5 * b / r) ** 2
        left, right = (t / r for t in torques_nm)
        gravity = p.mass_kg * GRAVITY * math.sin(slope)
        rolling = (p.rolling_coefficient * p.mass_kg * GRAVITY * math.cos(slope)
                   * math.tanh(v / 0.02))
        return ((left + right + gravity - rolling) / mass,
                (right - left) * 0.5 * b / inertia)

    def advance(self, dt: float, torques_nm: tuple[float, float], held: bool) -> None:
        if held:
            self.v = self.omega = 0.0
            return
        h = dt / self.SUBSTEPS
        for _ in range(self.SUBSTEPS):
            dv, domega = self.derivative(self.v, self.omega, torques_nm)
            self.v += dv * h
            self.omega += domega * h
            self.x += self.v * h
            self.heading += self.omega * h

    def wheel_rad_s(self) -> tuple[float, float]:
        p = self.p
        half = 0.5 * p.wheel_separation_m
        return ((self.v - half * self.omega) / p.wheel_radius_m,
                (self.v + half * self.omega) / p.wheel_radius_m)


class TorqueDrive(FakeDrive):
    """A fake mode-4 drive: it takes the torque target; its velocity is what the chair does."""

    def __init__(self, config, geometry, side):
        super().__init__(config, geometry, side)
        self.spike_rad_s: float | None = None  # the next TPDO reports this wheel speed

    def sample(self, wheel_rad_s, received_mono_s):
        reported = wheel_rad_s if self.spike_rad_s is None else self.spike_rad_s
        self.spike_rad_s = None
        if math.isfinite(reported):
            self.velocity_inc_s = self.geometry.wheel_to_drive_velocity(self.side, reported)
        else:
            self.velocity_inc_s = reported
        self.position_inc += int(self.geometry.wheel_to_drive_velocity(self.side, wheel_rad_s)
                                 * PERIOD_S)
        self.feedback = Feedback(self.config.node_id, 0, self.state, self.position_inc,
                                 self.velocity_inc_s, self.targets[-1] if self.targets else 0,
                                 4, received_mono_s, received_mono_s)
        return self.feedback


class SlopeRig:
    """A core in profile torque, two fake drives and the chair model, on a fake clock."""

    def __init__(self, chair: ChairParams | None = None, feedback_delay_periods: int = 1,
                 **overrides):
        values = CAN_BRIDGE.resolve({'can.interface': 'virtual', 'drives.mode': 'profile_torque',
                                     'drives.allow_profile_torque': True,
                                     **overrides})
        self.config = bridge_config(values)
        geometry = self.config.geometry
        self.master = FakeMaster()
        self.left = TorqueDrive(self.config.left, geometry, 'left')
        self.right = TorqueDrive(self.config.right, geometry, 'right')
        self.core = BridgeCore(self.config, self.master, [self.left, self.right])
        self.chair = Chair(chair or ChairParams())
        self.signs = tuple(-1.0 if inv else 1.0
                           for inv in (geometry.left_inverted, geometry.right_inverted))
        self.delay = feedback_delay_periods
        self.history: list[tuple[float, float]] = []  # wheel speeds at each SYNC
        self.now_s = 1000.0
        self.mono_s = 50.0
        self.t = 0.0
        self.feedback = True
        self.log: list[dict] = []
        for drive in (self.left, self.right):
            drive.last_heartbeat_s = self.mono_s
        self.core.activate(self.now_s, self.mono_s, enable=True)

    @property
    def drives(self):
        return (self.left, self.right)

    def tick(self, n=1):
        for _ in range(n):
            self.now_s += PERIOD_S
            self.mono_s += PERIOD_S
            self.t += PERIOD_S
            for drive in self.drives:
                drive.last_heartbeat_s = self.mono_s
            self.core.step(self.now_s, self.mono_s)  # RPDOs, then SYNC
            # at the SYNC the drives sample their wheels (TPDO2 may lag: ``delay`` periods)
            self.history.append(self.chair.wheel_rad_s())
            sampled = self.history[-min(self.delay, len(self.history))]
            if self.feedback:
                for drive, speed in zip(self.drives, sampled):
                    fb = drive.sample(speed, self.mono_s + 0.001)
                    self.core.on_feedback(fb, self.now_s, self.mono_s + 0.002)
            # ... and take the torque of the RPDO until the next SYNC
            held = any(d.state is not State.OPERATION_ENABLED for d in self.drives)
            permille = tuple(d.targets[-1] if d.targets else 0 for d in self.drives)
            self.chair.advance(PERIOD_S, self.chair.wheel_torques_nm(permille, self.signs), held)
            self.log.append({'t': self.t, 'v': self.chair.v, 'x': self.chair.x,
                             'omega': self.chair.omega, 'v_ref': self.core.setpoint.v_m_s,
                             'permille': permille, 'state': self.core.run_state,
                             'braking': self.core.torque_loop.last.braking})

    def run(self, seconds, each=None):
        for _ in range(round(seconds / PERIOD_S)):
            if each is not None:
                each()
            self.tick()

    def accel(self, a, alpha=0.0):
        return self.core.on_accel_cmd(self.now_s, a, alpha, self.now_s, self.mono_s)

    def joystick(self, v, omega=0.0):
        deflected = v != 0.0 or omega != 0.0
        return self.core.on_joystick(self.now_s, JoystickCommand(v, omega, deflected),
                                     self.now_s, self.mono_s)

    def peak(self, key, since_s=0.0):
        return max(abs(row[key]) for row in self.log if row['t'] >= since_s)


# ------------------------------------------------------------------ the model


def test_the_chair_model_rolls_freely_as_the_issue_measured():
    """Without torque, 4 degrees take the chair to g sin(4 deg) t: the issue's 3.4 m/s in 5 s."""
    chair = Chair(ChairParams(slope_deg=4.0))
    for _ in range(500):
        chair.advance(PERIOD_S, (0.0, 0.0), held=False)
    assert chair.v == pytest.approx(3.4, abs=0.05)
    assert chair.x == pytest.approx(8.4, abs=0.2)
    held = Chair(ChairParams(slope_deg=4.0))
    held.advance(PERIOD_S, (0.0, 0.0), held=True)
    assert held.v == 0.0


# ------------------------------------------------------------------ (a), (b): holding


@pytest.mark.parametrize('slope_deg', [4.0, -4.0, TEN_PERCENT_DEG, -TEN_PERCENT_DEG])
def test_enabled_before_any_command_the_chair_holds_on_the_slope(slope_deg):
    """(a) Issue 15.6: it rolled to 3.4-3.6 m/s in 5 s; now it stays within a few cm."""
    rig = SlopeRig(ChairParams(slope_deg=slope_deg))
    rig.run(5.0)
    assert rig.core.run_state is RunState.ENABLED  # no command, no watchdog stop
    assert rig.peak('v') < 0.06  # [m/s]: the brakes release onto the slope, the loop takes it
    assert rig.peak('x') < 0.03  # [m]: g sin(theta) / ki, 1.1 cm at 4 degrees
    assert abs(rig.chair.v) < 1e-3
    held_x = rig.chair.x
    rig.run(5.0)
    assert abs(rig.chair.x - held_x) < 1e-3  # no creep


def test_manual_with_the_stick_neutral_holds_on_the_slope():
    """(b) The occupant drives down 4 degrees, lets go of the stick: the chair stops and stays."""
    rig = SlopeRig(ChairParams(slope_deg=4.0))
    rig.tick(3)
    rig.run(0.1, each=lambda: rig.joystick(0.0))  # the stick at rest before it is touched
    rig.run(1.0, each=lambda: rig.joystick(0.5))
    assert rig.core.run_state is RunState.MANUAL
    assert rig.chair.v > 0.3
    rig.run(2.0, each=lambda: rig.joystick(0.0))  # neutral: ramp to rest, then hold
    assert rig.core.run_state is RunState.MANUAL
    assert abs(rig.chair.v) < 0.01
    stopped_x = rig.chair.x
    rig.run(5.0, each=lambda: rig.joystick(0.0))
    assert abs(rig.chair.x - stopped_x) < 0.01
    assert rig.peak('v', since_s=rig.t - 5.0) < 0.01


def test_the_watchdog_ramp_holds_until_the_quick_stop():
    """After a command stops, the ramp to zero brakes the chair on the slope, then quick stop."""
    rig = SlopeRig(ChairParams(slope_deg=4.0))
    rig.tick(3)
    rig.run(1.0, each=lambda: rig.accel(0.5))
    moving_x = rig.chair.x
    start = len(rig.log)
    rig.run(2.0)  # no command: the watchdog ramps to zero
    assert rig.core.run_state is RunState.STOPPED
    assert rig.chair.v == 0.0  # the brakes hold in Quick Stop Active
    # the chair went where the ramp took it: no further down the slope
    ramp_m = sum(row['v_ref'] for row in rig.log[start:]) * PERIOD_S
    assert rig.chair.x - moving_x == pytest.approx(ramp_m, abs=0.02)


# ------------------------------------------------------------------ (c) tracking


@pytest.mark.parametrize('slope_deg', [0.0, 4.0, -4.0, TEN_PERCENT_DEG, -TEN_PERCENT_DEG])
def test_a_ramped_setpoint_is_tracked_up_and_down_the_slope(slope_deg):
    """(c) Accelerate, cruise, decelerate and reverse: the speed error stays small."""
    rig = SlopeRig(ChairParams(slope_deg=slope_deg))
    rig.run(2.0)  # enabled and held (the test above)
    errors = []

    def track(seconds, a):
        for _ in range(round(seconds / PERIOD_S)):
            rig.accel(a)
            v_ref_before = rig.core.setpoint.v_m_s
            rig.tick()
            # the chair at the end of a period against the setpoint it was given for it
            errors.append(rig.chair.v - v_ref_before)

    track(1.5, 0.6)
    track(1.0, 0.0)
    track(3.0, -0.6)  # down through zero to reverse
    track(1.0, 0.0)
    track(1.0, 0.5)
    track(1.0, 0.0)
    assert rig.core.run_state is RunState.ENABLED
    assert min(row['v_ref'] for row in rig.log) < -0.3  # it did reverse
    assert max(abs(e) for e in errors) < 0.02  # [m/s]
    steady = errors[-50:]
    assert max(abs(e) for e in steady) < 2e-3


@pytest.mark.parametrize('slope_deg', [0.0, 4.0])
def test_a_turn_is_tracked_on_a_mirrored_drive(slope_deg):
    rig = SlopeRig(ChairParams(slope_deg=slope_deg), **{'drives.right.inverted': True})
    rig.run(2.0)
    rig.run(0.5, each=lambda: rig.accel(0.3, 1.0))
    if slope_deg == 0.0:  # accelerating forward: mirrored, a forward torque counts negative
        assert rig.left.targets[-1] > 0 > rig.right.targets[-1]
    rig.run(0.5, each=lambda: rig.accel(0.3, 1.0))
    rig.run(1.0, each=lambda: rig.accel(0.0, 0.0))
    assert rig.core.setpoint.omega_rad_s > 0.5
    assert rig.chair.omega == pytest.approx(rig.core.setpoint.omega_rad_s, abs=0.02)
    assert rig.chair.v == pytest.approx(rig.core.setpoint.v_m_s, abs=0.02)


def test_a_heavier_or_lighter_chair_than_nominal_still_holds_and_tracks():
    for mass in (60.0, 200.0):
        rig = SlopeRig(ChairParams(slope_deg=4.0, mass_kg=mass, yaw_inertia_kg_m2=mass / 15))
        rig.run(3.0)
        assert rig.peak('x') < 0.05
        rig.run(1.0, each=lambda: rig.accel(0.5))
        rig.run(1.0, each=lambda: rig.accel(0.0))
        assert rig.chair.v == pytest.approx(rig.core.setpoint.v_m_s, abs=0.01)


def _brake_to_rest(rig, v0=0.4, decel=1.5):
    """Accelerate to ``v0``, cruise, brake at ``decel`` until the setpoint stops, then hold."""
    rig.run(1.0)
    while rig.core.setpoint.v_m_s < v0:
        rig.accel(0.8)
        rig.tick()
    rig.run(0.5, each=lambda: rig.accel(0.0))
    start = len(rig.log)
    while rig.core.setpoint.v_m_s > 0.0:
        rig.accel(-decel)
        rig.tick()
    rig.run(1.5, each=lambda: rig.accel(0.0))
    return rig.log[start:]


@pytest.mark.parametrize('slope_deg', [0.0, 4.0, -4.0])
def test_a_braking_chair_stops_at_zero_instead_of_swinging_back(slope_deg):
    """
    A braking chair stops at zero instead of swinging back through it.

    A chair twice the nominal mass lags a full braking setpoint: the integral it builds used to
    pull it back through zero, to where the setpoint stopped (-0.042 m/s on the flat, -0.031
    m/s at 4 degrees; issue 18's search: -0.072 m/s after a controller stop on a 6 degree
    slope).  It stops at zero like the limiter, and then holds where it stopped.
    """
    rig = SlopeRig(ChairParams(slope_deg=slope_deg, mass_kg=240.0, yaw_inertia_kg_m2=16.0))
    log = _brake_to_rest(rig)
    assert rig.core.run_state is RunState.ENABLED
    assert min(row['v_ref'] for row in log) == 0.0  # the setpoint never asked to reverse
    assert min(row['v'] for row in log) > -0.01  # [m/s] (was -0.042 on the flat)
    assert abs(rig.chair.v) < 2e-3  # held at rest
    assert rig.core.torque_loop.integral[0] == pytest.approx(
        -GRAVITY * math.sin(math.radians(slope_deg)) * 240.0 / rig.config.torque.mass_kg,
        abs=0.05)  # what holds it on the slope


def test_a_controller_braking_on_a_lagging_chair_holds_the_setpoint_at_zero():
    """
    The setpoint stops at zero while the commands brake a chair that still rolls forward.

    The controller brakes on the chair's velocity (-v / tau, tau 0.2 s): a chair that lags its
    setpoint (here twice the nominal mass, the torque at 60 %) still rolls when the setpoint
    reaches zero, and the braking went on taking the setpoint backwards (issue 18's search:
    -0.084 m/s, the chair -0.064 m/s).
    """
    rig = SlopeRig(ChairParams(mass_kg=240.0, yaw_inertia_kg_m2=16.0),
                   **{'torque.max_torque': 600})
    rig.run(1.0)
    rig.run(1.0, each=lambda: rig.accel(0.8))
    start = len(rig.log)
    idle = {'since_standstill': False}

    def brake():  # as the controller: -v / tau, idle once at standstill (0.01 m/s)
        idle['since_standstill'] = idle['since_standstill'] or abs(rig.chair.v) < 0.01
        rig.accel(0.0 if idle['since_standstill'] else max(-1.5, -rig.chair.v / 0.2))

    rig.run(2.0, each=brake)
    log = rig.log[start:]
    assert rig.core.run_state is RunState.ENABLED
    assert min(row['v_ref'] for row in log) == 0.0
    assert min(row['v'] for row in log) > -0.01
    assert abs(rig.chair.v) < 2e-3


def _integrals(steps, rule=True):
    """Run the loop alone on (v_ref [m/s], a_ref [m/s^2], wheel speed [rad/s]) samples."""
    loop, _ = _loop()
    if not rule:
        loop._stop_at_zero = lambda speeds, overspeed: setattr(loop, '_last_speeds', speeds)
    out = []
    for k, (v_ref, a_ref, speed) in enumerate(steps):
        loop.step(None, WheelSetpoint(v_ref, 0.0, a_ref, 0.0, 0.0, 0.0),
                  WheelSpeeds(speed, speed, 0.01 * k), True)
        out.append(loop.integral[0])
    return out


def test_only_a_braking_crossing_of_zero_re_bases_the_integral():
    """Held at rest since the enable, a chair that swings about zero keeps its integral."""
    holding = [(0.0, 0.0, w) for w in (0.2, 0.1, -0.1, -0.2, 0.1, 0.2)]
    assert _integrals(holding) == _integrals(holding, rule=False)
    # pushed back through zero while the setpoint leads it forward: not braking
    pushed = [(0.2, 0.5, 0.3), (0.25, 0.5, 0.1), (0.3, 0.5, -0.1), (0.35, 0.5, 0.2)]
    assert _integrals(pushed) == _integrals(pushed, rule=False)
    # braking to a setpoint at rest, through zero: the push on backwards goes, down to the
    # integral while the chair moved
    braking = [(0.3, 0.0, 1.8), (0.3, 0.0, 1.8), (0.1, -1.5, 1.5), (0.0, 0.0, 1.0),
               (0.0, 0.0, 0.4), (0.0, 0.0, -0.3), (0.0, 0.0, -0.2)]
    with_rule, without = _integrals(braking), _integrals(braking, rule=False)
    assert without[4] < without[1] - 0.2  # the braking lag wound the integral backwards
    assert with_rule[:5] == without[:5]
    assert with_rule[5] > without[5] + 0.2
    assert with_rule[5] >= without[1] - 0.1  # about the moving integral, plus one step


# ------------------------------------------------------------------ (d) over-speed


def test_a_slope_too_steep_for_the_torque_limit_latches_fault_long_before_over_speed():
    """(d) 10 % downhill with the torque limited to 10 %: the loop cannot hold; FAULT."""
    rig = SlopeRig(ChairParams(slope_deg=TEN_PERCENT_DEG), **{'torque.max_torque': 100})
    # the controller holds the chair at rest (without commands the watchdog would stop it
    # as soon as a wheel moves)
    rig.run(3.0, each=lambda: rig.accel(0.0))
    assert rig.core.run_state is RunState.FAULT
    assert 'does not follow its setpoint at the torque limit' in rig.core.fault_reason
    assert 'torque.max_torque 100' in rig.core.fault_reason
    saturated = [row for row in rig.log if row['permille'] == (-100, -100)]
    assert saturated[0]['t'] < 0.1  # braking with all it has from the start
    fault_t = next(row['t'] for row in rig.log if row['state'] is RunState.FAULT)
    # 1 rad/s of error after ~0.3 s, then the time bound (0.5 s)
    assert fault_t < 1.0
    assert rig.peak('v') < 0.5  # [m/s], far under the over-speed bound (9 rad/s, 1.5 m/s)
    assert rig.left.target_state is State.QUICK_STOP_ACTIVE
    assert rig.chair.v == 0.0  # the brakes hold


def test_a_wheel_over_speed_gets_full_braking_torque_then_latches_after_the_time_bound():
    """(d) The left wheel runs at 9.5 rad/s (over 8 + 1, under 8 + 3): brake it, then FAULT."""
    rig = SlopeRig()
    rig.run(1.0)
    rig.run(1.0, each=lambda: rig.accel(0.5))
    rig.tick()
    over_t = rig.t
    for _ in range(70):
        rig.left.spike_rad_s = 9.5  # what its encoder says, e.g. a wheel off the ground
        rig.accel(0.0)
        rig.tick()
        if rig.core.run_state is RunState.FAULT:
            break
    braking = [row for row in rig.log if row['braking'][0]]
    assert braking and all(row['permille'][0] == -1000 for row in braking)
    assert not any(row['braking'][1] for row in rig.log)
    assert rig.core.run_state is RunState.FAULT
    assert 'the left wheel over 9 rad/s' in rig.core.fault_reason
    assert 'torque.overspeed_fault_time_s' in rig.core.fault_reason
    fault_t = next(row['t'] for row in rig.log if row['state'] is RunState.FAULT)
    assert fault_t - over_t == pytest.approx(0.5 + 2 * PERIOD_S, abs=0.015)


def test_a_measured_speed_spike_beyond_the_fault_bound_brakes_and_latches_at_once():
    rig = SlopeRig()
    rig.tick(3)
    rig.run(1.0, each=lambda: rig.accel(0.5))
    rig.left.spike_rad_s = 12.0  # over 8 + 3 rad/s
    rig.tick()
    rig.tick()  # the bridge sees the spike in this period's step
    assert rig.core.run_state is RunState.FAULT
    assert 'left wheel turns at 12.00 rad/s' in rig.core.fault_reason
    braking = rig.left.targets[-1]
    assert braking == -1000  # full braking torque against the motion, in the RPDO of the fault
    assert rig.right.targets[-1] > -1000  # the right wheel was not over-speed


def test_a_spike_between_the_bounds_brakes_one_period_without_fault():
    rig = SlopeRig()
    rig.tick(3)
    rig.run(1.0, each=lambda: rig.accel(0.5))
    rig.left.spike_rad_s = 9.5  # over 8 + 1, under 8 + 3
    rig.tick(2)
    assert rig.left.targets[-1] == -1000
    rig.tick()
    assert rig.left.targets[-1] > 0  # back on the loop
    rig.run(1.0, each=lambda: rig.accel(0.0))
    assert rig.core.run_state is RunState.ENABLED


# ------------------------------------------------------------------ (e) no feedback


def test_lost_feedback_gives_the_feed_forward_alone_and_no_wind_up():
    """(e) TPDOs stop: the targets are the feed-forward; the integral is not advanced."""
    rig = SlopeRig(ChairParams(slope_deg=4.0))
    rig.run(2.0)
    rig.feedback = False
    lost_t = rig.t
    rig.tick()  # integrates the last sample
    held = rig.core.torque_loop.integral
    # it holds 4 degrees downhill: the integral brakes at g sin(4 deg)
    assert held[0] == pytest.approx(-GRAVITY * math.sin(math.radians(4.0)), rel=0.05)
    model, geometry = rig.config.torque, rig.config.geometry
    targets = []
    for _ in range(20):  # 0.2 s, under the 0.3 s TPDO watchdog
        if rig.core.run_state is not RunState.ENABLED:
            break
        rig.accel(0.5)
        rig.tick()
        sp = rig.core.setpoint
        ff = model.wheel_torques_nm(geometry, sp.accel_m_s2, sp.alpha_rad_s2)
        targets.append((rig.left.targets[-1], model.drive_torque_permille(geometry, 'left',
                                                                          ff[0])))
    assert rig.core.torque_loop.integral == held  # no wind-up
    # the first few periods still use the last sample (two lost TPDOs are ridden through)
    assert all(got == want for got, want in targets[4:9])
    # 0.1 s without feedback: the loop latches FAULT (the TPDO watchdog would at 0.3 s)
    fault_t = next(row['t'] for row in rig.log if row['state'] is RunState.FAULT)
    assert fault_t - lost_t == pytest.approx(0.1 + 3.5 * PERIOD_S, abs=0.015)
    assert 'no usable wheel speed' in rig.core.fault_reason


def test_nan_feedback_gives_the_feed_forward_alone():
    rig = SlopeRig(ChairParams(slope_deg=4.0))
    rig.run(1.0)
    rig.left.spike_rad_s = math.nan
    rig.tick()  # integrates the last good sample; the bridge sees the NaN from the next one
    held = rig.core.torque_loop.integral
    for _ in range(15):
        rig.left.spike_rad_s = math.nan
        rig.tick()
        assert not rig.core.torque_loop.last.closed
        if rig.core.run_state is RunState.ENABLED:
            assert rig.core.torque_loop.integral == held
    # zero setpoint: zero feed-forward; after 0.1 s unusable the loop latches FAULT (the
    # TPDOs keep coming: the bridge's TPDO watchdog does not see it)
    assert rig.core.run_state is RunState.FAULT
    assert 'no usable wheel speed' in rig.core.fault_reason
    assert rig.chair.v == 0.0  # Quick Stop Active: the brakes hold


def _loop(**model_changes):
    config = bridge_config(CAN_BRIDGE.resolve({'drives.mode': 'profile_torque',
                                               'drives.allow_profile_torque': True}))
    model = replace(config.torque, **model_changes)
    return TorqueLoop(model, config.geometry, config.limits, config.sync_period_s), config


def test_the_loop_alone_without_feedback_gives_the_feed_forward():
    loop, config = _loop()
    ref = WheelSetpoint(0.5, 0.2, 0.8, 1.0, 0.0, 0.0)
    ff = config.torque.wheel_torques_nm(config.geometry, 0.8, 1.0)
    for measured in (None, WheelSpeeds(math.nan, 0.0, 1.0), WheelSpeeds(0.0, 0.0, 0.0)):
        out = loop.step(10.0, ref, measured, enabled=True)  # the last one is 10 s old
        assert not out.closed
        assert out.left_permille == config.torque.drive_torque_permille(config.geometry,
                                                                        'left', ff[0])
        assert loop.integral == (0.0, 0.0)
    assert loop.step(10.0, ref, None, enabled=False) == loop.step(0.0, ref, None, False)
    assert loop.step(10.0, ref, None, enabled=False).left_permille == 0


def test_the_integral_is_clamped_and_does_not_wind_up_in_saturation():
    loop, config = _loop(max_torque_permille=200)
    ref = WheelSetpoint(1.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    out = None
    for k in range(500):  # a stalled wheel: a 1 m/s error for 5 s
        out = loop.step(k * 0.01, ref, WheelSpeeds(0.0, 0.0, k * 0.01), enabled=True)
    assert out.left_permille == out.right_permille == 200
    assert abs(loop.integral[0]) <= loop.integral_max[0]
    # saturated by P alone (15 m/s^2 of 1 m/s error): the integral did not move
    assert loop.integral[0] == 0.0
    # the wheel comes free: the torque comes off within a few periods, not after an unwind
    k0 = 500
    for k in range(k0, k0 + 3):
        out = loop.step(k * 0.01, ref, WheelSpeeds(1.0 / 0.17, 1.0 / 0.17, k * 0.01), True)
    assert abs(out.left_permille) < 50


# ------------------------------------------------------------------ (f) stability


@pytest.mark.parametrize('delay,mass', [(1, 120.0), (2, 120.0), (1, 60.0), (1, 250.0)])
def test_a_step_response_settles_without_sustained_oscillation(delay, mass):
    """(f) A 0.3 m/s setpoint step (no feed-forward, no limiter), with the feedback delayed."""
    loop, config = _loop()
    chair = Chair(ChairParams(mass_kg=mass, yaw_inertia_kg_m2=8.0 * mass / 120.0))
    history = [chair.wheel_rad_s()]
    ref = WheelSetpoint(0.3, 0.0, 0.0, 0.0, 0.0, 0.0)
    speeds = []
    for k in range(300):
        t = k * PERIOD_S
        left, right = history[-min(delay, len(history))]
        out = loop.step(t, ref, WheelSpeeds(left, right, t), enabled=True)
        chair.advance(PERIOD_S, chair.wheel_torques_nm((out.left_permille, out.right_permille),
                                                       (1.0, 1.0)), held=False)
        history.append(chair.wheel_rad_s())
        speeds.append(chair.v)
    overshoot = max(speeds) / 0.3 - 1.0
    assert overshoot < 0.25
    assert abs(speeds[-1] - 0.3) < 1e-3
    tail = speeds[-100:]  # the last second
    assert max(tail) - min(tail) < 2e-3  # no limit cycle


def test_the_gain_checks_refuse_a_loop_that_would_oscillate():
    base = {'can.interface': 'virtual', 'drives.mode': 'profile_torque',
            'drives.allow_profile_torque': True}
    CAN_BRIDGE.resolve(base)
    with pytest.raises(ConfigError, match='torque.speed_kp'):
        CAN_BRIDGE.resolve({**base, 'can.sync_rate_hz': 20.0,  # kp T = 0.75
                            'drives.rpdo_timeout_ms': 200})
    with pytest.raises(ConfigError, match='torque.speed_ki'):
        CAN_BRIDGE.resolve({**base, 'torque.speed_ki': 200.0})
    with pytest.raises(ConfigError, match='torque.overspeed_fault_margin'):
        CAN_BRIDGE.resolve({**base, 'torque.overspeed_fault_margin': 0.5})
    # velocity modes do not run the loop: its gains are not checked against the SYNC rate
    CAN_BRIDGE.resolve({**base, 'drives.mode': 'cyclic_sync_velocity',
                        'can.sync_rate_hz': 20.0, 'drives.rpdo_timeout_ms': 200})
    values = CAN_BRIDGE.resolve(base)
    check_params(values)


# ------------------------------------------------------------------ reset


def test_reset_while_holding_lets_the_chair_roll_about_g_sin_over_ki():
    """The hook for enable and recover: a reset on the slope costs about 1 cm at 4 degrees."""
    rig = SlopeRig(ChairParams(slope_deg=4.0))
    rig.run(3.0)
    held_x = rig.chair.x
    rig.core.torque_loop.reset()
    assert rig.core.torque_loop.integral == (0.0, 0.0)
    rig.run(3.0)
    rolled = rig.chair.x - held_x
    expected = GRAVITY * math.sin(math.radians(4.0)) / rig.config.torque.speed_ki_per_s2
    assert rolled == pytest.approx(expected, rel=0.2)
    assert rolled < 0.02


def test_leaving_operation_enabled_forgets_the_integral():
    rig = SlopeRig(ChairParams(slope_deg=4.0))
    rig.run(2.0)
    assert rig.core.torque_loop.integral[0] < -0.5
    rig.core.request_halt()
    rig.run(0.5)
    assert rig.core.run_state is RunState.HALTED
    assert rig.core.torque_loop.integral == (0.0, 0.0)
    assert rig.left.targets[-1] == 0
    ok, _ = rig.core.request_enable(rig.mono_s, rig.now_s)
    assert ok
    rig.run(3.0)
    assert rig.core.run_state is RunState.ENABLED
    assert abs(rig.chair.v) < 1e-3


def test_profile_torque_is_refused_unless_allowed():
    """Mode 4 on a chair: a drive's own stop only cuts its torque (the search's figures)."""
    with pytest.raises(ConfigError, match='drives.allow_profile_torque'):
        CAN_BRIDGE.resolve({'can.interface': 'virtual', 'drives.mode': 'profile_torque'})
    values = CAN_BRIDGE.resolve({'can.interface': 'virtual', 'drives.mode': 'profile_torque',
                                 'drives.allow_profile_torque': True})
    assert values['drives.mode'] == 'profile_torque'
