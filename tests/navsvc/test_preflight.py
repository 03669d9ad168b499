"""``navsvc check`` fails, with the reason, for everything a start would refuse (missing map, a start position off
the map, an unknown localizer, weights that do not load, a malformed link address, the autopilot's component id);
and the systemd notifications (READY / WATCHDOG / STOPPING) arrive as datagrams on $NOTIFY_SOCKET."""

from __future__ import annotations

import socket
import threading
from pathlib import Path

import pytest

from navsvc.cli import main
from navsvc.config import config_from_dict
from navsvc.errors import ConfigError
from navsvc.preflight import preflight
from navsvc.sdnotify import Notifier, Watchdog, watchdog_period_s

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
UNIT = EXAMPLES / "navsvc.service"


def _config(tmp_path, textured_map, **sections) -> Path:
    frames = tmp_path / "frames"
    frames.mkdir(exist_ok=True)
    data = {"map": {"path": str(textured_map)}, "camera": {"source": f"folder:{frames}"}}
    for name, values in sections.items():
        data.setdefault(name, {}).update(values)
    lines = []
    for name, values in data.items():
        lines.append(f"[{name}]")
        for k, v in values.items():
            lines.append(f"{k} = {v!r}".replace("'", '"') if isinstance(v, str) else f"{k} = {v!r}")
    path = tmp_path / "navsvc.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def _check(capsys, path: Path, *extra: str) -> tuple[int, str, str]:
    rc = main(["check", str(path), *extra])
    out = capsys.readouterr()
    return rc, out.out, out.err.strip()


def test_a_good_config_passes(tmp_path, textured_map, capsys):
    from maps import Mosaic

    with Mosaic(textured_map) as m:
        lat, lon = m.center_latlon_deg
    rc, out, err = _check(capsys, _config(tmp_path, textured_map), "--init-lat", str(lat), "--init-lon", str(lon))
    assert rc == 0 and err == "", err
    assert "ready to start" in out and "start position" in out and "localizer: ncc created" in out


@pytest.mark.parametrize("case, extra, match", [
    ("missing map", {"map": {"path": "/nonexistent/map.tif"}}, r"\[map\] path = '/nonexistent/map.tif': no such file"),
    ("unknown localizer", {"localizer": {"name": "nccc"}}, r"\[localizer\] name = 'nccc': no such localizer; "
                                                            r"available: .*ncc"),
    ("bad localizer options", {"localizer": {"name": "ncc", "options": {"no_such_option": 1}}},
     r"\[localizer\] 'ncc' with options .* cannot be created"),
    ("missing weights", {"localizer": {"name": "osfpi", "options": {"weights": "/nonexistent/w.pt"}}},
     r"\[localizer\] 'osfpi' .* cannot be created"),
    ("bad link", {"link": {"address": "udpin:127.0.0.1:99999"}}, r"\[link\] address = .*port must be 0..65535"),
    ("autopilot's component id", {"link": {"component_id": 1}}, r"component_id must be in \[2, 255\] \(1 is "
                                                                 r"MAV_COMP_ID_AUTOPILOT1"),
    ("missing camera folder", {"camera": {"source": "folder:/nonexistent/frames"}}, r"\[camera\] source = .*no such"),
])
def test_check_fails_with_the_reason(tmp_path, textured_map, capsys, case, extra, match):
    import re

    path = _config(tmp_path, textured_map)
    text = path.read_text()
    sets = []
    for section, values in extra.items():
        for k, v in values.items():
            sets += ["--set", f"{section}.{k}={_toml(v)}"]
    rc, out, err = _check(capsys, path, *sets)
    assert rc == 2 and "ready to start" not in out, case
    assert err.startswith("navsvc: error: ") and "\n" not in err and re.search(match, err), err
    assert path.read_text() == text


def _toml(v) -> str:
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml(x)}" for k, x in v.items()) + "}"
    return f'"{v}"' if isinstance(v, str) else repr(v)


