"""A seeded quick subset of the fault campaign (``wheelchair-faults``) on the whole chain."""

from __future__ import annotations

import json

import pytest

pytestmark = [pytest.mark.realtime, pytest.mark.slow, pytest.mark.ros]

#: Classes that pass on the current chain: a stop by the drives (EMCY), by the bridge
#: (a drive fault) and a lost drive heartbeat.
QUICK_CLASSES = ('emcy', 'drive_fault', 'drive_heartbeat_lost')


@pytest.mark.timeout(300)
def test_quick_fault_subset_stops_within_d_max(tmp_path):
    from wheelchair_control.cli.faults import main

    out = tmp_path / 'faults.json'
    status = main(['--classes', ','.join(QUICK_CLASSES), '--injections', '2', '--seed', '3',
                   '--json', str(out), '--out', str(tmp_path / 'bags')])
    classes = json.loads(out.read_text(encoding='utf-8'))['classes']
    assert set(classes) == set(QUICK_CLASSES)
    for name, c in classes.items():
        why = [r['notes'] for r in c['per_injection']]
        assert c['injections'] == 2, name
        assert c['runaways'] == 0, (name, why)
        assert c['unrequested_resumes'] == 0, (name, why)
        assert c['max_stop_distance_m'] is not None, (name, why)
        for r in c['per_injection']:
            assert r['distance_m'] <= r['d_max_m'], (name, r)
        assert c['bags_intact'], (name, why)
        assert c['passed'], (name, why)
    assert status == 0
