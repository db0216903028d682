"""
Kinematic tracking laws: ITC (the paper's eq. 13) and Kanayama's KTC (eq. 25).

Both map the pose of the platform's C point and the reference to target velocities
(v_T [m/s], omega_T [rad/s]) at C.  They are plain functions of their inputs; the only state
(bias estimates, driving direction) lives in :class:`ItcLaw`.

ITC error (eq. 10) is taken at G, ``a`` ahead of C, against the reference G point::

    [x_e, y_e] = R(theta)^T [X_R - X_G, Y_R - Y_G],  theta_e = wrap(theta_R - theta)
    v_T = v_R cos(theta_e) - a omega_R sin(theta_e) + K_x x_e - v_b_hat
    omega_T = omega_R cos(theta_e) + (v_R / a) sin(theta_e) + K_y y_e - omega_b_hat

**Reversing.**  The linearisation (31) has the heading eigenvalue ``-v_R / a``: for v_R < 0 it
is unstable and the platform turns round while G is still tracked.  Going further than the
paper, ITC therefore tracks, while reversing, a point P at distance ``d`` *behind* C (ahead in
the direction of travel) with the same law written for the offset ``-d`` and ``K_y -> -K_y``.
Then the heading eigenvalue is ``v_R / d < 0``, the lateral roots are those of
``l^2 + (K_x + d K_y) l + d K_x K_y + omega_R^2`` and the Lyapunov derivative stays
``-K_x x_e^2 - d K_y y_e^2``: the same stability for either direction.  The direction switches
with hysteresis on v_R.

**Online bias estimation** (control-notes, beyond the paper): with
``V = (x_e^2 + y_e^2)/2 + v~^2/(2 g_v) + |l| w~^2/(2 g_w)`` (``l`` the signed offset of the
tracked point) the laws ``v_b_hat' = -g_v x_e`` and ``omega_b_hat' = -g_w sign(l) y_e`` give
``V' = -K_x x_e^2 - |l| K_y y_e^2`` for constant biases.  Estimates are clamped to bounds.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

from wheelchair_control.core.geometry import c_from_g, error_in_body_frame, wrap_angle
from wheelchair_control.core.trajectories import Reference


@dataclass(frozen=True, slots=True)
class TrackingError:
    """Errors in the platform frame: x_e, y_e [m] at the tracked point, theta_e [rad]."""

    x_e: float
    y_e: float
    theta_e: float


@dataclass(frozen=True)
class ItcGains:
    """ITC gains: K_x [1/s], K_y [1/(m s)]."""

    k_x: float = 1.0
    k_y: float = 1.0


@dataclass(frozen=True)
class KtcGains:
    """Kanayama gains: K_x [1/s], K_y [1/m^2], K_theta [1/m]."""

    k_x: float = 1.0
    k_y: float = 1.0
    k_theta: float = 1.0


@dataclass(frozen=True)
class BiasEstimatorConfig:
    """
    Online bias estimator (disabled by default, as in the paper).

    ``gamma_v`` [1/s^2], ``gamma_omega`` [1/(m s^2)]; estimates clamped to
    ``|v_b| <= max_v_mps`` and ``|omega_b| <= max_omega_radps``; after a (re)start each axis
    learns once its error has come within ``max_error_m`` [m] (the catch-up of a start behind
    the reference is not a bias), then whatever its error (a bias set with the wrong sign has
    to be unlearnt through errors beyond it).
    """

    enabled: bool = False
    gamma_v: float = 0.5
    gamma_omega: float = 0.5
    max_v_mps: float = 0.2
    max_omega_radps: float = 0.5
    max_error_m: float = math.inf


def itc_error(x_c: float, y_c: float, theta: float, ref: Reference, offset_m: float,
              a_m: float) -> TrackingError:
    """
    Return the eq. (10) error of the point ``offset_m`` ahead of C.

    ``ref.x, ref.y`` is the reference G point, ``a_m`` ahead of the reference C point.
    ``offset_m = a_m`` gives the paper's G-point error; another offset (negative: behind C)
    compares that point with the reference platform's point at the same offset.
    """
    cos_t = math.cos(theta)
    sin_t = math.sin(theta)
    px = x_c + offset_m * cos_t
    py = y_c + offset_m * sin_t
    if offset_m == a_m:
        rx, ry = ref.x, ref.y
    else:
        shift = offset_m - a_m
        rx = ref.x + shift * math.cos(ref.theta)
        ry = ref.y + shift * math.sin(ref.theta)
    x_e, y_e = error_in_body_frame(rx, ry, px, py, theta)
    return TrackingError(x_e, y_e, wrap_angle(ref.theta - theta))


def itc_law(err: TrackingError, ref: Reference, offset_m: float, gains: ItcGains,
            v_b_hat: float, omega_b_hat: float) -> tuple[float, float]:
    """
    Return (v_T, omega_T) of eq. (13) for the point ``offset_m`` ahead of C.

    For ``offset_m = a > 0`` this is the paper's law; for a point behind C (reversing) pass
    the negative offset: K_y takes the sign of the offset so that ``offset * K_y > 0``.
    """
    sin_e = math.sin(err.theta_e)
    cos_e = math.cos(err.theta_e)
    k_y = gains.k_y if offset_m > 0.0 else -gains.k_y
    v_t = ref.v * cos_e - offset_m * ref.omega * sin_e + gains.k_x * err.x_e - v_b_hat
    omega_t = (ref.omega * cos_e + (ref.v / offset_m) * sin_e + k_y * err.y_e - omega_b_hat)
    return v_t, omega_t


def spin_linear_target(x_c: float, y_c: float, theta: float, ref: Reference, a_m: float,
                       k_x: float, v_b_hat: float) -> float:
    """
    Return v_T [m/s] while the reference turns on the spot (v_R = 0, omega_R != 0).

    The reference's C point stands, so C goes to it: ``K_x`` times its distance ahead along
    the chair's heading, less the bias.  Eq. (13) would have G follow the reference's G round
    its circle of radius ``a``: ``-a omega_R sin(theta_e)`` plus G's along-heading error, which
    with a heading behind the reference's backs C up (the search: -0.12 m/s with the reference's
    C 2.3 cm behind, after recoveries while the reference went on turning); the turn rate's
    target is eq. (13)'s.  Beyond the paper.
    """
    x_e, _ = error_in_body_frame(*c_from_g(ref.x, ref.y, ref.theta, a_m), x_c, y_c, theta)
    return k_x * x_e - v_b_hat


def ktc_error(x_c: float, y_c: float, theta: float, ref: Reference, a_m: float
              ) -> TrackingError:
    """Return Kanayama's error of C against the reference platform's C point (``a_m`` behind G)."""
    rx = ref.x - a_m * math.cos(ref.theta)
    ry = ref.y - a_m * math.sin(ref.theta)
    x_e, y_e = error_in_body_frame(rx, ry, x_c, y_c, theta)
    return TrackingError(x_e, y_e, wrap_angle(ref.theta - theta))


def ktc_law(err: TrackingError, ref: Reference, gains: KtcGains) -> tuple[float, float]:
    """Return (v_K, omega_K) of Kanayama's law, eq. (25)."""
    v = ref.v * math.cos(err.theta_e) + gains.k_x * err.x_e
    omega = ref.omega + ref.v * (gains.k_theta * math.sin(err.theta_e) + gains.k_y * err.y_e)
    return v, omega


