"""Test-wide set-up: DDS stays on loopback and every run gets its own ROS domain."""

from __future__ import annotations

import os
import random

# Set before any test imports rclpy: rcl reads these when a context is initialised.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(random.SystemRandom().randint(1, 100)))
os.environ.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')


def pytest_configure(config):
    config.addinivalue_line('markers', 'slow: a test that takes more than a few seconds')
    config.addinivalue_line('markers', 'ros: a test that starts real rclpy over DDS')
    config.addinivalue_line('markers', 'realtime: a test that runs on the wall clock (timing '
                            'of a shared machine can fail it)')
