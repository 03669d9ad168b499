"""Classical localizers on a textured synthetic map, and ncc on one real Seneca photo against its orthophoto."""

from __future__ import annotations

import csv
import dataclasses

import numpy as np
import pytest

from maps import Mosaic
from navsvc.camera import read_image
from navsvc.errors import LocalizerError
from navsvc.localizers import available_localizers, create_localizer
from navsvc.preprocess import UavView, to_north_up
from tests.conftest import SENECA


def view_from_map(mosaic: Mosaic, lat: float, lon: float, side_m: float, px: int) -> UavView:
    win = mosaic.crop(lat, lon, side_m, px)
    return UavView(image=win.image, footprint_m=side_m)


@pytest.mark.parametrize("name", ["ncc", "sift"])
def test_finds_a_view_cut_from_the_map(textured_map, name):
    loc = create_localizer(name, window_m_per_px=0.5)
    with Mosaic(textured_map) as mosaic:
        c_lat, c_lon = mosaic.center_latlon_deg
        win = mosaic.crop(c_lat, c_lon, 150.0, loc.window_px(150.0))
        # the view is centred 20 m east and 15 m south of the window centre, at a finer resolution
        lat, lon = win.pixel_to_latlon(150 + 30, 150 + 40)
        view = view_from_map(mosaic, lat, lon, 50.0, 160)
        fix = loc.localize(view, win)
    assert fix is not None
    assert abs(fix.row - 180) < 1.5 and abs(fix.col - 190) < 1.5
    assert 0.0 < fix.confidence <= 1.0 and fix.sigma_m > 0


def test_ncc_refuses_a_featureless_view(textured_map):
    loc = create_localizer("ncc")
    with Mosaic(textured_map) as mosaic:
        win = mosaic.crop(*mosaic.center_latlon_deg, 150.0, loc.window_px(150.0))
    flat = UavView(image=np.full((100, 100, 3), 128, np.uint8), footprint_m=40.0)
    assert loc.localize(flat, win) is None


def test_ncc_on_a_real_seneca_photo():
    """Geometry check against the data: a real photo, rotated by its azimuth, lands at its surveyed centre."""
    with open(SENECA / "flight.csv", newline="") as fh:
        row = list(csv.DictReader(fh))[8]
    image = read_image(SENECA / "photos" / row["file"])
    view = to_north_up(image, float(row["image_up_azimuth_deg"]), float(row["agl_m"]), 73.7)
    loc = create_localizer("ncc")
    lat, lon = float(row["center_lat"]), float(row["center_lon"])
    with Mosaic(SENECA / "ortho_0p30m.tif") as mosaic:
        win = mosaic.crop(lat + 0.0003, lon - 0.0003, 250.0, loc.window_px(250.0))  # prior ~40 m off
        fix = loc.localize(view, win)
        assert fix is not None
        f_lat, f_lon = win.pixel_to_latlon(fix.row, fix.col)
    err_m = np.hypot((f_lat - lat) * 111_320, (f_lon - lon) * 111_320 * np.cos(np.radians(lat)))
    assert err_m < 5.0
    # the same photo rotated the wrong way does not match as well
    wrong = to_north_up(image, -float(row["image_up_azimuth_deg"]), float(row["agl_m"]), 73.7)
    bad = loc.localize(wrong, win)
    assert bad is None or bad.confidence < fix.confidence


def test_registry():
    assert {"ncc", "sift"} <= set(available_localizers())
    with pytest.raises(LocalizerError, match="unknown localizer 'nope'"):
        create_localizer("nope")
    with pytest.raises(LocalizerError, match="bad options"):
        create_localizer("ncc", not_an_option=1)