class ItcLaw:
    """
    The ITC kinematic controller with its state: bias estimates and driving direction.

    Parameters
    ----------
    a_m:
        Offset of G ahead of C [m], > 0.
    gains:
        K_x, K_y.
    v_b_mps, omega_b_radps:
        Known bias means (the paper's v_b, omega_b); the estimator's starting values.
    estimator:
        Online bias estimator settings.
    reverse_offset_m:
        Distance ``d`` behind C of the point tracked while reversing [m], > 0.
    reverse_hysteresis_mps:
        v_R must pass below ``-h`` to start reversing and above ``+h`` to stop [m/s].

    """

    def __init__(self, a_m: float, gains: ItcGains, v_b_mps: float = 0.0,
                 omega_b_radps: float = 0.0,
                 estimator: BiasEstimatorConfig = BiasEstimatorConfig(),
                 reverse_offset_m: float | None = None,
                 reverse_hysteresis_mps: float = 0.02) -> None:
        self.a_m = a_m
        self.gains = gains
        self.v_b0 = v_b_mps
        self.omega_b0 = omega_b_radps
        self.estimator = estimator
        self.reverse_offset_m = a_m if reverse_offset_m is None else reverse_offset_m
        self.reverse_hysteresis_mps = reverse_hysteresis_mps
        self.reset()

    def reset(self) -> None:
        """Forget the bias estimates and the driving direction."""
        self.v_b_hat = self.v_b0
        self.omega_b_hat = self.omega_b0
        self.reversing = False
        #: Per axis: its error has come within the estimator's max_error_m since the reset.
        self.settled_v = self.settled_omega = False

    @property
    def offset_m(self) -> float:
        """Signed offset of the tracked point ahead of C [m]."""
        return -self.reverse_offset_m if self.reversing else self.a_m

    def step(self, dt_s: float, x_c: float, y_c: float, theta: float, ref: Reference
             ) -> tuple[float, float, TrackingError]:
        """Return v_T [m/s], omega_T [rad/s] and the error; then update the estimates."""
        if self.reversing:
            if ref.v > self.reverse_hysteresis_mps:
                self.reversing = False
        elif ref.v < -self.reverse_hysteresis_mps:
            self.reversing = True
        offset = self.offset_m
        err = itc_error(x_c, y_c, theta, ref, offset, self.a_m)
        v_t, omega_t = itc_law(err, ref, offset, self.gains, self.v_b_hat, self.omega_b_hat)
        if ref.v == 0.0 and ref.omega != 0.0:
            v_t = spin_linear_target(x_c, y_c, theta, ref, self.a_m, self.gains.k_x,
                                     self.v_b_hat)
        est = self.estimator
        if est.enabled:
            sign = 1.0 if offset > 0.0 else -1.0
            # an axis learns once its error has come within max_error_m since the (re)start:
            # the catch-up of a start behind the reference is not a bias
            self.settled_v = self.settled_v or abs(err.x_e) <= est.max_error_m
            self.settled_omega = self.settled_omega or abs(err.y_e) <= est.max_error_m
            if self.settled_v:
                v_hat = self.v_b_hat - est.gamma_v * err.x_e * dt_s
                self.v_b_hat = min(max(v_hat, -est.max_v_mps), est.max_v_mps)
            if self.settled_omega:
                w_hat = self.omega_b_hat - est.gamma_omega * sign * err.y_e * dt_s
                self.omega_b_hat = min(max(w_hat, -est.max_omega_radps), est.max_omega_radps)
        return v_t, omega_t, err
