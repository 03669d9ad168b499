"""Security: model weights are never unpickled as code, the MAVLink signing key must be private, and the daemon
listens only where it is configured to (and a udpout link cannot be redirected by a stranger)."""

from __future__ import annotations

import builtins
import os
import pickle
import socket
import struct
import threading
import time

import pytest
import torch
from pymavlink.dialects.v20 import common as mavlink2

from navsvc.config import config_from_dict
from navsvc.errors import LinkError
from navsvc.link import MavlinkConnection, load_signing_key, wait_for

from .link_helpers import free_port

KEY = bytes(range(7, 39))
MARKER_NAME = "pwned"


class _Payload:
    """What an attacker ships inside a weights file: unpickling it calls ``open(marker, "w")``, i.e. runs code."""

    def __init__(self, marker: str):
        self.marker = marker

    def __reduce__(self):
        return (builtins.open, (self.marker, "w"))


def _write_malicious(path, marker, fmt: str) -> None:
    evil = _Payload(str(marker))
    if fmt == "export":  # looks like model.train.export_weights' payload
        torch.save({"arch": "osfpi_s", "model_kwargs": {}, "state_dict": {"w": torch.zeros(2)}, "note": evil}, path)
    elif fmt == "checkpoint":  # looks like a training checkpoint
        torch.save({"model": {"w": torch.zeros(2)}, "config": {"arch": "osfpi_s"}, "opt": evil}, path)
    else:  # a plain (legacy, non-zip) pickle
        with open(path, "wb") as fh:
            pickle.dump(evil, fh, protocol=2)


def _loaders():
    def osfpi(path):
        from navsvc.localizers.osfpi import load_weights

        return load_weights(path)

    def checkpoint(path):
        from model.checkpoint import read_state_dict

        return read_state_dict(path)

    return {"osfpi.load_weights": osfpi, "model.checkpoint.read_state_dict": checkpoint}


@pytest.mark.parametrize("fmt", ["export", "checkpoint", "raw-pickle"])
@pytest.mark.parametrize("loader", list(_loaders()))
def test_malicious_weights_are_refused_and_their_code_never_runs(tmp_path, loader, fmt):
    path, marker = tmp_path / "osfpi.pt", tmp_path / MARKER_NAME
    _write_malicious(path, marker, fmt)
    with pytest.raises(Exception) as info:  # noqa: PT011  (LocalizerError / CheckpointError / UnpicklingError)
        _loaders()[loader](path)
    assert not marker.exists(), f"{loader} ran the pickle's code"
    assert "weights" in str(info.value).lower()


def test_the_payload_is_live_when_loaded_without_weights_only(tmp_path):
    """The control: the same file does run code under a plain torch.load, so the test above can fail."""
    path, marker = tmp_path / "osfpi.pt", tmp_path / MARKER_NAME
    _write_malicious(path, marker, "export")
    torch.load(path, weights_only=False)
    assert marker.exists()


@pytest.mark.skipif(os.name == "nt", reason="POSIX permissions")
@pytest.mark.parametrize("mode, ok", [(0o600, True), (0o400, True), (0o640, True), (0o644, False), (0o604, False),
                                      (0o660, False), (0o666, False)])
def test_a_signing_key_others_can_read_or_change_is_refused(tmp_path, mode, ok):
    path = tmp_path / "mavlink.key"
    path.write_bytes(KEY)
    path.chmod(mode)
    if ok:
        assert load_signing_key(path) == KEY
        return
    with pytest.raises(LinkError) as info:
        load_signing_key(path)
    msg = str(info.value)
    assert str(path) in msg and f"{mode:04o}" in msg and "chmod 600" in msg


