"""Training smoke run, resume round trip and weight export at reduced size; the pair renderer's geometry."""

from __future__ import annotations

import csv
import dataclasses

import numpy as np
import pytest
import torch

from maps import Mosaic
from model.data.pairs import PairSampler
from model.data.raster import load_ground_raster
from model.train import Trainer, TrainConfig, export_weights
from tests.conftest import ORIGIN_E, ORIGIN_N, UTM17_EPSG, texture, write_geotiff


@pytest.fixture
def small_maps(tmp_path):
    a = write_geotiff(tmp_path / "a.tif", texture(500, 500, seed=1), ORIGIN_E, ORIGIN_N, 1.0, UTM17_EPSG)
    b = write_geotiff(tmp_path / "b.tif", texture(500, 500, seed=2), ORIGIN_E, ORIGIN_N, 1.0, UTM17_EPSG)
    return a, b


def config(tmp_path, maps, **kw) -> TrainConfig:
    base = dict(arch="osfpi_s", maps=(str(maps[0]),), val_map=str(maps[1]), out_dir=str(tmp_path / "run"),
                m_per_px=1.0, uav_px=48, sat_px=192, batch_size=2, steps=3, warmup_steps=1, val_pairs=4,
                val_every=2, log_every=1, threads=1, seed=3)
    base.update(kw)
    return TrainConfig(**base)


@pytest.mark.timeout(120)
def test_smoke_run_resume_and_export(tmp_path, small_maps):
    cfg = config(tmp_path, small_maps)
    t = Trainer(cfg, device="cpu")
    last = t.run()
    assert t.step == 3 and t.samples == 6 and last.is_file()
    rows = list(csv.DictReader(open(tmp_path / "run" / "metrics.csv")))
    assert [int(r["step"]) for r in rows] == [1, 2, 3] and all(np.isfinite(float(r["loss"])) for r in rows)
    val = list(csv.DictReader(open(tmp_path / "run" / "val.csv")))
    assert [int(r["step"]) for r in val] == [0, 2, 3]
    # resume: continue to 5 steps; the state (step count, weights, optimiser) comes from last.pt
    saved = torch.load(last, weights_only=True)  # a checkpoint holds tensors and plain values only
    t2 = Trainer(dataclasses.replace(cfg, steps=5), device="cpu")
    t2.load(last)
    assert t2.step == 3 and t2.samples == 6
    for k, v in saved["model"].items():
        assert torch.equal(t2.model.state_dict()[k], v)
    t2.run(resume=True)
    assert t2.step == 5
    out = export_weights(tmp_path / "run" / "last.pt", tmp_path / "w.pt")
    payload = torch.load(out, weights_only=True)
    assert payload["arch"] == "osfpi_s" and payload["step"] == 5
    assert all(v.dtype == torch.float16 for v in payload["state_dict"].values() if v.is_floating_point())


def test_rendered_target_is_where_the_georeference_says(small_maps):
    """With no shift, the UAV view equals the map around the ground point that gt_rc marks in the window."""
    raster = load_ground_raster(small_maps[0], 1.0)
    sampler = PairSampler([raster], profile="none", uav_px=32, sat_px=128, footprint_m=(40.0, 40.0),
                          sat_side_m=(200.0, 200.0))
    rng = np.random.default_rng(0)
    with Mosaic(small_maps[0]) as mosaic:
        for _ in range(5):
            pair = sampler.sample(rng)
            # window pixel of the target -> raster index -> WGS84 through the raster's own georeference
            step = pair.sat_side_m / raster.m_per_px / 128
            gt_idx = pair.gt_rc * 127
            r = pair.sat_center_rc[0] + (gt_idx[0] - 63.5) * step
            c = pair.sat_center_rc[1] + (gt_idx[1] - 63.5) * step
            assert abs(r - pair.uav_rc[0]) < 1e-6 and abs(c - pair.uav_rc[1]) < 1e-6
            lat, lon = raster.window.pixel_to_latlon(r + 0.5, c + 0.5)
            # the map itself around that point looks like the UAV view
            ref = mosaic.crop(lat, lon, pair.footprint_m, 32).image.astype(float)
            err = np.abs(ref - pair.uav.astype(float)).mean()
            other = mosaic.crop(lat + 2e-4, lon, pair.footprint_m, 32).image.astype(float)
            assert err < 12 and err < 0.5 * np.abs(other - pair.uav.astype(float)).mean()
