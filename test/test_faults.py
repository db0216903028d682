"""A seeded quick subset of the fault campaign (``wheelchair-faults``) on the whole chain."""

from __future__ import annotations

import json

import pytest

pytestmark = [pytest.mark.realtime, pytest.mark.slow, pytest.mark.ros]

#: One class of each way a stop comes about: the bridge latching a fault (EMCY), a drive that
#: leaves Operation Enabled by itself, the controller's input lost, the controller hung (the
#: bridge watchdog, then a latched stop), the bridge's SYNC loop hung (the drives' own
#: supervision), the bridge's process killed (drives in another process) and the occupant's
#: joystick taking over mid-trajectory (the bridge's own stop, autonomy not resumed).
QUICK_CLASSES = ('emcy', 'drive_leaves_op_enabled', 'pose_lost', 'controller_hang',
                 'bridge_sync_hang', 'bridge_process_crash', 'joystick_takeover')


@pytest.mark.timeout(600)
def test_quick_fault_subset_stops_within_d_max(tmp_path):
    from wheelchair_control.cli.faults import main

    out = tmp_path / 'faults.json'
    status = main(['--classes', ','.join(QUICK_CLASSES), '--injections', '2', '--seed', '3',
                   '--json', str(out), '--out', str(tmp_path / 'bags')])
    classes = json.loads(out.read_text(encoding='utf-8'))['classes']
    assert set(classes) == set(QUICK_CLASSES)
    for name, c in classes.items():
        assert 'error' not in c, (name, c['error'])  # a harness error, with its reason
        why = [r['notes'] for r in c['per_injection']]
        assert c['injections'] == 2, name
        assert c['runaways'] == 0, (name, why)
        assert c['unrequested_resumes'] == 0, (name, why)
        assert c['max_stop_distance_m'] is not None, (name, why)
        for r in c['per_injection']:
            assert r['distance_m'] <= r['d_max_m'], (name, r)
        # (the process class records no bag: None, not "intact")
        assert c['bags_intact'] is (None if name == 'bridge_process_crash' else True), (name, why)
        assert c['passed'], (name, why)
    assert status == 0
