"""Run every ``bench/bench_*.py`` in turn (``make bench``); each prints its own table."""

from __future__ import annotations

import os
from pathlib import Path
import random
import subprocess
import sys


def main() -> int:
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.setdefault('ROS_DOMAIN_ID', str(random.randint(1, 100)))
    status = 0
    for script in sorted(Path(__file__).parent.glob('bench_*.py')):
        print(f'\n## {script.name}\n', flush=True)
        result = subprocess.run([sys.executable, str(script)], env=env)
        status = status or result.returncode
    return status


if __name__ == '__main__':
    sys.exit(main())
