"""The same map in four CRSs gives the same fixes: the embedded flight's first frames tracked (sim.offline) on the
embedded ortho (UTM 17N) and on copies warped with rasterio into Web Mercator (EPSG:3857), geographic WGS84
(EPSG:4326) and Ohio North state plane in US feet (EPSG:3734), the dataset mask warped with them.

It also replays the case behind issue 17's confident wrong fix: a ``gdalwarp``-style EPSG:4326 copy without a mask
(the map's no-data corners become black, valid pixels), where the old integrity model sent frame 12's false match
(162 m off) as fix_type 3 with a 1-sigma of 12.8 m and risk 0.028. The cause was not the geographic CRS (the fixes on
every CRS agree to a metre): the false match came through the wide gate after a 13 s gap, following a weak frame, at
confidence 0.29, and the old monitor priced a fix by the gate's share of the window alone; now its confidence and the
after-a-weak-frame false-match rate make it likelier false than true, and it is neither fused nor sent."""

from __future__ import annotations

import statistics
from pathlib import Path

import numpy as np
import pytest
import rasterio
from pyproj import Geod
from rasterio.warp import Resampling, calculate_default_transform, reproject

from sim.offline import run_track
from sim.sequence import FolderCsvSequence
from tests.conftest import SENECA, copy_seneca_subset

ORTHO = SENECA / "ortho_0p30m.tif"
N_FRAMES = 24
CRSS = ("EPSG:3857", "EPSG:4326", "EPSG:3734")
GEOD = Geod(ellps="WGS84")


def _warp(src_path: Path, dst_path: Path, crs: str, keep_mask: bool = True,
          resampling: Resampling = Resampling.bilinear) -> Path:
    """The map warped into ``crs`` at its own resolution; with ``keep_mask`` its dataset mask is warped too (else the
    pixels outside the source are 0 and valid, as a plain ``gdalwarp`` writes them)."""
    with rasterio.open(src_path) as src:
        transform, width, height = calculate_default_transform(src.crs, crs, src.width, src.height, *src.bounds)
        profile = src.profile.copy()
        profile.update(crs=crs, transform=transform, width=width, height=height, nodata=None)
        mask = src.dataset_mask()
        with rasterio.Env(GDAL_TIFF_INTERNAL_MASK=True), rasterio.open(dst_path, "w", **profile) as dst:
            for band in range(1, src.count + 1):
                reproject(rasterio.band(src, band), rasterio.band(dst, band), resampling=resampling)
            if keep_mask:
                warped = np.zeros((height, width), np.uint8)
                reproject(mask, warped, src_transform=src.transform, src_crs=src.crs, dst_transform=transform,
                          dst_crs=crs, resampling=Resampling.nearest, dst_nodata=0)
                dst.write_mask(warped)
    return dst_path


@pytest.fixture(scope="module")
def flight(tmp_path_factory) -> Path:
    return copy_seneca_subset(tmp_path_factory.mktemp("crs") / "seneca_start", N_FRAMES)


@pytest.fixture(scope="module")
def utm_track(flight):
    return run_track(FolderCsvSequence(flight), ORTHO)


def _sent(track) -> dict[int, tuple[float, float]]:
    return {f.index: (f.lat_deg, f.lon_deg) for f in track if f.sent}


@pytest.mark.timeout(600)
@pytest.mark.parametrize("crs", CRSS)
def test_the_same_map_in_another_crs_gives_the_same_fixes(crs, flight, utm_track, tmp_path):
    track = run_track(FolderCsvSequence(flight), _warp(ORTHO, tmp_path / "map.tif", crs))
    assert not any(f.beyond_3_sigma for f in track)
    ref, got = _sent(utm_track), _sent(track)
    assert len(ref) >= N_FRAMES // 3
    both = sorted(set(ref) & set(got))
    # resampling moves a correlation peak now and then, so a frame may flip; the fixes themselves agree
    assert len(both) >= 0.85 * len(ref) and len(set(ref) ^ set(got)) <= 0.15 * len(ref) + 1
    apart_m = [GEOD.inv(ref[i][1], ref[i][0], got[i][1], got[i][0])[2] for i in both]
    assert statistics.median(apart_m) < 1.0 and sum(d < 1.0 for d in apart_m) >= 0.75 * len(apart_m)


@pytest.mark.timeout(600)
def test_a_geographic_copy_without_a_mask_sends_no_confident_wrong_fix(flight, tmp_path):
    path = _warp(ORTHO, tmp_path / "map.tif", "EPSG:4326", keep_mask=False, resampling=Resampling.nearest)
    track = run_track(FolderCsvSequence(flight), path)
    frame12 = next(f for f in track if f.index == 12)
    assert not frame12.sent and frame12.outcome != "accepted"  # the false match is not fused
    assert not any(f.beyond_3_sigma for f in track)
    assert all(f.error_m < 30.0 for f in track if f.sent)
    assert sum(f.sent for f in track) >= N_FRAMES // 3  # the black corners cost some frames; still a track
