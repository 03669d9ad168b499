"""A MAVLink endpoint: pymavlink's generated codec over one of our transports, with listeners and a heartbeat.

Received messages are parsed by the codec on a receive thread and handed to every listener (a callable taking the
pymavlink message), python-can ``Notifier`` style. A listener that raises is logged; the link carries on.

Besides delivering messages the connection:

- announces itself with HEARTBEAT (MAV_TYPE_ONBOARD_CONTROLLER / MAV_AUTOPILOT_INVALID / MAV_STATE_ACTIVE, the
  "onboard computer" identity of the MAVLink microservices guide) at ``heartbeat_hz``;
- learns the autopilot from its HEARTBEAT (system id, ``autopilot_flavour`` 'ardupilot' | 'px4'), and adopts its
  system id when ``system_id`` is 0 — a companion computer shares its autopilot's system id, which PX4 requires
  for HIL_GPS (see :mod:`navsvc.outputs.hil_gps`);
- answers TIMESYNC requests and sends its own, feeding :attr:`clock` (:class:`~navsvc.link.timesync.ClockSync`);
- tracks link liveness (:attr:`link_alive`: a message heard within ``link_timeout_s``); the transports reconnect
  by themselves (TCP, and serial after an unplug) or never disconnect (UDP);
- optionally signs everything it sends and refuses unsigned messages (MAVLink 2 signing, pymavlink's own
  implementation; :mod:`navsvc.link.signing`);
- drops and counts what it cannot use, never delivering it: undecodable bytes and bad CRCs (``bad_packets``),
  message ids outside the dialect (``unknown_messages``: pymavlink returns those before any signature check, so
  they are never "heard"), and on a datagram link (UDP) a packet cut short at the end of its datagram
  (``truncated_packets``): when the next datagram starts with a packet that parses on its own, the cut-short bytes
  are dropped instead of swallowing it. Otherwise UDP is parsed as a byte stream, so a transparent serial-to-UDP
  bridge that splits packets across datagrams still works.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Callable, Iterable

from pymavlink.dialects.v20 import common as mavlink2

from .peers import NOT_AUTOPILOT_TYPES, PeerGate, PeerPolicy, Verdict
from .signing import DEFAULT_UNSIGNED_ALLOWED, KEY_LEN, signing_timestamp_now
from .timesync import ClockSync, timesync_answer
from .transport import Transport, open_transport
from ..errors import LinkError

log = logging.getLogger(__name__)

Listener = Callable[[object], None]

mav = mavlink2  # the dialect module: message classes and enums (e.g. mav.MAV_TYPE_ONBOARD_CONTROLLER)

# HEARTBEAT.autopilot -> our name for the flight stack (MAV_AUTOPILOT enum, common.xml)
AUTOPILOT_FLAVOURS = {mav.MAV_AUTOPILOT_ARDUPILOTMEGA: "ardupilot", mav.MAV_AUTOPILOT_PX4: "px4"}


class MavlinkConnection:
    """Send and receive MAVLink 2 messages over ``transport``.

    ``system_id`` 0 means: use 1 until an autopilot's HEARTBEAT is heard, then adopt its system id. ``heartbeat_hz``
    > 0 starts a thread announcing ``heartbeat_type``/``heartbeat_autopilot`` and sending a TIMESYNC request every
    ``1 / timesync_hz`` s (0 disables the requests; requests from the autopilot are answered regardless while
    ``answer_timesync``).

    Signing: ``signing_key`` (32 bytes, see :func:`navsvc.link.signing.load_signing_key`) signs every message we send
    with link id ``signing_link_id`` and verifies signed messages we receive; with ``require_signing`` unsigned or
    badly signed messages are refused (not delivered; counted in :attr:`signature_rejects`) except the radio's
    RADIO_STATUS, as ArduPilot does. Without ``require_signing`` unsigned messages are accepted.

    ``peer_policy`` (:class:`~navsvc.link.peers.PeerPolicy`, what the daemon uses): lock onto the autopilot, send
    only to it and drop what anybody else sends (:mod:`navsvc.link.peers`); without it every peer is heard.
    """

    def __init__(self, transport: Transport, system_id: int = 0, component_id: int = 191,
                 heartbeat_hz: float = 1.0, heartbeat_type: int = mav.MAV_TYPE_ONBOARD_CONTROLLER,
                 heartbeat_autopilot: int = mav.MAV_AUTOPILOT_INVALID, *, signing_key: bytes | None = None,
                 require_signing: bool = False, signing_link_id: int = 0,
                 unsigned_allowed: Iterable[int] = DEFAULT_UNSIGNED_ALLOWED, link_timeout_s: float = 3.0,
                 timesync_hz: float = 1.0, answer_timesync: bool = True, peer_policy: PeerPolicy | None = None):
        if not 0 <= system_id <= 255 or not 0 <= component_id <= 255:
            raise LinkError(f"system_id and component_id must be 0..255, got {system_id} and {component_id}")
        self.transport = transport
        self._adopt_sysid = system_id == 0
        self.codec = mavlink2.MAVLink(None, srcSystem=system_id or 1, srcComponent=component_id)
        self.codec.robust_parsing = True
        self._send_lock = threading.Lock()
        self._listeners: list[Listener] = []
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._heartbeat_hz = heartbeat_hz
        self._hb_type, self._hb_autopilot = heartbeat_type, heartbeat_autopilot
        #: HEARTBEAT.system_status (MAV_STATE) we announce; the daemon sets it from the track state
        self.system_status = mav.MAV_STATE_ACTIVE
        self._periodic: list[Callable[[], None]] = []
        self.gate = PeerGate(peer_policy) if peer_policy is not None else None
        if self.gate is not None:
            transport.restrict()
        self._timesync_period_s = 1.0 / timesync_hz if timesync_hz > 0 else None
        self._answer_timesync = answer_timesync
        self._link_timeout_s = link_timeout_s
        self._last_heard: float | None = None  # time.monotonic() of the last accepted message
        self._was_alive = False
        self.clock = ClockSync()
        self.autopilot_sysid: int | None = None
        self.autopilot_compid: int | None = None
        self.autopilot_kind: int | None = None  # MAV_AUTOPILOT_* of the first autopilot heard
        self.received = 0
        self.bad_packets = 0
        self.unknown_messages = 0
        self.truncated_packets = 0
        self.rx_errors = 0
        self.link_losses = 0
        self.timesync_answered = 0
        self.require_signing = bool(require_signing)
        if signing_key is not None:
            self._setup_signing(bytes(signing_key), signing_link_id, frozenset(unsigned_allowed))
        elif require_signing:
            raise LinkError("require_signing needs a signing key")

    @classmethod
    def open(cls, address: str, **kwargs) -> "MavlinkConnection":
        transport = open_transport(address)
        try:
            return cls(transport, **kwargs)
        except Exception:
            transport.close()
            raise

    # -- signing ---------------------------------------------------------------------------------------------------
    def _setup_signing(self, key: bytes, link_id: int, unsigned_allowed: frozenset[int]) -> None:
        if len(key) != KEY_LEN:
            raise LinkError(f"a MAVLink signing key is {KEY_LEN} bytes, got {len(key)}")
        if not 0 <= link_id <= 255:
            raise LinkError(f"signing link id must be 0..255, got {link_id}")
        s = self.codec.signing
        s.secret_key = key
        s.link_id = link_id
        s.timestamp = signing_timestamp_now()
        s.sign_outgoing = True
        require = self.require_signing

        # pymavlink calls this for every unsigned or badly signed packet once a secret key is set; False makes the
        # codec raise "Invalid signature", which robust parsing turns into a BAD_DATA we drop, and counts the
        # rejection in signing.reject_count.
        def allow_unsigned(_codec, msg_id: int) -> bool:
            return (not require) or msg_id in unsigned_allowed

        s.allow_unsigned_callback = allow_unsigned

    @property
    def signing(self) -> bool:
        return self.codec.signing.sign_outgoing

    @property
    def signature_rejects(self) -> int:
        """Messages refused for a missing or bad signature (only with ``require_signing``)."""
        return int(self.codec.signing.reject_count)

    def counters(self) -> dict[str, int]:
        """What the link accepted and what it dropped, by reason, since it was opened."""
        out = {"received": self.received, "bad_packets": self.bad_packets,
               "unknown_messages": self.unknown_messages, "truncated_packets": self.truncated_packets,
               "signature_rejects": self.signature_rejects, "rx_errors": self.rx_errors,
               "link_losses": self.link_losses,
               "foreign_datagrams": int(getattr(self.transport, "foreign_datagrams", 0))}
        if self.gate is not None:
            out.update(self.gate.counters())
        return out

    # -- lifecycle -------------------------------------------------------------------------------------------------
    def start(self) -> "MavlinkConnection":
        rx = threading.Thread(target=self._rx_loop, name="mavlink-rx", daemon=True)
        rx.start()
        self._threads.append(rx)
        if self._heartbeat_hz > 0:
            hb = threading.Thread(target=self._hb_loop, name="mavlink-heartbeat", daemon=True)
            hb.start()
            self._threads.append(hb)
        return self

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=2.0)
        self.transport.close()

    def __enter__(self) -> "MavlinkConnection":
        return self.start()

    def __exit__(self, *exc_info) -> None:
        self.close()

    def add_listener(self, listener: Listener) -> None:
        self._listeners.append(listener)

    def add_periodic(self, task: Callable[[], None]) -> None:
        """Run ``task`` on the heartbeat thread just before each HEARTBEAT (e.g. to update :attr:`system_status`
        or flush held-back STATUSTEXT); nothing runs when ``heartbeat_hz`` is 0."""
        self._periodic.append(task)

    def remove_listener(self, listener: Listener) -> None:
        if listener in self._listeners:
            self._listeners.remove(listener)

    # -- identity --------------------------------------------------------------------------------------------------
    @property
    def system_id(self) -> int:
        """Our system id as now sent (the autopilot's once adopted)."""
        return int(self.codec.srcSystem)

    @property
    def component_id(self) -> int:
        return int(self.codec.srcComponent)

    @property
    def autopilot_flavour(self) -> str | None:
        """'ardupilot' or 'px4' from the autopilot's HEARTBEAT.autopilot; None until heard or if another stack."""
        return AUTOPILOT_FLAVOURS.get(self.autopilot_kind) if self.autopilot_kind is not None else None

    # -- liveness --------------------------------------------------------------------------------------------------
    @property
    def last_heard_age_s(self) -> float | None:
        """Seconds since the last accepted message; None if nothing was ever heard."""
        return None if self._last_heard is None else time.monotonic() - self._last_heard

    @property
    def link_alive(self) -> bool:
        """A message was heard within ``link_timeout_s``."""
        age = self.last_heard_age_s
        return age is not None and age <= self._link_timeout_s

    def _check_liveness(self) -> None:
        alive = self.link_alive
        if alive != self._was_alive:
            if alive:
                log.info("%s: link up", self.transport.address)
            else:
                self.link_losses += 1
                log.warning("%s: link lost (nothing heard for %.1f s)", self.transport.address, self._link_timeout_s)
            self._was_alive = alive

    # -- sending ---------------------------------------------------------------------------------------------------
    def send(self, message) -> bytes:
        """Pack a pymavlink message with our ids and sequence number (signed if signing) and send it; returns the
        bytes sent."""
        with self._send_lock:
            data = message.pack(self.codec)
            self.codec.seq = (self.codec.seq + 1) % 256
            if self.gate is None or self.gate.locked or not self.transport.listening:
                self.transport.send(data)  # listening under the peer policy: nothing before the autopilot
        return data

    def send_fields(self, fields) -> list[bytes]:
        """Encode and send output fields from :mod:`navsvc.outputs` (one dataclass with ``msg_name`` and
        ``as_kwargs()``, or a sequence of them, e.g. STATUSTEXT chunks)."""
        items = fields if isinstance(fields, (list, tuple)) else [fields]
        sent = []
        for f in items:
            encode = getattr(self.codec, f"{f.msg_name}_encode")
            sent.append(self.send(encode(**f.as_kwargs())))
        return sent

    def heartbeat_message(self):
        """Our HEARTBEAT as now announced (also the answer to a REQUEST_MESSAGE for it)."""
        return mavlink2.MAVLink_heartbeat_message(self._hb_type, self._hb_autopilot, 0, 0, int(self.system_status), 3)

    def send_heartbeat(self) -> None:
        self.send(self.heartbeat_message())

    def send_timesync_request(self) -> None:
        self.send(self.codec.timesync_encode(0, self.clock.request_ts1_ns()))

    def _hb_loop(self) -> None:
        period = 1.0 / self._heartbeat_hz
        next_sync = time.monotonic()
        while not self._stop.is_set():
            for task in list(self._periodic):
                try:
                    task()
                except Exception:  # noqa: BLE001 - a periodic task failure must not end the thread
                    log.exception("periodic task failed")
            try:
                self.send_heartbeat()
                if self._timesync_period_s is not None and time.monotonic() >= next_sync:
                    next_sync = time.monotonic() + self._timesync_period_s
                    self.send_timesync_request()
            except Exception:  # noqa: BLE001 - a heartbeat failure must not end the thread
                log.exception("heartbeat send failed")
            self._check_liveness()
            self._stop.wait(period)

    # -- receiving -------------------------------------------------------------------------------------------------
    def _rx_loop(self) -> None:
        while not self._stop.is_set():
            try:
                self._receive_once()
            except Exception:  # noqa: BLE001 - the receive thread must outlive any one failure
                self.rx_errors += 1
                log.exception("%s: receive failed", self.transport.address)
                self._stop.wait(0.05)

    def _receive_once(self) -> None:
        data = self.transport.recv(0.1)
        if self.gate is not None and self.gate.due_for_release(time.monotonic()):
            self.transport.unlock_peer()
        if not data:
            if self._heartbeat_hz <= 0:
                self._check_liveness()
            return
        try:
            messages = self._parse(data)
        except Exception as exc:  # noqa: BLE001 - one bad packet never kills the link
            self.bad_packets += 1
            log.warning("%s: unparseable MAVLink data (%d bytes): %s", self.transport.address, len(data), exc)
            messages = []
        for msg in messages:
            kind = msg.get_type()
            if kind == "BAD_DATA":
                if "signature" in str(getattr(msg, "reason", "")).lower():
                    log.debug("%s: refused a message without a valid signature", self.transport.address)
                else:
                    self.bad_packets += 1
                continue
            if isinstance(msg, mavlink2.MAVLink_unknown):
                self.unknown_messages += 1
                log.debug("%s: dropped %s (not in the dialect)", self.transport.address, kind)
                continue
            if self.gate is not None:
                verdict = self.gate.admit(msg, time.monotonic())
                if verdict is Verdict.DROP:
                    continue
                if verdict is Verdict.LOCK:
                    self.transport.lock_peer(self.transport.last_source)
            self._on_message(msg)

    def _parse(self, data: bytes) -> list:
        """Messages in ``data``. On a datagram link with a packet left unfinished by the previous datagram, a
        datagram that starts with a packet of its own is tried alone first: when its first packet is good, the
        unfinished bytes were a packet cut short (counted in ``truncated_packets``) and are dropped; otherwise the
        datagram continues the byte stream (a bridge that split a packet)."""
        codec = self.codec
        if self.gate is not None and not self.gate.locked and self.transport.datagram:
            # anybody may be sending before the lock: each datagram stands alone, none can swallow the next
            codec.buf, codec.buf_index, codec.expected_length = bytearray(), 0, mavlink2.HEADER_LEN_V1 + 2
        if self.transport.datagram and codec.buf_len() > 0 and data[:1] in (b"\xfd", b"\xfe"):
            pending = (codec.buf, codec.buf_index, codec.expected_length)
            codec.buf, codec.buf_index, codec.expected_length = bytearray(), 0, mavlink2.HEADER_LEN_V1 + 2
            first = codec.parse_char(data)
            if first is not None and first.get_type() != "BAD_DATA":
                self.truncated_packets += 1
                log.debug("%s: %d bytes of a packet cut short dropped", self.transport.address,
                          len(pending[0]) - pending[1])
                return [first] + (codec.parse_buffer(b"") or [])
            codec.buf, codec.buf_index, codec.expected_length = pending
        return codec.parse_buffer(data) or []

    def _on_message(self, msg) -> None:
        self.received += 1
        self._last_heard = time.monotonic()
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            self._note_heartbeat(msg)
        self.clock.on_message(msg)
        if kind == "TIMESYNC" and self._answer_timesync:
            self._answer(msg)
        for listener in list(self._listeners):
            try:
                listener(msg)
            except Exception:  # noqa: BLE001
                log.exception("listener failed on %s", kind)

    def _answer(self, msg) -> None:
        if msg.get_srcSystem() == self.system_id and msg.get_srcComponent() == self.component_id:
            return  # our own request echoed back by a router
        answer = timesync_answer(msg)
        if answer is None:
            return
        try:
            self.send(self.codec.timesync_encode(*answer))
            self.timesync_answered += 1
        except Exception:  # noqa: BLE001
            log.exception("TIMESYNC answer failed")

    def _note_heartbeat(self, msg) -> None:
        if msg.autopilot == mavlink2.MAV_AUTOPILOT_INVALID or msg.type in NOT_AUTOPILOT_TYPES:
            return
        if self.autopilot_sysid is None:
            self.autopilot_sysid = msg.get_srcSystem()
            self.autopilot_compid = msg.get_srcComponent()
            self.autopilot_kind = msg.autopilot
            log.info("autopilot heard: system %d component %d, %s (MAV_AUTOPILOT %d)", self.autopilot_sysid,
                     self.autopilot_compid, self.autopilot_flavour or "unknown flight stack", msg.autopilot)
            if self._adopt_sysid:
                self.codec.srcSystem = self.autopilot_sysid


def wait_for(predicate: Callable[[], bool], timeout_s: float, poll_s: float = 0.01) -> bool:
    """Poll ``predicate`` until true or ``timeout_s`` passes."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(poll_s)
    return predicate()
