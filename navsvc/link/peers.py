"""Peer policy: the daemon talks to its autopilot and nobody else.

The daemon locks onto the autopilot from its HEARTBEAT (a vehicle type, not a GCS / companion / gimbal, with a
flight stack in ``autopilot``), or onto the configured ``autopilot_system_id`` / ``autopilot_component_id``:

- before the lock only such a HEARTBEAT is taken; everything else is dropped (``unlocked_drops``);
- after it, messages from the autopilot's system id are taken (any of its components), messages from a
  ``gcs_system_ids`` id only when they are requests to us (commands, PARAM, PING: :data:`GCS_REQUESTS`, which a
  router or the autopilot forwards from a ground station), and everything else is dropped (``foreign_messages``);
- on a datagram link the transport is told the autopilot's address (:meth:`navsvc.link.transport.Transport.lock_peer`)
  and from then on sends only there and has the kernel drop datagrams from anybody else, so a flood from a stranger
  costs the daemon nothing but the kernel's work;
- when the autopilot is silent for ``relock_after_s`` the address lock is released and the next HEARTBEAT of the
  same system (and component) id locks again, wherever it comes from (an autopilot or router restarted on a new
  port); a listening TCP link drops a client that sent no autopilot HEARTBEAT for that long.

With MAVLink 2 signing the codec refuses unsigned or badly signed packets before this policy sees them, so a
stranger without the key can neither lock the daemon nor be heard after the lock.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from enum import Enum

from pymavlink.dialects.v20 import common as mavlink2

from ..errors import LinkError

log = logging.getLogger(__name__)

#: HEARTBEAT.type values that are never the autopilot itself, even if they name a flight stack
NOT_AUTOPILOT_TYPES = frozenset({mavlink2.MAV_TYPE_GCS, mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, mavlink2.MAV_TYPE_GIMBAL,
                                 mavlink2.MAV_TYPE_ADSB, mavlink2.MAV_TYPE_CAMERA, mavlink2.MAV_TYPE_ANTENNA_TRACKER})
#: what a ground station may send us (through the autopilot or a router): requests, never telemetry
GCS_REQUESTS = frozenset({"COMMAND_LONG", "COMMAND_INT", "PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET",
                          "PING", "HEARTBEAT"})


def is_autopilot_heartbeat(msg) -> bool:
    """A HEARTBEAT from a flight controller (not a GCS, companion, gimbal, camera, ...)."""
    return (msg.get_type() == "HEARTBEAT" and msg.autopilot != mavlink2.MAV_AUTOPILOT_INVALID
            and msg.type not in NOT_AUTOPILOT_TYPES)


@dataclass(frozen=True)
class PeerPolicy:
    """``autopilot_system_id`` / ``autopilot_component_id``: 0 = the first autopilot HEARTBEAT's; ``gcs_system_ids``:
    systems whose requests (:data:`GCS_REQUESTS`) we answer; ``relock_after_s``: silence after which the address
    lock is released."""

    autopilot_system_id: int = 0
    autopilot_component_id: int = 0
    gcs_system_ids: tuple[int, ...] = (255,)
    relock_after_s: float = 5.0

    def __post_init__(self) -> None:
        if not 0 <= self.autopilot_system_id <= 255 or not 0 <= self.autopilot_component_id <= 255:
            raise LinkError(f"autopilot system and component ids must be 0..255 (0: from its HEARTBEAT), got "
                            f"{self.autopilot_system_id} and {self.autopilot_component_id}")
        if any(not 1 <= int(s) <= 255 for s in self.gcs_system_ids):
            raise LinkError(f"GCS system ids must be 1..255, got {list(self.gcs_system_ids)}")
        if not self.relock_after_s > 0:
            raise LinkError(f"relock_after_s must be > 0, got {self.relock_after_s}")
        object.__setattr__(self, "gcs_system_ids", tuple(int(s) for s in self.gcs_system_ids))


class Verdict(Enum):
    DROP = 0
    TAKE = 1
    LOCK = 2  # take it, and lock the transport onto its sender


class PeerGate:
    """The policy's state on one link: whom we are locked onto, and a verdict for every decoded message. Used by
    :class:`navsvc.link.MavlinkConnection` on its receive thread only."""

    def __init__(self, policy: PeerPolicy):
        self.policy = policy
        self.system_id: int | None = policy.autopilot_system_id or None  # sticky once learnt
        self.component_id: int | None = policy.autopilot_component_id or None
        self.locked = False
        self.locks = 0
        self.foreign_messages = 0
        self.unlocked_drops = 0
        self._last_autopilot_s: float | None = None
        self._unlocked_since_s: float | None = None

    def _is_our_autopilot(self, msg) -> bool:
        if not is_autopilot_heartbeat(msg):
            return False
        if self.system_id is not None and msg.get_srcSystem() != self.system_id:
            return False
        return self.component_id is None or msg.get_srcComponent() == self.component_id

    def admit(self, msg, now_s: float) -> Verdict:
        src = msg.get_srcSystem()
        if not self.locked:
            if self._is_our_autopilot(msg):
                self.system_id, self.component_id = src, msg.get_srcComponent()
                self.locked, self._last_autopilot_s, self._unlocked_since_s = True, now_s, None
                self.locks += 1
                log.info("peer policy: locked onto the autopilot, system %d component %d", src, self.component_id)
                return Verdict.LOCK
            self.unlocked_drops += 1
            return Verdict.DROP
        if src == self.system_id:
            self._last_autopilot_s = now_s
            return Verdict.TAKE
        if src in self.policy.gcs_system_ids and msg.get_type() in GCS_REQUESTS:
            return Verdict.TAKE
        self.foreign_messages += 1
        if self.foreign_messages in (1, 10, 100, 1000) or self.foreign_messages % 10000 == 0:
            log.warning("peer policy: %d message(s) from other systems dropped (last: %s from system %d)",
                        self.foreign_messages, msg.get_type(), src)
        return Verdict.DROP

    def due_for_release(self, now_s: float) -> bool:
        """Whether the transport should release its peer now: the locked autopilot silent for ``relock_after_s``,
        or no autopilot locked for that long (a listening TCP link then drops its client). Releasing unlocks."""
        wait = self.policy.relock_after_s
        if self.locked:
            if self._last_autopilot_s is not None and now_s - self._last_autopilot_s > wait:
                self.locked, self._unlocked_since_s = False, now_s
                log.warning("peer policy: autopilot system %s silent for %.1f s; waiting for its HEARTBEAT",
                            self.system_id, wait)
                return True
            return False
        if self._unlocked_since_s is None:
            self._unlocked_since_s = now_s
        elif now_s - self._unlocked_since_s > wait:
            self._unlocked_since_s = now_s
            return True
        return False

    def counters(self) -> dict[str, int]:
        return {"foreign_messages": self.foreign_messages, "unlocked_drops": self.unlocked_drops,
                "peer_locks": self.locks}
