"""
Measurement latency: a platform whose pose source and odometry report what was, not what is.

:class:`LatentPlatform` wraps any :class:`~wheelchair_control.core.paper_platform.Platform`.
The truth (``true_pose``, ``true_velocity``) is the wrapped platform's; what the controller and
the ``odom`` topic see is ``pose_latency_s`` (the pose of :meth:`LatentPlatform.measurement`)
and ``odom_latency_s`` (encoder velocity, encoder pose, wheels) old.  The platform is sampled
once per step, so a value between two samples is interpolated linearly between them (exact for
latencies that are whole steps; within a 0.1 s step the pose moves along a near-straight arc).
Before the first sample, the first sample is reported.  Latency 0 reports the present.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wheelchair_control.core.controller import Command, Measurement
from wheelchair_control.core.geometry import Pose
from wheelchair_control.core.paper_platform import Platform, WheelState

#: Snapshot columns: t, true pose (x, y, theta), encoder velocity (v, omega), encoder pose
#: (x, y, theta), wheels (positions left, right, velocities left, right).
_T = 0
_WHEELS = slice(9, 13)


@dataclass(frozen=True)
class LatencyConfig:
    """Age of the pose [s] and of the odometry (encoder velocity and pose, wheels) [s]."""

    pose_latency_s: float = 0.0
    odom_latency_s: float = 0.0

    def __post_init__(self) -> None:
        for name in ('pose_latency_s', 'odom_latency_s'):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f'{name} must be >= 0')

    @property
    def active(self) -> bool:
        """Return whether any latency is set."""
        return self.pose_latency_s > 0.0 or self.odom_latency_s > 0.0


class LatentPlatform:
    """A platform seen through latent measurements (see the module docstring)."""

    def __init__(self, inner: Platform, config: LatencyConfig) -> None:
        self.inner = inner
        self.config = config
        longest = max(config.pose_latency_s, config.odom_latency_s)
        self._history_s = longest
        self._rows: list[np.ndarray] = []
        #: Simulated time [s], the wrapped platform's.
        self.t = inner.t
        self._snapshot()

    def _snapshot(self) -> None:
        p = self.inner
        pose, enc_pose, wheels = p.true_pose(), p.encoder_pose(), p.wheels()
        v, w = p.encoder_velocity()
        row = np.array([p.t, pose.x, pose.y, pose.theta, v, w, enc_pose.x, enc_pose.y,
                        enc_pose.theta, *wheels], dtype=float)
        self._rows.append(row)
        # keep what the longest latency needs, plus the sample before it
        while len(self._rows) > 2 and self._rows[1][_T] <= p.t - self._history_s - 1e-12:
            self._rows.pop(0)

    def _at(self, latency_s: float) -> np.ndarray:
        """Return the snapshot of ``latency_s`` ago, interpolated between two samples."""
        rows = self._rows
        t = self.inner.t - latency_s
        if latency_s <= 0.0 or t >= rows[-1][_T]:
            return rows[-1]
        if t <= rows[0][_T]:
            return rows[0]
        for before, after in zip(rows[:-1], rows[1:]):
            if before[_T] <= t <= after[_T]:
                span = after[_T] - before[_T]
                f = 0.0 if span <= 0.0 else (t - before[_T]) / span
                return before + f * (after - before)
        return rows[-1]

    def reset(self, pose: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        """Reset the wrapped platform and forget the history."""
        self.inner.reset(pose)
        self.t = self.inner.t
        self._rows = []
        self._snapshot()

    def step(self, dt_s: float, command: Command) -> None:
        """Step the wrapped platform and record its new state."""
        self.inner.step(dt_s, command)
        self.t = self.inner.t
        self._snapshot()

    def true_pose(self) -> Pose:
        """Return the true pose of C now."""
        return self.inner.true_pose()

    def true_velocity(self) -> tuple[float, float]:
        """Return the true (v, omega) now."""
        return self.inner.true_velocity()

    def measured_pose(self) -> Pose:
        """Return the pose of C that the pose source reports: ``pose_latency_s`` old."""
        row = self._at(self.config.pose_latency_s)
        return Pose(float(row[1]), float(row[2]), float(row[3]))

    def encoder_pose(self) -> Pose:
        """Return the encoder-odometry pose of C, ``odom_latency_s`` old."""
        row = self._at(self.config.odom_latency_s)
        return Pose(float(row[6]), float(row[7]), float(row[8]))

    def encoder_velocity(self) -> tuple[float, float]:
        """Return the encoder (v, omega), ``odom_latency_s`` old."""
        row = self._at(self.config.odom_latency_s)
        return float(row[4]), float(row[5])

    def wheels(self) -> WheelState:
        """Return the encoder view of the wheels, ``odom_latency_s`` old."""
        row = self._at(self.config.odom_latency_s)
        return WheelState(*(float(x) for x in row[_WHEELS]))

    def measurement(self) -> Measurement:
        """Return the controller's view: the latent pose and the latent encoder velocity."""
        pose = self.measured_pose()
        v, w = self.encoder_velocity()
        return Measurement(pose.x, pose.y, pose.theta, v, w)
