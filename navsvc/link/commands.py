"""The command and ping services of a MAVLink component (https://mavlink.io/en/services/command.html,
https://mavlink.io/en/services/ping.html).

Every COMMAND_LONG / COMMAND_INT addressed to us (our system id and component id; a broadcast, id 0, only when we
support the command, so that a broadcast is not answered "unsupported" by every component) gets exactly one
COMMAND_ACK, addressed back to its sender:

- ``MAV_CMD_REQUEST_MESSAGE`` (512): ``MAV_RESULT_ACCEPTED`` and the message, for the messages we can produce on
  request (:meth:`CommandServer.add_message`: HEARTBEAT and AUTOPILOT_VERSION); ``MAV_RESULT_DENIED`` for any other
  id (the command is supported, that parameter is not; the position outputs are streams, never replayed on request:
  an old GPS_INPUT sent again would be a stale measurement to the autopilot's EKF);
- ``MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES`` (520): ACCEPTED and AUTOPILOT_VERSION;
- commands added with :meth:`CommandServer.add_command`;
- anything else (e.g. 246 PREFLIGHT_REBOOT_SHUTDOWN: a MAVLink command never reboots the companion computer):
  ``MAV_RESULT_UNSUPPORTED``.

PING: a request (``target_system`` 0) is answered with a PING carrying its ``time_usec`` and ``seq``, addressed to
the requester; a PING addressed to us is someone's answer and is left alone.
"""

from __future__ import annotations

import logging
from typing import Callable

from pymavlink.dialects.v20 import common as mavlink2

log = logging.getLogger(__name__)

MAV_CMD_REQUEST_MESSAGE = mavlink2.MAV_CMD_REQUEST_MESSAGE
MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES = mavlink2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES
ACCEPTED, DENIED, FAILED = mavlink2.MAV_RESULT_ACCEPTED, mavlink2.MAV_RESULT_DENIED, mavlink2.MAV_RESULT_FAILED
UNSUPPORTED = mavlink2.MAV_RESULT_UNSUPPORTED
#: what AUTOPILOT_VERSION says we can do: MAVLink 2, COMMAND_INT, float parameters
CAPABILITIES = (mavlink2.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mavlink2.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT)

#: a command handler: the COMMAND_LONG / COMMAND_INT message -> MAV_RESULT; it may send messages after the ACK
#: by returning them as the second element: (result, [messages])
CommandHandler = Callable[[object], "tuple[int, list] | int"]


def sw_version(text: str) -> int:
    """``"1.2.3"`` -> AUTOPILOT_VERSION's ``flight_sw_version``: major, minor, patch, type (255: official) bytes."""
    parts = [int(p) if p.isdigit() else 0 for p in text.split("+")[0].split(".")[:3]]
    parts += [0] * (3 - len(parts))
    return (min(parts[0], 255) << 24) | (min(parts[1], 255) << 16) | (min(parts[2], 255) << 8) | 255


class CommandServer:
    """COMMAND_LONG / COMMAND_INT -> COMMAND_ACK, and PING, for ``connection`` (:meth:`on_message` is its
    listener). ``version``: our software version for AUTOPILOT_VERSION. Counters: ``commands`` answered by result."""

    def __init__(self, connection, version: str = "0.0.0", uid: int = 0):
        self.connection = connection
        self.version = version
        self.uid = int(uid) & 0xFFFFFFFFFFFFFFFF
        self._commands: dict[int, CommandHandler] = {
            MAV_CMD_REQUEST_MESSAGE: self._request_message,
            MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: lambda _m: (ACCEPTED, [self.autopilot_version()]),
        }
        self._messages: dict[int, Callable[[], object]] = {
            mavlink2.MAVLINK_MSG_ID_HEARTBEAT: connection.heartbeat_message,
            mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self.autopilot_version,
        }
        self.commands: dict[int, int] = {}  # MAV_RESULT -> count
        self.pings = 0

    def add_command(self, command: int, handler: CommandHandler) -> None:
        self._commands[int(command)] = handler

    def add_message(self, msg_id: int, produce: Callable[[], object]) -> None:
        """A message REQUEST_MESSAGE may ask for: ``produce()`` returns it (a pymavlink message)."""
        self._messages[int(msg_id)] = produce

    def autopilot_version(self):
        v = sw_version(self.version)
        zeros8 = [0] * 8
        return self.connection.codec.autopilot_version_encode(CAPABILITIES, v, v, 0, 0, zeros8, zeros8, zeros8, 0, 0,
                                                              self.uid)

    def _request_message(self, msg):
        msg_id = int(msg.param1)
        produce = self._messages.get(msg_id)
        if produce is None or msg.param1 != msg_id:
            log.info("REQUEST_MESSAGE for message %r: not one we produce on request", msg.param1)
            return DENIED
        return ACCEPTED, [produce()]

    def on_message(self, msg) -> None:
        kind = msg.get_type()
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            self._on_command(msg)
        elif kind == "PING":
            self._on_ping(msg)

    def _on_command(self, msg) -> None:
        c = self.connection
        if msg.target_system not in (0, c.system_id) or msg.target_component not in (0, c.component_id):
            return
        handler = self._commands.get(int(msg.command))
        broadcast = msg.target_system == 0 or msg.target_component == 0
        if handler is None and broadcast:
            return  # a broadcast we do not support: the components that do will answer
        after: list = []
        if handler is None:
            result = UNSUPPORTED
        else:
            try:
                out = handler(msg)
                result, after = out if isinstance(out, tuple) else (out, [])
            except Exception:  # noqa: BLE001 - a failing handler is a FAILED command, never a dead link
                log.exception("command %d failed", msg.command)
                result, after = FAILED, []
        self.commands[result] = self.commands.get(result, 0) + 1
        (log.info if result == ACCEPTED else log.warning)(
            "%s %d from system %d component %d: MAV_RESULT %d", msg.get_type(), msg.command, msg.get_srcSystem(),
            msg.get_srcComponent(), result)
        c.send(c.codec.command_ack_encode(int(msg.command), int(result), 0, 0, msg.get_srcSystem(),
                                          msg.get_srcComponent()))
        for m in after:
            c.send(m)

    def _on_ping(self, msg) -> None:
        if msg.target_system != 0 or msg.target_component != 0:
            return  # an answer to somebody's ping, not a request
        c = self.connection
        self.pings += 1
        c.send(c.codec.ping_encode(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()))