def test_lazy_registry_names_a_localizer_before_importing_it(monkeypatch):
    """osfpi (and xfeat) are listed without importing their modules (torch); a lazy name whose module is missing, or
    does not register it, fails with a LocalizerError naming the localizer and the module."""
    from navsvc.localizers import base, localizer_class, register_lazy_localizer

    assert {"ncc", "osfpi", "sift"} <= set(available_localizers())
    monkeypatch.setattr(base, "_LAZY", dict(base._LAZY))
    register_lazy_localizer("ghost", "navsvc.localizers.no_such_module")
    assert "ghost" in available_localizers()
    with pytest.raises(LocalizerError, match=r"'ghost' is not usable here: importing navsvc.localizers.no_such_mod"):
        create_localizer("ghost")
    register_lazy_localizer("mute", "navsvc.localizers.ncc")  # imports, but registers only "ncc"
    with pytest.raises(LocalizerError, match=r"'mute': importing navsvc.localizers.ncc did not register it"):
        localizer_class("mute")
    with pytest.raises(LocalizerError, match="registered twice: 'ncc'"):
        register_lazy_localizer("ncc", "navsvc.localizers.ncc")
    assert localizer_class("osfpi").__module__ == "navsvc.localizers.osfpi"  # imported on first use
    assert "osfpi" in base._REGISTRY and "osfpi" not in base._LAZY


def test_ncc_threads_give_the_same_fix_as_one_thread_and_are_validated(textured_map):
    from maps import Mosaic
    from navsvc.errors import ConfigError
    from navsvc.localizers import create_localizer
    from navsvc.preprocess import UavView

    with Mosaic(textured_map) as mosaic:
        lat, lon = mosaic.frame.to_latlon(0.0, 0.0)
        window = mosaic.crop(float(lat), float(lon), 150.0, 300)
        crop = window.image[100:200, 80:180].copy()  # a 50 m view, off the window's centre
        view = UavView(image=crop, footprint_m=50.0)
        one = create_localizer("ncc", threads=1).localize(view, window)
        two = create_localizer("ncc", threads=2).localize(view, window)
        # a copy of the view pasted over a strip marked invalid: only the placement mask (a worker task when
        # threaded) keeps that perfect match out, leaving the true one unique
        noise = np.random.default_rng(5).normal(0.0, 12.0, crop.shape)
        noisy = UavView(image=np.clip(crop + noise, 0, 255).astype(np.uint8), footprint_m=50.0)  # peaks below 1
        valid = window.valid.copy()
        valid[:, :40] = False
        image = window.image.copy()
        image[0:100, 0:100] = crop
        masked = dataclasses.replace(window, image=image, valid=valid)
        unmasked = dataclasses.replace(window, image=image)
        one_m = create_localizer("ncc", threads=1).localize(noisy, masked)
        two_m = create_localizer("ncc", threads=2).localize(noisy, masked)
        twin = create_localizer("ncc", threads=2).localize(noisy, unmasked)
    assert one is not None and one == two
    assert one_m is not None and one_m == two_m
    assert abs(one_m.row - one.row) < 1.0 and abs(one_m.col - one.col) < 1.0 and one_m.confidence > 0.5
    assert twin is None or twin.confidence < 0.1  # the same window all valid: two equal peaks, no confidence
    with pytest.raises(ConfigError, match="ncc threads must be an integer >= 1, got 0"):
        create_localizer("ncc", threads=0)


def test_ncc_close_stops_its_worker_threads_and_still_localizes(textured_map):
    import threading

    before = set(threading.enumerate())
    with Mosaic(textured_map) as mosaic:
        c_lat, c_lon = mosaic.center_latlon_deg
        with create_localizer("ncc", window_m_per_px=0.5, threads=2) as loc:
            win = mosaic.crop(c_lat, c_lon, 150.0, loc.window_px(150.0))
            lat, lon = win.pixel_to_latlon(180, 190)
            view = view_from_map(mosaic, lat, lon, 50.0, 160)
            pooled = loc.localize(view, win)
            workers = [t for t in set(threading.enumerate()) - before if t.name.startswith("ncc")]
            assert workers  # the rotations ran on this localizer's worker threads
        assert not any(t.is_alive() for t in workers)
        loc.close()  # idempotent
        after = loc.localize(view, win)  # in the caller's thread now: the same answer
    assert pooled is not None and after is not None
    assert (after.row, after.col, after.confidence) == (pooled.row, pooled.col, pooled.confidence)