def test_require_signing_an_unsigned_unknown_message_is_dropped_and_not_heard():
    """pymavlink returns a message id outside the dialect before it checks the signature; the link drops it."""
    link = MavlinkConnection.open("udpin:127.0.0.1:0", heartbeat_hz=0, signing_key=KEY, require_signing=True)
    got: list = []
    link.add_listener(got.append)
    tx = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    packet = bytearray(tx.attitude_encode(1000, 0.1, 0.2, 0.3, 0.0, 0.0, 0.1).pack(tx))
    packet[7:10] = struct.pack("<I", 0xABCDE)[:3]
    with link, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as gcs:
        for _ in range(5):
            gcs.sendto(bytes(packet), ("127.0.0.1", link.transport.local_port))
        assert wait_for(lambda: link.unknown_messages == 5, 2.0)
        assert got == [] and not link.link_alive and link.last_heard_age_s is None


# -- network exposure ----------------------------------------------------------------------------------------------
@pytest.fixture
def socket_calls(monkeypatch):
    """Every bind / listen any socket makes: (call, address)."""
    calls: list[tuple[str, object]] = []
    bind, listen = socket.socket.bind, socket.socket.listen

    def spy_bind(self, address):
        calls.append(("bind", address))
        return bind(self, address)

    def spy_listen(self, *args):
        calls.append(("listen", self.getsockname()))
        return listen(self, *args)

    monkeypatch.setattr(socket.socket, "bind", spy_bind)
    monkeypatch.setattr(socket.socket, "listen", spy_listen)
    return calls


@pytest.mark.timeout(60)
@pytest.mark.parametrize("scheme", ["udpout", "udpin", "tcp", "tcpin"])
def test_navsvc_run_listens_only_where_configured(textured_map, tmp_path, socket_calls, scheme):
    from navsvc.service import run_service

    port = free_port(socket.SOCK_STREAM if scheme.startswith("tcp") else socket.SOCK_DGRAM)
    frames = tmp_path / "frames"
    frames.mkdir()  # no frames: the daemon starts, finds the camera empty and stops
    cfg = config_from_dict({"map": {"path": str(textured_map)}, "camera": {"source": f"folder:{frames}"},
                            "link": {"address": f"{scheme}:127.0.0.1:{port}"}})
    socket_calls.clear()
    errors: list = []

    def run() -> None:  # on a thread, so that run_service installs no SIGTERM handler in the test process
        try:
            run_service(cfg)
        except Exception as exc:  # noqa: BLE001
            errors.append(exc)

    worker = threading.Thread(target=run, daemon=True)
    worker.start()
    worker.join(30)
    assert not worker.is_alive() and not errors
    expected = {"udpout": [("bind", ("127.0.0.1", 0))],  # the reply port, on loopback only for a loopback peer
                "udpin": [("bind", ("127.0.0.1", port))],
                "tcp": [],
                "tcpin": [("bind", ("127.0.0.1", port)), ("listen", ("127.0.0.1", port))]}[scheme]
    assert socket_calls == expected


@pytest.mark.timeout(30)
def test_a_stranger_cannot_redirect_a_udpout_link():
    ap = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    ap.bind(("127.0.0.1", 0))
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    stranger.bind(("127.0.0.1", 0))
    ap.settimeout(2.0)
    stranger.settimeout(0.5)
    tx = mavlink2.MAVLink(None, srcSystem=66, srcComponent=1)
    try:
        with MavlinkConnection.open(f"udpout:127.0.0.1:{ap.getsockname()[1]}", heartbeat_hz=10.0,
                                    timesync_hz=0) as link:
            _, our_addr = ap.recvfrom(4096)  # our HEARTBEAT reached the autopilot
            assert our_addr[0] == "127.0.0.1"  # and came from a loopback-only port
            stranger.sendto(tx.heartbeat_encode(6, 8, 0, 0, 4).pack(tx), our_addr)
            assert wait_for(lambda: link.transport.foreign_datagrams == 1, 2.0)
            time.sleep(0.3)
            with pytest.raises(socket.timeout):
                stranger.recvfrom(4096)  # nothing of ours went to the stranger
            data, _ = ap.recvfrom(4096)  # we still talk to the autopilot
            assert data
    finally:
        ap.close()
        stranger.close()
