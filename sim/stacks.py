"""Several flight stacks judging one replay: each stack's rules and closed loop over the same daemon run.

The daemon's messages do not depend on what the autopilot does with them (it reads attitude and height from the
autopilot, and its GNSS only to start), so one run that sends every output the stacks listen to can be judged by
each of them: ArduPilot with its recommended ODOMETRY / ExternalNav parameters and with its defaults (GPS_INPUT),
PX4 with ODOMETRY as external vision and with HIL_GPS. A :class:`StackPanel` listens on the emulator's connection
beside the emulator, keeps one :class:`sim.acceptance.JudgeContext` per :class:`StackSpec` (the stack's defaults,
then :func:`sim.replay.output_params` for its output, then the spec's own parameters), judges every position
message with that stack's rules (:func:`sim.acceptance.judges_for`, and the emulator's "EKF origin not set" rule
for ODOMETRY / VISION_POSITION_ESTIMATE), and runs one :class:`sim.closed_loop.ClosedLoop` per stack: the same
drift realisation (same config and seed), corrected by the fixes *that* stack accepted, with the noise it fuses
them with (:attr:`sim.acceptance.Verdict.noise_m`).
"""

from __future__ import annotations

import logging
import math
import threading
from dataclasses import dataclass, field
from typing import Mapping, Sequence

from .acceptance import JUDGED_TYPES, LOCAL_POSITION_TYPES, JudgeContext, Verdict, judges_for
from .closed_loop import ClosedLoop, ClosedLoopConfig
from .errors import SimConfigError
from .sequence import SequenceItem

log = logging.getLogger(__name__)

VERDICT_WAIT_S = 1.0
MESSAGE_TYPE = {"gps_input": "GPS_INPUT", "hil_gps": "HIL_GPS", "odometry": "ODOMETRY",
                "vision_position_estimate": "VISION_POSITION_ESTIMATE"}  # the panel listens after the emulator: its verdict follows the emulator's by microseconds


@dataclass(frozen=True)
class StackSpec:
    """One emulated flight stack: ``flavour`` (ardupilot / px4), the ``output`` it is fed, ``params`` over its
    defaults and the output's enabling parameters, and a ``label`` (``ardupilot/odometry/recommended``)."""

    label: str
    flavour: str
    output: str
    params: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.flavour not in ("ardupilot", "px4"):
            raise SimConfigError(f"stack {self.label!r}: flavour must be ardupilot or px4, got {self.flavour!r}")


def dense_stacks() -> tuple[StackSpec, ...]:
    """The stacks every dense flight is judged by: each stack's recommended parameters (ODOMETRY) and its defaults
    (ArduPilot: GPS_INPUT on GPS1_TYPE = 14; PX4: HIL_GPS, which needs MAV_USEHILGPS = 1 to be heard at all)."""
    from . import acceptance_ardupilot as ap
    from . import acceptance_px4 as px4

    return (StackSpec("ardupilot/odometry/recommended", "ardupilot", "odometry", dict(ap.RECOMMENDED_PARAMS)),
            StackSpec("ardupilot/gps_input/defaults", "ardupilot", "gps_input", {}),
            StackSpec("px4/odometry/recommended", "px4", "odometry", dict(px4.RECOMMENDED_PARAMS)),
            StackSpec("px4/hil_gps/defaults", "px4", "hil_gps", {}))


class _Stack:
    def __init__(self, spec: StackSpec, params: Mapping[str, float], system_id: int, loop: ClosedLoop):
        defaults, self.judges = judges_for(spec.flavour)
        if spec.flavour == "px4":
            defaults["MAV_SYS_ID"] = system_id
        unknown = sorted(set(params) - set(defaults))
        if unknown:
            raise SimConfigError(f"stack {spec.label!r}: unknown {spec.flavour} parameter(s) {', '.join(unknown)}")
        self.spec = spec
        self.params = {**defaults, **dict(params)}
        self.set_params = dict(params)
        self.ctx = JudgeContext(self.params, system_id)
        self.loop = loop
        self.verdicts: dict[tuple[str, int], Verdict] = {}
        self.fixes = 0
        self.accepted = 0
        self.rejected: dict[str, int] = {}


