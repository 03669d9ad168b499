"""``navsvc replay --suite DIR --wrong-maps MAPS`` (sim.wrong_map_suite) on a tiny flight rendered from the embedded
Seneca ortho: every wrong map (another texture on its grid, the shifts, the mirror) replayed through the daemon, one
table and wrong_maps.json, no fix_type-3 fix; and ``--set`` reaching the suite and the wrong-map replays."""

from __future__ import annotations

import io
import json
import shutil
from contextlib import redirect_stdout

import pytest

from maps import Mosaic
from navsvc.cli import main
from tests.conftest import SENECA, texture, write_geotiff
from tests.sim.test_suite import HFOV_DEG, ORTHO, write_flight


@pytest.fixture(scope="module")
def flight_and_maps(tmp_path_factory):
    root = tmp_path_factory.mktemp("wrong_suite")
    with Mosaic(ORTHO) as mosaic:
        write_flight(root / "flights" / "video", 5, 1.0, 8.0, mosaic, {"hfov_deg": HFOV_DEG})
    shutil.copy(ORTHO, root / "flights" / "video" / "ortho_0p30m.tif")
    (root / "others").mkdir()
    write_geotiff(root / "others" / "elsewhere.tif", texture(500, 600, seed=5), 600_000.0, 5_200_000.0, 0.5, 32633)
    return root


@pytest.mark.timeout(300)
def test_every_wrong_map_is_replayed_and_none_sends_a_fix_type_3_fix(flight_and_maps, tmp_path):
    out = tmp_path / "report"
    buf = io.StringIO()
    with redirect_stdout(buf):
        rc = main(["replay", "--suite", str(flight_and_maps / "flights"), "--wrong-maps",
                   str(flight_and_maps / "others"), "--report", str(out), "--no-plots"])
    text = buf.getvalue()
    assert rc == 0
    data = json.loads((out / "wrong_maps.json").read_text())
    cases = {r["case"] for r in data["rows"]}
    assert cases == {"other:elsewhere", "shifted:+50E+0N", "shifted:+0E+100N", "shifted:-141E-141N", "mirrored"}
    assert data["with_fix_sent"] == 0 and all(r["fixes"] == 0 and r["frames"] == 5 for r in data["rows"])
    assert "wrong-map replays: 5, with a fix_type 3 fix sent: 0" in text


def test_set_reaches_the_suite_and_the_wrong_map_replays(monkeypatch, flight_and_maps):
    import sim.suite
    import sim.wrong_map_suite

    seen = {}

    def fake_suite(dirs, localizers, report_dir=None, *, config=None, **kw):
        seen["suite"] = config
        raise SystemExit(0)

    def fake_wrong(dirs, map_dirs, localizers, work=None, *, config=None, **kw):
        seen["wrong"] = config
        return [], 0.0

    monkeypatch.setattr(sim.suite, "run_suite", fake_suite)
    monkeypatch.setattr(sim.wrong_map_suite, "run_wrong_maps", fake_wrong)
    with pytest.raises(SystemExit):
        main(["replay", "--suite", str(flight_and_maps / "flights"), "--set", "estimator.search_side_m=150"])
    with redirect_stdout(io.StringIO()):
        main(["replay", "--suite", str(flight_and_maps / "flights"), "--wrong-maps", str(SENECA),
              "--set", "estimator.max_search_side_m=400"])
    assert seen["suite"].estimator.search_side_m == 150.0
    assert seen["wrong"].estimator.max_search_side_m == 400.0
    with redirect_stdout(io.StringIO()):
        assert main(["replay", "--wrong-maps", str(SENECA)]) == 2  # needs --suite
