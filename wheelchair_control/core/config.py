"""
Build the algorithm objects from resolved parameter values (see ``core.param_specs``).

Every function takes the dotted-name map that ``NodeSpec.resolve`` returns, so the nodes and
the offline tools construct controllers, trajectories and platforms the same way.
"""

from __future__ import annotations

from typing import Any, Mapping

from wheelchair_control.core import trajectories as tr
from wheelchair_control.core.bias import BiasConfig, BiasKind
from wheelchair_control.core.calibration_trajectory import (CalibrationTrajectory,
                                                            VARIANTS as CALIBRATION_VARIANTS)
from wheelchair_control.core.controller import (ControllerConfig, ControllerType, Limits,
                                                TrackingController)
from wheelchair_control.core.kinematic import BiasEstimatorConfig, ItcGains, KtcGains
from wheelchair_control.core.latency import LatencyConfig, LatentPlatform
from wheelchair_control.core.mrac import AdaptationMode, MracAxisConfig
from wheelchair_control.core.paper_platform import PaperPlatform, PaperPlatformConfig, Platform
from wheelchair_control.core.physical_platform import PhysicalConfig, PhysicalPlatform
from wheelchair_control.core.velocity_platform import VelocityPlatform, VelocityPlatformConfig

Values = Mapping[str, Any]


def controller_config(values: Values, controller_type: str | None = None) -> ControllerConfig:
    """Return the :class:`ControllerConfig` of a resolved ``controller`` parameter map."""
    kind = ControllerType(controller_type or values['controller_type'])
    theta = values['itc.theta_init'] if kind is ControllerType.ITC else values['ktc.theta_init']
    mode = AdaptationMode(values['mrac.mode'])
    common = {'mode': mode, 'theta_min': tuple(values['mrac.theta_min']),
              'theta_max': tuple(values['mrac.theta_max']), 'leakage': values['mrac.leakage']}
    return ControllerConfig(
        controller_type=kind,
        a_m=values['geometry.a_m'],
        itc_gains=ItcGains(values['itc.k_x'], values['itc.k_y']),
        ktc_gains=KtcGains(values['ktc.k_x'], values['ktc.k_y'], values['ktc.k_theta']),
        v_b_mps=values['bias.v_b_mps'],
        omega_b_radps=values['bias.omega_b_radps'],
        bias_estimator=BiasEstimatorConfig(
            enabled=values['bias_estimator.enabled'],
            gamma_v=values['bias_estimator.gamma_v'],
            gamma_omega=values['bias_estimator.gamma_omega'],
            max_v_mps=values['bias_estimator.max_v_mps'],
            max_omega_radps=values['bias_estimator.max_omega_radps'],
            max_error_m=values['bias_estimator.max_error_m']),
        mrac_v=MracAxisConfig(lam=values['mrac.linear.lambda'],
                              gamma=values['mrac.linear.gamma'],
                              theta_init=(theta[0], theta[1]),
                              drive_tau_s=values['mrac.linear.drive_tau_s'], **common),
        mrac_omega=MracAxisConfig(lam=values['mrac.angular.lambda'],
                                  gamma=values['mrac.angular.gamma'],
                                  theta_init=(theta[2], theta[3]),
                                  drive_tau_s=values['mrac.angular.drive_tau_s'], **common),
        limits=Limits(
            max_velocity_mps=values['limits.linear.max_velocity'],
            min_velocity_mps=values['limits.linear.min_velocity'],
            max_accel_mps2=values['limits.linear.max_acceleration'],
            max_decel_mps2=values['limits.linear.max_deceleration'],
            max_omega_radps=values['limits.angular.max_velocity'],
            max_alpha_radps2=values['limits.angular.max_acceleration']),
        reverse_offset_m=values['reverse.offset_m'],
        reverse_hysteresis_mps=values['reverse.hysteresis_mps'],
        lead_v_s=values['feedforward.linear.lead_s'],
        lead_omega_s=values['feedforward.angular.lead_s'],
    )


def make_controller(values: Values, controller_type: str | None = None) -> TrackingController:
    """Return a fresh :class:`TrackingController` from a resolved ``controller`` map."""
    return TrackingController(controller_config(values, controller_type))