class StackPanel:
    """Judges for ``stacks`` over ``items`` (the replay's frames); ``output_params(flavour, output)`` gives the
    parameters that make a stack listen to its output (:func:`sim.replay.output_params`)."""

    def __init__(self, stacks: Sequence[StackSpec], items: Sequence[SequenceItem], loop_config: ClosedLoopConfig,
                 output_params, system_id: int = 1):
        labels = [s.label for s in stacks]
        if len(set(labels)) != len(labels):
            raise SimConfigError(f"stack labels must be unique, got {labels}")
        self._stacks = [_Stack(s, {**output_params(s.flavour, s.output), **dict(s.params)}, system_id,
                               ClosedLoop(loop_config, items)) for s in stacks]
        self._cond = threading.Condition()
        self._origin_known = False

    @property
    def outputs(self) -> list[str]:
        return list(dict.fromkeys(s.spec.output for s in self._stacks))

    def attach(self, emulator) -> None:
        """Listen on the emulator's connection (after the emulator's own listener)."""
        emulator.connection.add_listener(self.on_message)

    def on_message(self, msg) -> None:
        kind = msg.get_type()
        if kind == "SET_GPS_GLOBAL_ORIGIN":
            with self._cond:
                self._origin_known = True
                for s in self._stacks:
                    s.ctx.origin_known = True
            return
        if kind not in JUDGED_TYPES:
            return
        with self._cond:
            for s in self._stacks:
                if MESSAGE_TYPE.get(s.spec.output) != kind:
                    continue  # a stack is fed its own output only (the others' clocks would confuse its timers)
                v = s.judges[kind](msg, s.ctx)
                if v.accepted and kind in LOCAL_POSITION_TYPES and not self._origin_known:
                    v = Verdict.reject(kind, v.time_usec, "no_origin", f"{kind} not used: EKF origin not set")
                s.verdicts[(kind, int(v.time_usec))] = v
            self._cond.notify_all()

    def note_real_gnss(self, t_boot_us: int) -> None:
        """The vehicle's receiver had a fix at ``t_boot_us`` (the emulator streamed GPS_RAW_INT): it sets the origin."""
        with self._cond:
            self._origin_known = True
            for s in self._stacks:
                s.ctx.note_real_gnss(t_boot_us)

    def advance(self, item: SequenceItem) -> None:
        for s in self._stacks:
            s.loop.advance(item)

    def _verdict(self, s: _Stack, msg) -> Verdict | None:
        key = (msg.msg_type, int(msg.time_usec))
        with self._cond:
            self._cond.wait_for(lambda: key in s.verdicts, timeout=VERDICT_WAIT_S)
            return s.verdicts.get(key)

    def on_frame(self, messages: Mapping[str, object | None]) -> None:
        """The frame's message per output (a :class:`sim.autopilot.ReceivedPosition` or None): each stack judges
        its own, fuses it into its closed loop when accepted, and records the frame."""
        for s in self._stacks:
            msg = messages.get(s.spec.output)
            if msg is not None and msg.good and msg.lat_deg is not None:
                s.fixes += 1
                v = self._verdict(s, msg)
                if v is not None and v.accepted:
                    s.accepted += 1
                    sigma = v.noise_m * math.sqrt(2.0) if v.noise_m is not None else msg.accuracy_m
                    s.loop.correct(msg.lat_deg, msg.lon_deg, sigma)
                else:
                    reason = "no_verdict" if v is None else (v.reason or "?")
                    s.rejected[reason] = s.rejected.get(reason, 0) + 1
            s.loop.record()

    def record_only(self) -> None:
        """A frame without messages (unreadable)."""
        for s in self._stacks:
            s.loop.record()

    def summary(self, per_frame: bool = False) -> dict:
        """One block per stack: flavour, output, parameters set, fixes it saw, accepted, rejected by reason, and its
        closed loop (without the per-frame samples unless ``per_frame``)."""
        out = {}
        for s in self._stacks:
            loop = s.loop.summary()
            samples = loop.get("per_frame") or []
            corridor = s.loop.config.corridor_m
            frac = sum(1 for x in samples if x["navsvc_m"] <= corridor) / len(samples) if samples else None
            if not per_frame:
                loop.pop("per_frame", None)
            out[s.spec.label] = {"flavour": s.spec.flavour, "output": s.spec.output, "params": s.set_params,
                                 "fixes": s.fixes, "accepted": s.accepted,
                                 "rejected": dict(sorted(s.rejected.items(), key=lambda kv: (-kv[1], kv[0]))),
                                 "corridor_time_fraction": frac, "closed_loop": loop}
        return out
