"""
Bias velocity processes: the unmatched-actuator velocities v_b, omega_b of eqs. (5)-(9).

They act on the platform's *motion*, after the velocity loop, so the wheel encoders do not see
them.  The paper's simulation (section 4.1.1) draws them as white noise anew at every control
step; slowly varying kinds are here to show where the paper's reading stops (control-notes).
"""

from __future__ import annotations

from dataclasses import dataclass
import enum
import math

import numpy as np


class BiasKind(enum.Enum):
    """How the bias evolves in time."""

    NONE = 'none'
    WHITE = 'white'          # drawn anew every step: the paper's Table 1
    HELD = 'held'            # drawn every hold_s seconds, held in between
    OU = 'ou'                # Ornstein-Uhlenbeck around the mean, stationary std = std
    CONSTANT = 'constant'    # drawn once per run


@dataclass(frozen=True)
class BiasConfig:
    """Mean and standard deviation of (v_b [m/s], omega_b [rad/s]) and the process shape."""

    kind: BiasKind = BiasKind.WHITE
    mean_v_mps: float = 0.0
    mean_omega_radps: float = 0.1
    std_v_mps: float = 0.1
    std_omega_radps: float = 0.1
    hold_s: float = 1.0
    ou_tau_s: float = 2.0
    #: Linear drift of both means over time [m/s per s], [rad/s per s] (0: a steady mean).
    drift_v_mps_per_s: float = 0.0
    drift_omega_radps_per_s: float = 0.0


class BiasProcess:
    """
    A seeded bias process; :meth:`sample` once per plant step.

    With a drift the means move linearly with the time sampled so far (a battery sagging, a
    motor warming up): every kind is then drawn about ``mean + drift t``.
    """

    _CHUNK = 4096

    def __init__(self, config: BiasConfig, seed: int) -> None:
        self.config = config
        self.seed = seed
        self.reset()

    def reset(self) -> None:
        """Restart the random stream from the seed."""
        self._rng = np.random.default_rng(self.seed)
        self._buffer = np.empty((0, 2))
        self._index = 0
        self._held_for = math.inf
        self._t_s = 0.0
        cfg = self.config
        self.v_b = cfg.mean_v_mps
        self.omega_b = cfg.mean_omega_radps
        if cfg.kind in (BiasKind.CONSTANT, BiasKind.OU):
            z_v, z_w = self._normal()
            self.v_b = cfg.mean_v_mps + cfg.std_v_mps * z_v
            self.omega_b = cfg.mean_omega_radps + cfg.std_omega_radps * z_w

    def _normal(self) -> tuple[float, float]:
        if self._index >= len(self._buffer):
            self._buffer = self._rng.standard_normal((self._CHUNK, 2))
            self._index = 0
        z = self._buffer[self._index]
        self._index += 1
        return float(z[0]), float(z[1])

    def sample(self, dt_s: float) -> tuple[float, float]:
        """Return (v_b, omega_b) for the next step of ``dt_s`` seconds."""
        cfg = self.config
        drifting = cfg.drift_v_mps_per_s != 0.0 or cfg.drift_omega_radps_per_s != 0.0
        if drifting:
            # the same draws about a moving mean: shift out, sample, shift back in
            shift_v = cfg.drift_v_mps_per_s * self._t_s
            shift_w = cfg.drift_omega_radps_per_s * self._t_s
            self.v_b -= shift_v
            self.omega_b -= shift_w
            self._t_s += dt_s
            v_b, w_b = self._sample_steady(dt_s)
            self.v_b = v_b + cfg.drift_v_mps_per_s * self._t_s
            self.omega_b = w_b + cfg.drift_omega_radps_per_s * self._t_s
            return self.v_b, self.omega_b
        return self._sample_steady(dt_s)

    def _sample_steady(self, dt_s: float) -> tuple[float, float]:
        cfg = self.config
        kind = cfg.kind
        if kind is BiasKind.WHITE:
            z_v, z_w = self._normal()
            self.v_b = cfg.mean_v_mps + cfg.std_v_mps * z_v
            self.omega_b = cfg.mean_omega_radps + cfg.std_omega_radps * z_w
        elif kind is BiasKind.HELD:
            self._held_for += dt_s
            if self._held_for >= cfg.hold_s - 1e-12:
                self._held_for = 0.0
                z_v, z_w = self._normal()
                self.v_b = cfg.mean_v_mps + cfg.std_v_mps * z_v
                self.omega_b = cfg.mean_omega_radps + cfg.std_omega_radps * z_w
        elif kind is BiasKind.OU:
            decay = math.exp(-dt_s / cfg.ou_tau_s)
            spread = math.sqrt(1.0 - decay * decay)
            z_v, z_w = self._normal()
            self.v_b = cfg.mean_v_mps + decay * (self.v_b - cfg.mean_v_mps) \
                + spread * cfg.std_v_mps * z_v
            self.omega_b = cfg.mean_omega_radps + decay * (self.omega_b - cfg.mean_omega_radps) \
                + spread * cfg.std_omega_radps * z_w
        elif kind is BiasKind.NONE:
            self.v_b = 0.0
            self.omega_b = 0.0
        return self.v_b, self.omega_b
