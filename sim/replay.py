"""Replay a sequence through the real daemon: frames through its camera interface, telemetry and position messages
over a real UDP socket to the autopilot emulator, fixes scored against ground truth.

Timing: by default the replay runs as fast as the daemon localizes (each frame is pushed once the previous one is
done). With ``realtime`` each frame is pushed no earlier than its sequence time after the start (wall clock), and
still waits for the daemon, so a daemon slower than the sequence makes the replay fall behind rather than drop
frames. The emulated autopilot clock is ``BOOT_OFFSET_US`` + the sequence time, and frames are stamped on it, as a
camera triggered by the autopilot would be. GNSS is available for the first frame only (the initial position),
then lost.

Output (``output``): the daemon sends ``gps_input``, ``hil_gps`` or ``odometry`` (``[outputs] enabled``), and the
emulator's message for each frame is scored. Matching a frame to its message, once the daemon has finished the
frame: GPS_INPUT by ``time_usec`` (the frame's autopilot time); ODOMETRY by ``time_usec`` = the stamp the
daemon's publisher sent for the frame's fix (:attr:`navsvc.publish.Publisher.last_fix_local_time_us`: the filter
state after the fix at the time of sending, so the local stream's time never goes backwards; its position is
scored against the frame's ground truth, so it includes the vehicle's motion over the processing time; propagated
ODOMETRY between frames is judged but not scored); HIL_GPS (stamped with UTC, never propagated) by order: the daemon's n-th HIL_GPS is the emulator's n-th.
:func:`output_params` sets the autopilot parameters that make the flavour listen to the chosen output (PX4
``MAV_USEHILGPS = 1`` for HIL_GPS; ArduPilot ``VISO_TYPE = 1``, ``EK3_SRC1_POSXY = 6`` for ODOMETRY); the caller's
``autopilot_params`` win over them.

Two counts per run: ``fixes`` = frames whose message claims a fix (fix_type >= 3, ODOMETRY quality > 0), scored in
``error_m`` / ``within_m`` / CEP..., and ``accepted_fixes`` = those the emulated autopilot accepted under its flight
stack's rules (:mod:`sim.acceptance`), scored in ``accepted_error_m`` / ``accepted_within_m``; ``rejected`` counts
the refused fixes by reason. The track state after each frame is read from the daemon (``estimator.state``) while
it waits for the next frame, for ``lock_losses``. ``closed_loop``: see :mod:`sim.closed_loop`. ``stacks``
(:class:`sim.stacks.StackSpec`): further flight stacks judging the same run (the daemon also sends their outputs),
each with its own closed loop (``closed_loop``'s config, or the default), in the report's ``stacks`` block.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import threading
import time
from pathlib import Path

from maps import Mosaic
from maps.progress import Progress
from navsvc.camera import Frame, FrameFeed, read_image
from navsvc.config import LocalizerConfig, NavConfig
from navsvc.daemon import NavDaemon
from navsvc.errors import FrameError
from navsvc.link import MavlinkConnection, wait_for
from navsvc.localizers import create_localizer

from .autopilot import AutopilotEmulator, ReceivedPosition
from .closed_loop import ClosedLoop, ClosedLoopConfig
from .errors import SequenceError, SimConfigError
from .replay_options import AUTOPILOTS, OUTPUTS
from .scoring import FrameObservation, ReplayReport, frame_result, score
from .sequence import Sequence, SequenceItem
from .stacks import StackPanel, StackSpec

log = logging.getLogger(__name__)

BOOT_OFFSET_US = 10_000_000
# each stack's recommended output (sim.acceptance_ardupilot / sim.acceptance_px4 RECOMMENDED_OUTPUT): ODOMETRY,
# as ExternalNav (ArduPilot) and external vision (PX4); the replay's default when no output is named
RECOMMENDED_OUTPUT = {"ardupilot": "odometry", "px4": "odometry"}
MESSAGE_WAIT_S = 2.0


def output_params(autopilot: str, output: str) -> dict[str, float]:
    """Autopilot parameters under which ``autopilot`` uses ``output`` at all (the rest of its checks still apply)."""
    if autopilot == "px4" and output == "hil_gps":
        return {"MAV_USEHILGPS": 1}  # PX4 ignores HIL_GPS outside HIL mode unless MAV_USEHILGPS = 1
    if autopilot == "ardupilot" and output == "odometry":
        return {"VISO_TYPE": 1, "EK3_SRC1_POSXY": 6}  # AP_VisualOdom MAVLink backend, EKF3 XY from ExternalNav
    return {}


class _Matcher:
    """Finds the emulator's message for the frame the daemon has just finished."""

    def __init__(self, output: str, daemon: NavDaemon, emulator: AutopilotEmulator):
        self.output, self.daemon, self.emulator = output, daemon, emulator

    def find(self, t_boot_us: int, start: int) -> ReceivedPosition | None:
        em, d = self.emulator, self.daemon
        if self.output == "gps_input":
            return em.wait_for_position(lambda p: p.msg_type == "GPS_INPUT" and p.time_usec == t_boot_us,
                                        start, MESSAGE_WAIT_S)
        if self.output == "odometry":
            t_local = d.publisher.last_fix_local_time_us
            if t_local is None:
                return None
            return em.wait_for_position(lambda p: p.msg_type == "ODOMETRY" and p.time_usec == t_local,
                                        start, MESSAGE_WAIT_S)
        nth = d.publisher.sent.get("hil_gps", 0)
        if nth < 1 or not wait_for(lambda: len(em.positions_of("HIL_GPS")) >= nth, MESSAGE_WAIT_S, poll_s=0.001):
            return None
        return em.positions_of("HIL_GPS")[nth - 1]


