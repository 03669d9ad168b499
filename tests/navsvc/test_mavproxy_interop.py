"""Interop through a real MAVProxy (pip MAVProxy 1.8.75): a pymavlink autopilot <-> MAVProxy <-> navsvc, as on a
companion computer where MAVProxy owns the flight controller's port and forwards it to navsvc with ``--out``.

navsvc listens (``udpin`` on a loopback port MAVProxy's ``--out`` sends to), locks onto MAVProxy's forwarding address
from the autopilot's HEARTBEAT, and its GPS_INPUT, ODOMETRY, COMMAND_ACK, AUTOPILOT_VERSION, PING and PARAM_VALUE
reach the autopilot through MAVProxy.

MAVProxy is not in the ``test`` extra: a plain ``pip install MAVProxy`` also pulls opencv-python (which shares the
``cv2`` package with opencv-python-headless), matplotlib and vtk. MAVProxy's router runs without them:
``pip install --no-deps MAVProxy==1.8.75 pyserial defusedxml``. Without it this test is skipped.
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from navsvc.link import mav, wait_for

from .peer_rig import peer_rig  # noqa: F401  (fixture)

_MISSING = [m for m in ("MAVProxy", "serial") if importlib.util.find_spec(m) is None]
pytestmark = pytest.mark.skipif(bool(_MISSING), reason=(
    f"MAVProxy is not importable (missing {', '.join(_MISSING)}): pip install --no-deps MAVProxy==1.8.75 pyserial "
    "defusedxml (a plain pip install pulls opencv-python, which clashes with opencv-python-headless)"))


@pytest.fixture
def mavproxy():
    """Start ``mavproxy(master_port, out_port)``: master udpout to the autopilot, one --out to navsvc."""
    procs: list[subprocess.Popen] = []

    def start(master_port: int, out_port: int) -> subprocess.Popen:
        p = subprocess.Popen([sys.executable, "-m", "MAVProxy.mavproxy", f"--master=udpout:127.0.0.1:{master_port}",
                              f"--out=udpout:127.0.0.1:{out_port}", "--daemon", "--non-interactive", "--no-state",
                              "--default-modules=", "--nowait"],
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, text=True)
        procs.append(p)
        return p

    yield start
    for p in procs:
        p.kill()
        p.communicate(timeout=10)


@pytest.mark.timeout(90)
def test_autopilot_mavproxy_navsvc(textured_map, peer_rig, mavproxy):
    rig = peer_rig(textured_map, mode="udpin", outputs=("gps_input", "odometry"))
    rig.ap.peer = None  # the autopilot answers MAVProxy, never navsvc directly
    proxy = mavproxy(rig.ap.port, rig.daemon_addr[1])
    assert rig.ap.wait_peer(30.0), "MAVProxy never reached the autopilot"
    mavproxy_master_addr = rig.ap.peer
    ours = lambda: [m for m in rig.ap.of("HEARTBEAT") if m.get_srcComponent() == 191]  # noqa: E731
    # locked on the autopilot, before any frame, navsvc is STANDBY (its HEARTBEAT comes back through MAVProxy)
    rig.ap.heartbeat()
    assert wait_for(lambda: rig.link.autopilot_sysid is not None, 5.0)
    assert wait_for(lambda: any(m.system_status == mav.MAV_STATE_STANDBY for m in ours()), 5.0)
    first = rig.start_tracking(1_000_000)  # HEARTBEAT, telemetry and a frame: the GPS_INPUT comes back via MAVProxy
    assert first.fix_type == 3 and proxy.poll() is None
    assert rig.link.gate.locked and rig.link.transport.peer != mavproxy_master_addr  # MAVProxy's --out socket
    rig.ap.state(2_000_000)
    assert rig.wait_telemetry(2_000_000)
    rig.push(rig.view(2.0), 2_000_000, name="second")
    assert wait_for(lambda: len(rig.gps_inputs()) == 2 and len(rig.ap.of("ODOMETRY")) == 2, 5.0)
    assert rig.error_m(rig.gps_inputs()[-1], de_m=2.0) < 1.0
    odo = rig.ap.of("ODOMETRY")[-1]
    assert (odo.frame_id, odo.child_frame_id, odo.get_srcComponent()) == (20, 12, 191)

    c, gcs = rig.ap.codec, mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    sent = [(c, c.command_long_encode(1, 191, mav.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0)),
            (gcs, gcs.command_long_encode(1, 191, mav.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 0, 1, 0, 0, 0, 0, 0, 0)),
            (c, c.command_int_encode(1, 191, 0, mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 0, 0, 1, 0, 0, 0, 0, 0,
                                     0))]
    for k, (codec, msg) in enumerate(sent):
        rig.ap.send(msg, codec)
        assert wait_for(lambda: len(rig.ap.of("COMMAND_ACK")) == k + 1, 5.0), f"command {k}: no COMMAND_ACK"
    acks = [(a.command, a.result, a.target_system) for a in rig.ap.of("COMMAND_ACK")]
    assert acks == [(512, mav.MAV_RESULT_ACCEPTED, 1), (246, mav.MAV_RESULT_UNSUPPORTED, 255),
                    (520, mav.MAV_RESULT_ACCEPTED, 1)]
    assert wait_for(lambda: len(rig.ap.of("AUTOPILOT_VERSION")) == 2, 3.0)
    rig.ap.send(gcs.ping_encode(77, 5, 0, 0), gcs)
    rig.ap.send(c.param_request_read_encode(1, 191, b"NAV_OUT_ENABLE", -1))
    assert wait_for(lambda: any(p.seq == 5 and p.target_system == 255 for p in rig.ap.of("PING")), 5.0)
    assert wait_for(lambda: len(rig.ap.of("PARAM_VALUE")) == 1, 5.0)
    assert rig.ap.of("PARAM_VALUE")[0].param_value == 1.0
    assert wait_for(lambda: any(m.system_status == mav.MAV_STATE_ACTIVE for m in ours()), 3.0)  # TRACKING
    assert ours()[0].system_status == mav.MAV_STATE_STANDBY and ours()[0].type == mav.MAV_TYPE_ONBOARD_CONTROLLER
    assert rig.daemon.stats.errors == 0 and proxy.poll() is None