def make_trajectory(values: Values) -> tr.Trajectory:
    """Return the reference trajectory of a resolved ``trajectory_publisher`` map."""
    a = values['geometry.a_m']
    kind = values['trajectory.type']
    v = values['trajectory.speed_mps']
    w = values['trajectory.omega_radps']
    ramp = values['trajectory.ramp_s']
    start = tuple(values['trajectory.start_pose'])
    if kind == 'line':
        return tr.line(v, values['trajectory.length_m'], a, ramp, start)
    if kind == 'arc':
        return tr.arc(v, w, values['trajectory.duration_s'], a, ramp, start)
    if kind == 'line_then_circle':
        return tr.line_then_circle(a, v, w, values['trajectory.line_s'],
                                   values['trajectory.circles'], ramp, start)
    if kind == 'figure_eight':
        return tr.figure_eight(a, v, values['trajectory.radius_m'], ramp,
                               values['trajectory.blend_s'], start)
    if kind == 'reversing':
        return tr.reversing(a, v, values['trajectory.forward_m'], values['trajectory.reverse_m'],
                            max(ramp, 0.5), values['trajectory.pause_s'], start)
    if kind in CALIBRATION_VARIANTS:
        return CalibrationTrajectory(kind, a, v, w, ramp, values['trajectory.chirp_max_hz'],
                                     start)
    if kind == 'waypoints':
        points = list(zip(values['trajectory.waypoints_x'], values['trajectory.waypoints_y']))
        return tr.SplineTrajectory(points, a, v, max(ramp, 0.5), start_heading_rad=start[2])
    raise ValueError(f'unknown trajectory type {kind!r}')


def bias_config(values: Values) -> BiasConfig:
    """Return the bias process settings of a resolved ``sim_platform`` map."""
    return BiasConfig(kind=BiasKind(values['bias.kind']),
                      mean_v_mps=values['bias.mean_v_mps'],
                      mean_omega_radps=values['bias.mean_omega_radps'],
                      std_v_mps=values['bias.std_v_mps'],
                      std_omega_radps=values['bias.std_omega_radps'],
                      hold_s=values['bias.hold_s'], ou_tau_s=values['bias.ou_tau_s'],
                      drift_v_mps_per_s=values['bias.drift_v_mps_per_s'],
                      drift_omega_radps_per_s=values['bias.drift_omega_radps_per_s'])


def physical_config(values: Values) -> PhysicalConfig:
    """Return the physical model settings of a resolved ``sim_platform`` map."""
    return PhysicalConfig(
        a_m=values['geometry.a_m'],
        user_mass_kg=values['physical.user_mass_kg'],
        chair_mass_kg=values['physical.chair_mass_kg'],
        inertia_kgm2=values['physical.inertia_kgm2'],
        wheel_radius_m=values['wheel_radius_m'],
        wheel_separation_m=values['wheel_separation_m'],
        wheel_radius_left_m=values['physical.wheel_radius_left_m'],
        wheel_radius_right_m=values['physical.wheel_radius_right_m'],
        motor_gain_left=values['physical.motor_gain_left'],
        motor_gain_right=values['physical.motor_gain_right'],
        motor_tau_left_s=values['physical.motor_tau_left_s'],
        motor_tau_right_s=values['physical.motor_tau_right_s'],
        max_wheel_force_n=values['physical.max_wheel_force_n'],
        viscous_n_per_mps=values['physical.viscous_n_per_mps'],
        coulomb_n=values['physical.coulomb_n'],
        caster_torque_nm=values['physical.caster_torque_nm'],
        caster_decay_m=values['physical.caster_decay_m'],
        encoder_counts_per_rev=values['physical.encoder_counts_per_rev'],
        encoder_noise_counts=values['physical.encoder_noise_counts'],
        course=values['physical.course'],
        substep_s=values['physical.substep_s'],
        slip_left=values['physical.slip_left'],
        slip_right=values['physical.slip_right'],
        slip_from_m=values['physical.slip_from_m'],
        slip_to_m=values['physical.slip_to_m'],
        caster_flutter_nm=values['physical.caster_flutter_nm'],
        caster_flutter_tau_s=values['physical.caster_flutter_tau_s'],
        inertia_factor=values['physical.inertia_factor'],
        bias=bias_config(values),
    )


def make_platform(values: Values, seed: int | None = None) -> Platform:
    """Return the simulated platform of a resolved ``sim_platform`` map, at its initial pose."""
    seed = values['seed'] if seed is None else seed
    platform: Platform
    if values['model'] == 'paper':
        platform = PaperPlatform(PaperPlatformConfig(
            a_m=values['geometry.a_m'], k_v=values['paper.k_v'], k_w=values['paper.k_w'],
            bias=bias_config(values), wheel_radius_m=values['wheel_radius_m'],
            wheel_separation_m=values['wheel_separation_m'], tau_v_s=values['paper.tau_v_s'],
            tau_omega_s=values['paper.tau_omega_s']), seed)
    elif values['model'] == 'velocity':
        platform = VelocityPlatform(VelocityPlatformConfig(
            theta=tuple(values['velocity.theta']),  # type: ignore[arg-type]
            bias=bias_config(values), wheel_radius_m=values['wheel_radius_m'],
            wheel_separation_m=values['wheel_separation_m']), seed)
    else:
        platform = PhysicalPlatform(physical_config(values), seed)
    platform.reset(tuple(values['initial_pose']))
    latency = LatencyConfig(values['latency.pose_s'], values['latency.odom_s'])
    if latency.active:
        return LatentPlatform(platform, latency)
    return platform
