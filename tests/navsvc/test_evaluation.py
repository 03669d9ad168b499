"""``navsvc eval`` on a hand-made UL14 folder (2 UAV images x 2 crops), metrics recomputed independently here, an
oracle check (ncc on crops containing an exact copy of the UAV view), osfpi with both refinements, and the model
card rendered from fake eval JSONs."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from model.data.ul14 import read_ul14_test
from navsvc.cli import main as navsvc_main
from navsvc.evaluation.card import build_card, default_localizer, entries, write_card
from navsvc.evaluation.ul14_eval import EvalError, PairRecord, evaluate_ul14, result_dict, summarize
from navsvc.localizers import Fix, Localizer, create_localizer
from tests.navsvc.eval_fixtures import one_torch_thread  # noqa: F401  (fixture)
from tests.navsvc.eval_fixtures import CROP_OUT_PX, DLAT, DLON, LAT0, LON0, write_tiny_weights, write_ul14

pytestmark = [pytest.mark.timeout(120), pytest.mark.usefixtures("one_torch_thread")]

R_EARTH = 6378137.0
THRESHOLDS = (3, 5, 10, 20, 30, 40, 50)




@pytest.fixture(scope="module")
def ul14(tmp_path_factory):
    return write_ul14(tmp_path_factory.mktemp("ul14"))


# -- independent recomputation ---------------------------------------------------------------------------------------
def hav(lat1, lon1, lat2, lon2):
    p1, p2, dp, dl = map(math.radians, (lat1, lat2, lat2 - lat1, lon2 - lon1))
    a = math.sin(dp / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    return 2 * R_EARTH * math.asin(math.sqrt(a))


def expected(root: Path, preds: dict[tuple[str, int], tuple[float, float] | None]):
    """RDS x100, MA@K %, per scale, straight from the JSON files and predicted crop pixels (of the samples
    named in ``preds``)."""
    rows = []
    names = {k[0] for k in preds}
    for d in sorted(p for p in (root / "test").iterdir() if p.name in names):
        labels = json.loads((d / "labels.json").read_text())
        gps = json.loads((d / "GPS_info.json").read_text())
        for name, (lr, lc) in labels.items():
            k = int(name.split(".")[0])
            p = preds[(d.name, k)]
            if p is None:
                rows.append((k, 0.0, math.inf))
                continue
            s = gps["Satellite"][name]
            lon = s["tl_E"] + (s["br_E"] - s["tl_E"]) * p[1] / CROP_OUT_PX
            lat = s["tl_N"] - (s["tl_N"] - s["br_N"]) * p[0] / CROP_OUT_PX
            dist = hav(lat, lon, gps["UAV"]["N"], gps["UAV"]["E"])
            dx, dy = (p[1] - lc) / CROP_OUT_PX, (p[0] - lr) / CROP_OUT_PX
            rows.append((k, math.exp(-10 * math.sqrt((dx * dx + dy * dy) / 2)), dist))

    def agg(sel):
        return {"rds": 100 * sum(r[1] for r in sel) / len(sel),
                "ma": {str(t): 100 * sum(r[2] < t for r in sel) / len(sel) for t in THRESHOLDS}}

    return agg(rows), {k: agg([r for r in rows if r[0] == k]) for k in sorted({r[0] for r in rows})}


def assert_matches(summary, exp_overall, exp_scale, tol=1e-6):
    assert summary["overall"]["rds"] == pytest.approx(exp_overall["rds"], abs=tol)
    assert summary["overall"]["ma"] == pytest.approx(exp_overall["ma"], abs=1e-9)
    for s in summary["per_scale"]:
        assert s["rds"] == pytest.approx(exp_scale[s["scale"]]["rds"], abs=tol)
        assert s["ma"] == pytest.approx(exp_scale[s["scale"]]["ma"], abs=1e-9)


class CentreOrNothing(Localizer):
    """Test localizer: the window centre for small windows, no fix for large ones (not registered)."""

    name = "centre_test"

    def localize(self, view, window):
        if window.side_m > 190:
            return None
        return Fix(row=window.size_px / 2, col=window.size_px / 2, confidence=0.5, sigma_m=10.0)


def test_fixture_is_self_consistent(ul14):
    """The hand-made folder, read back by the UL14 reader: labels give the UAV lat/lon through the corner formula."""
    root, truths, uav_ll = ul14
    samples = read_ul14_test(root)
    assert [len(s.crops) for s in samples] == [2, 2]
    for s in samples:
        for c in s.crops:
            lat, lon = c.pixel_to_latlon(*c.label_rc)
            assert abs(lat - s.uav_lat_deg) / DLAT < 1e-3 and abs(lon - s.uav_lon_deg) / DLON < 1e-3


def test_metrics_equal_an_independent_recomputation(ul14):
    root, truths, _ = ul14
    res, run = evaluate_ul14(root, CentreOrNothing())
    preds = {(t.sample, t.scale): ((CROP_OUT_PX / 2, CROP_OUT_PX / 2) if t.side_px <= 190 else None) for t in truths}
    exp_overall, exp_scale = expected(root, preds)
    assert_matches(res, exp_overall, exp_scale)
    assert res["n_samples"] == 2 and res["n_pairs"] == 4 and res["overall"]["n_fix"] == 2
    assert res["per_scale"][1]["rds"] == 0.0 and res["per_scale"][1]["median_m"] is None
    # the records' crop pixels are exactly the window centre
    for r in run.records:
        assert r.pred_rc is None or r.pred_rc == pytest.approx((CROP_OUT_PX / 2, CROP_OUT_PX / 2))


def test_ncc_oracle_and_cli_outputs(ul14, tmp_path):
    """ncc finds an exact copy of the UAV view within 1 px (RDS ~ 100); the CLI writes JSON, CSV and PNGs whose
    numbers equal the recomputation from its own predictions."""
    root, truths, _ = ul14
    out = tmp_path / "out"
    assert navsvc_main(["eval", str(root), "--localizer", "ncc", "--out", str(out), "--name", "tiny"]) == 0
    res = json.loads((out / "eval.json").read_text())
    assert res["localizer"] == "ncc" and res["dataset_name"] == "tiny" and res["samples_per_s"] > 0
    for png in ("rds_per_scale.png", "ma10_per_scale.png"):
        assert (out / png).stat().st_size > 1000
    with open(out / "pairs.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 4
    preds = {(r["sample"], int(r["scale"])): (float(r["pred_row"]), float(r["pred_col"])) if r["pred_row"] else None
             for r in rows}
    exact = [r for r in rows if r["sample"].startswith("place0")]  # sample 0: an exact copy of the map
    for r in exact:
        assert preds[(r["sample"], int(r["scale"]))] is not None
        assert abs(float(r["pred_row"]) - float(r["label_row"])) < 1.0
        assert abs(float(r["pred_col"]) - float(r["label_col"])) < 1.0
        assert float(r["rds"]) > 0.98 and float(r["error_m"]) < 1.5
    shifted = [r for r in rows if r["sample"].startswith("place1")]  # image cut 12 m from its recorded position
    for r in shifted:
        assert 10.5 < float(r["error_m"]) < 13.5
    exp_overall, exp_scale = expected(root, preds)
    assert_matches(res, exp_overall, exp_scale, tol=1e-4)  # pairs.csv rounds pixels to 1e-4
    assert res["overall"]["ma"]["10"] == pytest.approx(50.0) and res["overall"]["ma"]["20"] == pytest.approx(100.0)


def test_osfpi_both_refinements_from_one_pass(ul14, tmp_path):
    root, _, _ = ul14
    weights = write_tiny_weights(tmp_path / "tiny.pt")
    loc = create_localizer("osfpi", weights=str(weights), threads=1, bf16=False)
    res, run = evaluate_ul14(root, loc, limit=1)
    assert res["primary"] == "offset" and set(res["variants"]) == {"offset", "no_offset"}
    assert res["n_samples"] == 1 and res["n_pairs"] == 2
    for v in ("offset", "no_offset"):
        preds = {(r.sample, r.scale): r.pred_rc for r in run.of(v)}
        e_overall, e_scale = expected(root, preds)
        assert_matches(res["variants"][v], e_overall, e_scale)
    assert res["overall"] == res["variants"]["offset"]["overall"]
    assert res["weights_meta"]["samples"] == 48


def test_footprint_required_for_classical_localizers(tmp_path):
    root, _, _ = write_ul14(tmp_path / "nofoot")
    for gps in (root / "test").glob("*/GPS_info.json"):
        d = json.loads(gps.read_text())
        del d["UAV"]["footprint_m"]
        gps.write_text(json.dumps(d))
    with pytest.raises(EvalError, match="uav-footprint-m"):
        evaluate_ul14(root, create_localizer("ncc"), limit=1)
    res, _ = evaluate_ul14(root, create_localizer("ncc"), limit=1, uav_footprint_m=64.0)
    assert res["overall"]["rds"] > 95


# -- model card ------------------------------------------------------------------------------------------------------
def fake_eval(localizer: str, dataset: str, rds_by_scale: list[float], variants=("default",)) -> dict:
    class _L:
        name = localizer

    recs = []
    for v_i, v in enumerate(variants):
        for k, r in enumerate(rds_by_scale):
            for j in range(4):
                err = 2.0 + 6 * j + 3 * k + v_i
                recs.append(PairRecord(f"s{j}", "p", "150", k, 180 + 100 * k, (768, 768), (0, 0), v, (1, 1), (0, 0),
                                       err, (r - v_i) / 100, 0.5, 5.0, 0.01))
    from navsvc.evaluation.ul14_eval import EvalRun

    run = EvalRun(records=recs, primary=variants[0], n_samples=4, localize_s=1.0, wall_s=2.0)
    return result_dict(run, _L(), f"/data/{dataset}", dataset)


def test_card_renders_from_fake_evals(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(json.dumps({
        "arch": "osfpi_s", "maps": ["/data/orthophotos/train/a.tif", "/data/orthophotos/train/b.tif"],
        "val_map": "/data/orthophotos/val/swiss_susch.tif", "profile": "hard", "mild_fraction": 0.2,
        "m_per_px": 0.5, "val_pairs": 64, "threads": 2, "lr": 6e-4, "model_kwargs": {}}))
    (run / "val.csv").write_text("step,samples,elapsed_s,rds,median_m,ma3,ma5,ma10,ma20,ma30,ma40,ma50\n"
                                 "0,0,0.0,14.0,60,0,0,0.1,0.2,0.3,0.4,0.5\n"
                                 "100,1600,600.0,31.5,30,0.1,0.1,0.2,0.3,0.4,0.5,0.6\n")
    (run / "metrics.csv").write_text("step,samples,elapsed_s,loss,cls,offset,lr,samples_per_s,profile\n"
                                     "100,1600,600.0,0.2,0.1,0.1,3e-4,2.7,hard\n")
    paths = []
    for loc, ds, rds_s, var in [("osfpi", "susch_hard", [40, 30], ("offset", "no_offset")),
                                ("ncc", "susch_hard", [60, 50], ("default",)),
                                ("sift", "susch_hard", [20, 10], ("default",)),
                                ("osfpi", "seneca", [70, 60], ("offset", "no_offset")),
                                ("ncc", "seneca", [50, 40], ("default",))]:
        p = tmp_path / f"{loc}_{ds}.json"
        p.write_text(json.dumps(fake_eval(loc, ds, rds_s, var)))
        paths.append(p)
    out = write_card(paths, run, tmp_path / "card" / "MODEL_CARD.md")
    text = out.read_text()
    assert "/data/orthophotos/train/a.tif" in text and "WARNING" not in text
    assert "| osfpi (offset) |" in text and "| osfpi (no offset) |" in text and "| sift |" in text
    assert "picks **`ncc`**" in text and "20.0 points behind" in text
    assert "RDS 14.7" in text and "RDS 9.4" in text and "1,600" in text
    assert "floor on seneca" in text and (out.parent / "learning_curve.png").is_file()
    # the floor: osfpi against ncc per set, the real-photo set's median error too
    lines = {ln.split(" (")[0]: ln for ln in text.splitlines() if ln.startswith("- floor on ")}
    assert "**met**" in lines["- floor on seneca"] and "median error" in lines["- floor on seneca"]
    assert "**not met**" in lines["- floor on susch_hard"] and "vs `ncc`" in lines["- floor on susch_hard"]
    # osfpi better than both classical on the hard set -> osfpi
    table = entries([fake_eval("osfpi", "x_hard", [90, 80], ("offset", "no_offset")),
                     fake_eval("ncc", "x_hard", [60, 50]), fake_eval("sift", "x_hard", [20, 10])])
    assert default_localizer(table, "x_hard")[0] == "osfpi"
    # a training map from val/ is flagged
    cfg = json.loads((run / "config.json").read_text())
    cfg["maps"].append("/data/orthophotos/val/swiss_susch.tif")
    (run / "config.json").write_text(json.dumps(cfg))
    assert "WARNING" in build_card([json.loads(p.read_text()) | {"_path": str(p)} for p in paths], run)