def _observe(item: SequenceItem, t_push: float | None, state: str | None, msg: ReceivedPosition | None,
             readable: bool = True) -> FrameObservation:
    if msg is None:
        return FrameObservation(item, readable, t_push, state)
    v = msg.verdict
    return FrameObservation(item, readable, t_push, state, msg.lat_deg, msg.lon_deg, msg.accuracy_m, msg.good,
                            msg.rx_monotonic_s, v.accepted, None if v.accepted else v.text, v.reason)


def progress_detail(observations: list[FrameObservation]) -> str:
    """``fixes N, median error M m`` over the frames so far (the replay's progress line)."""
    errors = sorted(r.error_m for r in map(frame_result, observations) if r.fixed and r.error_m is not None)
    if not errors:
        return "fixes 0"
    mid = len(errors) // 2
    median = errors[mid] if len(errors) % 2 else 0.5 * (errors[mid - 1] + errors[mid])
    return f"fixes {len(errors)}, median error {median:.1f} m"


def replay(sequence: Sequence, map_path: str | Path, localizer: str = "ncc", hfov_deg: float | None = None,
           config: NavConfig | None = None, autopilot: str = "ardupilot",
           autopilot_params: dict[str, float] | None = None, output: str | None = "gps_input", realtime: bool = False,
           closed_loop: ClosedLoopConfig | None = None, stacks: tuple[StackSpec, ...] = ()) -> ReplayReport:
    """Run ``sequence`` over the map at ``map_path`` and score it; the emulator applies ``autopilot``'s acceptance
    rules with :func:`output_params` and then ``autopilot_params`` over its defaults; ``output`` None: the
    stack's recommended output (:data:`RECOMMENDED_OUTPUT`; ``navsvc replay`` without ``--output``). The library
    default stays ``gps_input``, which the integrity calibration and the older reports were measured with."""
    hfov = hfov_deg if hfov_deg is not None else sequence.hfov_deg
    if hfov is None:
        raise SequenceError(f"{sequence.name}: camera field of view unknown: give --hfov-deg, a camera.json "
                            f"({{\"hfov_deg\": ...}}) or a footprint_width_m column in flight.csv")
    if output is None and autopilot in RECOMMENDED_OUTPUT:
        output = RECOMMENDED_OUTPUT[autopilot]
    if output not in OUTPUTS:
        raise SimConfigError(f"replay output must be one of {', '.join(OUTPUTS)}, got {output!r}")
    if autopilot not in AUTOPILOTS:
        raise SimConfigError(f"autopilot must be one of {', '.join(AUTOPILOTS)}, got {autopilot!r}")
    params = {**output_params(autopilot, output), **dict(autopilot_params or {})}
    base = config or NavConfig()
    items = list(sequence)
    loop = ClosedLoop(closed_loop, items) if closed_loop is not None else None
    panel = StackPanel(stacks, items, closed_loop or ClosedLoopConfig(), output_params) if stacks else None
    outputs = list(dict.fromkeys([output] + (panel.outputs if panel is not None else [])))
    mosaic = Mosaic(map_path, in_memory_mb=base.map.in_memory_mb)
    with mosaic, AutopilotEmulator("udpin:127.0.0.1:0", flavour=autopilot, params=params) as emulator:
        if panel is not None:
            panel.attach(emulator)
        cfg = dataclasses.replace(
            base,
            link=dataclasses.replace(base.link, address=f"udpout:127.0.0.1:{emulator.port}"),
            localizer=LocalizerConfig(name=localizer, options=dict(base.localizer.options)
                                      if base.localizer.name == localizer else {}),
            estimator=dataclasses.replace(base.estimator, hfov_deg=float(hfov)),
            outputs=dataclasses.replace(base.outputs, enabled=outputs))
        loc = create_localizer(cfg.localizer.name, **cfg.localizer.options)
        feed = FrameFeed()
        link = MavlinkConnection.open(cfg.link.address, system_id=cfg.link.system_id,
                                      component_id=cfg.link.component_id, heartbeat_hz=cfg.link.heartbeat_hz)
        with loc, link:
            daemon = NavDaemon(cfg, mosaic, loc, link, feed)
            worker = threading.Thread(target=daemon.run, name="navsvc-daemon", daemon=True)
            worker.start()
            emulator.wait_for_companion(timeout_s=5.0)
            matchers = {name: _Matcher(name, daemon, emulator) for name in outputs}
            observations: list[FrameObservation] = []
            # a line every 8 s after a frame: within 10 s even at 2 s a frame (sift on 2 loaded cores: 1.5 s)
            progress = Progress(f"replay {sequence.name} ({localizer})", len(items), "frames", every_s=8.0)
            t_start = time.perf_counter()
            for item in items:
                progress.update(len(observations), lambda: progress_detail(observations))
                if realtime:
                    lag_s = t_start + (item.t_us - items[0].t_us) / 1e6 - time.perf_counter()
                    if lag_s > 0:
                        time.sleep(lag_s)
                t_boot_us = BOOT_OFFSET_US + item.t_us
                gnss = (item.truth_lat_deg, item.truth_lon_deg) if item.index == items[0].index else None
                nav = loop.advance(item) if loop is not None else None
                if panel is not None:
                    if gnss is not None:
                        panel.note_real_gnss(t_boot_us)
                    panel.advance(item)
                emulator.send_state(t_boot_us, item.yaw_deg, item.alt_agl_m, item.alt_msl_m, gnss,
                                    roll_deg=item.roll_deg, pitch_deg=item.pitch_deg, position_latlon=nav)
                try:
                    image = read_image(item.image_path)
                except FrameError as exc:
                    log.error("%s", exc)
                    # never pushed: the daemon's state is still the one after the previous frame
                    observations.append(_observe(item, None, str(daemon.estimator.state), None, readable=False))
                    if loop is not None:
                        loop.record()
                    if panel is not None:
                        panel.record_only()
                    continue
                sent_before = daemon.stats.fixes_sent
                start = emulator.position_count()
                t_push = time.monotonic()
                done = feed.push(Frame(image, t_boot_us, clock="autopilot", name=item.image_path.name), wait=True)
                state = str(daemon.estimator.state) if done else None
                risk = float(daemon.estimator.integrity.risk) if done else None
                fixed = daemon.stats.fixes_sent > sent_before
                msg = matchers[output].find(t_boot_us, start) if fixed else None
                if panel is not None:
                    panel.on_frame({name: (msg if name == output else matchers[name].find(t_boot_us, start))
                                    if fixed else None for name in outputs})
                obs = dataclasses.replace(_observe(item, t_push, state, msg), integrity_risk=risk)
                observations.append(obs)
                if loop is not None:
                    if obs.good and obs.accepted and obs.fix_lat_deg is not None:
                        # the noise the stack fuses with (per axis, Verdict.noise_m) as the loop's DRMS sigma
                        noise = msg.verdict.noise_m if msg is not None else None
                        loop.correct(obs.fix_lat_deg, obs.fix_lon_deg,
                                     obs.sigma_m if noise is None else noise * math.sqrt(2.0))
                    loop.record()
            feed.close()
            worker.join(timeout=60.0)
            wall_s = time.perf_counter() - t_start
            progress.finish(lambda: progress_detail(observations), done=len(observations))
    processed = sum(1 for o in observations if o.readable)
    return score(observations, sequence=sequence.name, map=str(map_path), localizer=localizer,
                 daemon_errors=daemon.stats.errors, fps=processed / wall_s if wall_s > 0 else 0.0, wall_s=wall_s,
                 autopilot=autopilot, output=output, autopilot_params=params, realtime=realtime,
                 closed_loop=loop.summary() if loop is not None else None,
                 stacks=panel.summary() if panel is not None else None)