def test_check_fails_for_a_start_position_off_the_map(tmp_path, textured_map, capsys):
    rc, _, err = _check(capsys, _config(tmp_path, textured_map), "--init-lat", "41.5", "--init-lon", "-83.0")
    assert rc == 2 and "init_lat_deg/init_lon_deg: start position lat=41.5000000 lon=-83.0000000 is" in err
    assert "outside the map's valid extent" in err


def test_preflight_needs_the_map_and_camera_keys():
    with pytest.raises(ConfigError, match=r"\[map\] path is required"):
        preflight(config_from_dict({"camera": {"source": "folder:x"}}))


def test_the_systemd_unit_validates_with_check_and_has_a_watchdog():
    text = UNIT.read_text()
    assert "Type=notify" in text and "WatchdogSec=" in text and "NotifyAccess=main" in text
    assert "ExecStartPre=/opt/navsvc/.venv/bin/navsvc check /etc/navsvc/navsvc.toml" in text


# -- sd_notify -----------------------------------------------------------------------------------------------------
@pytest.fixture
def notify_socket(tmp_path):
    path = str(tmp_path / "notify")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(path)
    sock.settimeout(5.0)
    yield path, sock
    sock.close()


def test_notifier_sends_one_datagram(notify_socket):
    path, sock = notify_socket
    n = Notifier.from_env({"NOTIFY_SOCKET": path})
    assert n.notify("READY=1", "STATUS=running")
    assert sock.recv(4096) == b"READY=1\nSTATUS=running"
    assert not Notifier.from_env({}).notify("READY=1")  # not under systemd: nothing, no error


def test_watchdog_pings_while_healthy_and_withholds_when_not(notify_socket):
    path, sock = notify_socket
    healthy = threading.Event()
    healthy.set()
    dog = Watchdog(Notifier(path), 0.1, healthy.is_set, status=lambda: "track TRACKING").start()
    try:
        assert sock.recv(4096) == b"WATCHDOG=1\nSTATUS=track TRACKING"
        healthy.clear()
        missed = dog.missed
        assert wait_for_count(lambda: dog.missed, missed + 2)
        sock.settimeout(0.05)
        while True:  # drain what was sent before the clear
            try:
                sock.recv(4096)
            except socket.timeout:
                break
        pings = dog.pings
        assert wait_for_count(lambda: dog.missed, dog.missed + 2) and dog.pings == pings  # withheld
    finally:
        dog.stop()


def wait_for_count(value, target: int, timeout_s: float = 5.0) -> bool:
    from navsvc.link import wait_for

    return wait_for(lambda: value() >= target, timeout_s)


def test_watchdog_period_from_the_environment():
    import os

    assert watchdog_period_s({"WATCHDOG_USEC": "20000000"}) == 20.0
    assert watchdog_period_s({"WATCHDOG_USEC": "20000000", "WATCHDOG_PID": str(os.getpid())}) == 20.0
    assert watchdog_period_s({"WATCHDOG_USEC": "20000000", "WATCHDOG_PID": "1"}) is None
    assert watchdog_period_s({}) is None


@pytest.mark.timeout(60)
def test_run_service_notifies_ready_and_stopping(tmp_path, textured_map, notify_socket, monkeypatch):
    from navsvc.config import load_config
    from navsvc.service import run_service

    path, sock = notify_socket
    monkeypatch.setenv("NOTIFY_SOCKET", path)
    monkeypatch.setenv("WATCHDOG_USEC", "200000")
    monkeypatch.delenv("WATCHDOG_PID", raising=False)
    cfg = load_config(_config(tmp_path, textured_map), overrides=["link.address='udpin:127.0.0.1:0'"])
    got: list[bytes] = []
    stats = {}

    def run() -> None:  # the empty camera folder ends the run at once
        stats["s"] = run_service(cfg)

    worker = threading.Thread(target=run, daemon=True)
    worker.start()
    worker.join(30)
    sock.settimeout(0.5)
    try:
        while True:
            got.append(sock.recv(4096))
    except socket.timeout:
        pass
    assert not worker.is_alive() and stats["s"].frames == 0
    assert got[0].startswith(b"READY=1\nSTATUS=running") and got[-1] == b"STOPPING=1"
