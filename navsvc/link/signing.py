"""MAVLink 2 message signing: the secret key from a key file, and pymavlink's built-in signing switched on.

We never compute the HMAC ourselves: pymavlink's generated ``MAVLink`` codec signs every packed message when
``codec.signing.sign_outgoing`` is set and checks every incoming signature when ``codec.signing.secret_key`` is set
(``MAVLink_message.sign_packet`` / ``MAVLink.check_signature``: SHA-256 over key + packet, first 48 bits, a 48-bit
timestamp in 10 us units since 2015-01-01 that must increase per (link id, system, component) stream).
Source: MAVLink developer guide, "Message Signing" (mavlink/mavlink-devguide ``en/guide/message_signing.md``).

Key file formats (whitespace around text is ignored):

- 32 raw bytes (binary file);
- 64 hex digits;
- base64 text decoding to 32 bytes;
- anything else is a passphrase, hashed with SHA-256 to the 32-byte key, as MAVProxy's ``signing setup
  PASSPHRASE`` does (``MAVProxy/modules/mavproxy_signing.py``: ``passphrase_to_key`` = sha256(passphrase)) — so the
  same passphrase typed into MAVProxy and written into our key file gives the same key.

An explicit prefix removes any doubt: ``hex:…``, ``base64:…`` or ``passphrase:…``.

The key file is a secret: :func:`load_signing_key` refuses one that other users can read, or that anybody but its
owner can change (any of the mode bits ``0o027``), with the fix in the message (``chmod 600 FILE``). ``0600``,
``0400`` and ``0640`` (readable by a service group) are accepted. Not checked on Windows.
"""

from __future__ import annotations

import base64
import binascii
import hashlib
import os
import stat
import string
import time
from pathlib import Path

from ..errors import LinkError

KEY_LEN = 32
SIGNING_EPOCH_UNIX_S = 1_420_070_400  # 2015-01-01T00:00:00Z, the epoch of MAVLink 2 signing timestamps

# Unsigned messages accepted even when signing is required: RADIO_STATUS (109) and RADIO (166) are injected by SiK
# telemetry radios, which cannot sign. ArduPilot accepts exactly these (libraries/GCS_MAVLink/GCS_Signing.cpp,
# ``accept_list`` in ``accept_unsigned_callback``), as the MAVLink guide suggests ("Message Signing": always accept
# RADIO_STATUS from 3DR radios).
DEFAULT_UNSIGNED_ALLOWED = frozenset({109, 166})
#: permission bits a key file must not have: group write, and any access by others
KEY_FILE_FORBIDDEN_MODE = stat.S_IWGRP | stat.S_IRWXO


def passphrase_to_key(passphrase: str) -> bytes:
    """MAVProxy's passphrase -> 32-byte key (SHA-256 of the passphrase's bytes)."""
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def parse_signing_key(data: bytes, where: str = "signing key") -> bytes:
    """The 32-byte secret from a key file's contents (formats in the module docstring)."""
    try:
        text = data.decode("ascii").strip()
    except UnicodeDecodeError:
        text = None
    if text is None or (len(data) == KEY_LEN and not all(chr(b) in string.printable for b in data)):
        if len(data) == KEY_LEN:
            return bytes(data)
        raise LinkError(f"{where}: a binary key must be exactly {KEY_LEN} bytes, got {len(data)}")
    if not text:
        raise LinkError(f"{where}: the key file is empty")
    scheme, sep, rest = text.partition(":")
    if sep and scheme in ("hex", "base64", "passphrase"):
        rest = rest.strip()
        if scheme == "passphrase":
            if not rest:
                raise LinkError(f"{where}: empty passphrase")
            return passphrase_to_key(rest)
        key = _decode_hex(rest) if scheme == "hex" else _decode_b64(rest)
        if key is None or len(key) != KEY_LEN:
            raise LinkError(f"{where}: {scheme} text must decode to {KEY_LEN} bytes")
        return key
    for decode in (_decode_hex, _decode_b64):
        key = decode(text)
        if key is not None and len(key) == KEY_LEN:
            return key
    return passphrase_to_key(text)


def check_key_file_mode(path: str | Path) -> None:
    """:class:`LinkError` when the key file at ``path`` is readable by other users or writable by anybody but its
    owner (see the module docstring); the message names the file, its mode and the fix."""
    if os.name == "nt":
        return
    try:
        mode = stat.S_IMODE(os.stat(path).st_mode)
    except OSError as exc:
        raise LinkError(f"{path}: cannot read the signing key file: {exc}") from exc
    if mode & KEY_FILE_FORBIDDEN_MODE:
        raise LinkError(f"{path}: signing key file permissions {mode:04o} are too open (other users can read or "
                        f"change the secret); run: chmod 600 {path}")


def load_signing_key(path: str | Path) -> bytes:
    """Read a key file; :class:`LinkError` naming the file if it is missing, malformed or too open."""
    path = Path(path)
    check_key_file_mode(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise LinkError(f"{path}: cannot read the signing key file: {exc}") from exc
    return parse_signing_key(data, where=str(path))


def signing_timestamp_now() -> int:
    """The current MAVLink 2 signing timestamp: 10 us units since 2015-01-01 (what pymavlink's
    ``mavutil.setup_signing`` starts from)."""
    return max(0, int((time.time() - SIGNING_EPOCH_UNIX_S) * 100_000))


def _decode_hex(text: str) -> bytes | None:
    if len(text) != 2 * KEY_LEN or any(c not in string.hexdigits for c in text):
        return None
    return bytes.fromhex(text)


def _decode_b64(text: str) -> bytes | None:
    try:
        return base64.b64decode(text, validate=True)
    except (binascii.Error, ValueError):
        return None
