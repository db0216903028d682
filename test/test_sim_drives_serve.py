"""
``sim_drives --serve PORT``: the simulated drives on a localhost bus other processes reach.

Issue 17 item 6: there was no documented way to run ``chair.launch.py`` against simulated
drives in another process (python-can's ``virtual`` bus is in-process; no vcan here).  The
executable serves a bus on ``ws://127.0.0.1:PORT/`` and puts two drives on it; a client in
this process (another process from the drives') reads objects of both drives by SDO, as the
bridge does when it configures them.
"""

from __future__ import annotations

import socket
import subprocess
import sys
import time

import canopen
import pytest

pytestmark = [pytest.mark.realtime]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return int(s.getsockname()[1])


def _listening(port: int) -> bool:
    try:
        socket.create_connection(('127.0.0.1', port), 0.1).close()
        return True
    except OSError:
        return False


def test_served_drives_answer_a_client_in_another_process():
    port = _free_port()
    proc = subprocess.Popen([sys.executable, '-m', 'wheelchair_control.can.sim_drives',
                             '--serve', str(port), '--invert-right'],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 20.0
        while not _listening(port):
            assert proc.poll() is None, proc.communicate()[0]
            assert time.monotonic() < deadline, 'the bus server did not start'
            time.sleep(0.05)
        url = f'ws://127.0.0.1:{port}/'
        network = canopen.Network()
        network.connect(interface='remote', channel=url, receive_own_messages=False)
        try:
            for node_id in (1, 2):
                node = canopen.RemoteNode(node_id, None)
                network.add_node(node)
                device_type = node.sdo.upload(0x1000, 0)  # CiA 402: the device profile
                assert int.from_bytes(device_type[:2], 'little') == 402
        finally:
            network.disconnect()
    finally:
        proc.terminate()
        out = proc.communicate(timeout=10)[0]
    assert proc.returncode == 0, out
    assert f'can.channel:={url}' in out
