"""The algorithm layers import with rclpy and every message package blocked."""

from __future__ import annotations

import pkgutil
import subprocess
import sys
from pathlib import Path

import wheelchair_control

ROS_FREE_LAYERS = ('core', 'can', 'offline', 'cli')

BLOCKER = r'''
import importlib.abc, sys

class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        top = name.split('.')[0]
        if top in ('rclpy', 'rosidl_runtime_py', 'rosgraph_msgs', 'builtin_interfaces') \
                or top.endswith('_msgs') or top.endswith('_srvs') or top.endswith('_interfaces'):
            raise ImportError(f'blocked: {name} (the algorithm layer must not import ROS)')
        return None

sys.meta_path.insert(0, Block())
import importlib
for name in sys.argv[1:]:
    importlib.import_module(name)
leaked = [m for m in sys.modules if m.split('.')[0] == 'rclpy' or m.endswith('_msgs')]
assert not leaked, leaked
print('ok', len(sys.argv) - 1)
'''


def algorithm_modules():
    root = Path(wheelchair_control.__file__).parent
    names = []
    for layer in ROS_FREE_LAYERS:
        package = f'wheelchair_control.{layer}'
        names.append(package)
        for info in pkgutil.walk_packages([str(root / layer)], prefix=package + '.'):
            names.append(info.name)
    return names


def test_algorithm_layers_import_without_ros():
    modules = algorithm_modules()
    assert 'wheelchair_control.core.controller' in modules
    result = subprocess.run([sys.executable, '-c', BLOCKER, *modules], capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.strip() == f'ok {len(modules)}'


def test_the_blocker_really_blocks():
    result = subprocess.run([sys.executable, '-c', BLOCKER, 'rclpy'], capture_output=True,
                            text=True, timeout=60)
    assert result.returncode != 0 and 'blocked: rclpy' in result.stderr
