"""The local-position outputs' time order over a real loopback UDP socket: ODOMETRY / VISION_POSITION_ESTIMATE
``time_usec`` never goes backwards while image fixes (ready a processing delay after their capture) and filter
predictions (stamped when sent, at ``propagate_hz``) interleave; GPS_INPUT keeps the capture time."""

from __future__ import annotations

import time

import pytest

from navsvc.link import wait_for

from .fault_rig import udp_rig  # noqa: F401  (fixture)

PROPAGATE_HZ = 30.0
CAPTURE_AGE_S = 0.15  # each frame reaches the daemon this long after its capture: predictions went out meanwhile
N_FRAMES = 4


def _stamp(msg) -> int:
    return int(msg.time_usec if msg.get_type() == "ODOMETRY" else msg.usec)


@pytest.mark.timeout(60)
def test_local_outputs_time_never_goes_backwards_with_fixes_and_predictions_interleaved(textured_map, udp_rig):
    rig = udp_rig(textured_map, outputs=("gps_input", "odometry", "vision_position_estimate"),
                  propagate_hz=PROPAGATE_HZ, init_sigma_m=5.0)
    boot_s = time.monotonic() - 1.0

    def ap_us() -> int:
        return int((time.monotonic() - boot_s) * 1e6) // 1000 * 1000

    rig.start_tracking(ap_us())
    fixes = []  # (capture time on the autopilot clock, time_usec the local outputs got for the fix)
    for k in range(1, N_FRAMES + 1):
        time.sleep(0.25)  # predictions flow
        t_capture = ap_us() - int(CAPTURE_AGE_S * 1e6)
        rig.ap.state(t_capture)
        sent = rig.daemon.stats.fixes_sent
        rig.push(rig.view(de_m=1.0 * k), t_capture, name=f"f{k}")
        assert rig.daemon.stats.fixes_sent == sent + 1, f"frame {k} gave no fix"
        fixes.append((t_capture, rig.daemon.publisher.last_fix_local_time_us))
    time.sleep(0.2)
    assert wait_for(lambda: {_stamp(m) for m in rig.ap.of("ODOMETRY")} >= {t for _, t in fixes}, 2.0)

    for kind in ("ODOMETRY", "VISION_POSITION_ESTIMATE"):
        stamps = [_stamp(m) for m in rig.ap.of(kind)]  # in arrival order
        back = [(a, b) for a, b in zip(stamps, stamps[1:]) if b <= a]
        assert not back, f"{kind} time_usec went backwards or repeated: {back[:3]}"
    odo = [_stamp(m) for m in rig.ap.of("ODOMETRY")]
    for t_capture, t_sent in fixes:
        # the fix went out as the filter state at the time of sending, not at its (older) capture time ...
        assert t_sent - rig.daemon.autopilot_to_local_us(t_capture) >= 0.8 * CAPTURE_AGE_S * 1e6
        # ... with predictions on both sides of it
        i = odo.index(t_sent)
        assert 0 < i < len(odo) - 1 and odo[i - 1] > rig.daemon.autopilot_to_local_us(t_capture)
    assert rig.daemon.stats.propagated >= N_FRAMES * 3
    # GPS_INPUT is a receiver's measurement: it keeps the frame's capture time
    gps = rig.gps_inputs()
    assert [m.time_usec for m in gps[1:]] == [t for t, _ in fixes]
    assert all(m.fix_type == 3 for m in gps)
