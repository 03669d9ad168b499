"""The osfpi localizer's scale matching: the window is resampled to the view's ground resolution (footprint /
uav_size) before the forward pass, and the fix comes back in the window's own pixels."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest
from affine import Affine

from maps import GeoTransform, LocalFrame, Window
from navsvc.errors import LocalizerError
from navsvc.localizers import create_localizer
from navsvc.preprocess import UavView
from tests.conftest import texture
from tests.navsvc.eval_fixtures import one_torch_thread  # noqa: F401  (fixture)
from tests.navsvc.eval_fixtures import write_tiny_weights

pytestmark = [pytest.mark.timeout(120), pytest.mark.usefixtures("one_torch_thread")]


@pytest.fixture(scope="module")
def tiny_weights(tmp_path_factory) -> Path:
    return write_tiny_weights(tmp_path_factory.mktemp("w") / "osfpi_s_tiny.pt")


def window_of(image: np.ndarray, side_m: float) -> Window:
    px = image.shape[0]
    m = side_m / px
    georef = GeoTransform(Affine(m, 0, -side_m / 2, 0, -m, side_m / 2), LocalFrame(46.5, 9.8))
    return Window(image=image, valid=np.ones((px, px), bool), georef=georef, center_lat_deg=46.5,
                  center_lon_deg=9.8, side_m=side_m)


def test_net_input_has_the_views_ground_resolution(tiny_weights):
    loc = create_localizer("osfpi", weights=str(tiny_weights), threads=1, bf16=False, scale_match=True)
    assert loc.needs_footprint is True and loc.window_px(300.0) == loc.max_sat_px
    win = window_of(texture(512, 512), 400.0)
    # 400 m at the resolution of a 100 m footprint over 96 px: 384 px
    assert loc.net_sat_px(UavView(image=texture(96, 96), footprint_m=100.0), win) == 384
    # 400 m for a 60 m footprint: 640 px; rounded to a multiple of 32 and clamped to [min, max]
    assert loc.net_sat_px(UavView(image=texture(96, 96), footprint_m=60.0), win) == 640
    assert loc.net_sat_px(UavView(image=texture(96, 96), footprint_m=20.0), win) == loc.max_sat_px
    assert loc.net_sat_px(UavView(image=texture(96, 96), footprint_m=400.0), win) == loc.min_sat_px
    assert create_localizer("osfpi", weights=str(tiny_weights), threads=1, bf16=False).scale_match is True  # default
    off = create_localizer("osfpi", weights=str(tiny_weights), threads=1, bf16=False, scale_match=False)
    assert off.net_sat_px(UavView(image=texture(96, 96), footprint_m=60.0), win) == off.sat_size == 384


def test_finds_a_view_cut_from_the_window_at_another_scale(tiny_weights):
    """A view whose footprint is 1/6 of a 600 px window: matched, the network compares like with like (even a
    random-initialised osfpi_s, whose normalised correlation makes it a template matcher), and the fix lands on
    the view's centre in the window's own pixels."""
    loc = create_localizer("osfpi", weights=str(tiny_weights), threads=1, bf16=False, scale_match=True)
    img = texture(600, 600, seed=4)
    side_m = 450.0
    rc = (380.0, 210.0)  # view centre, window pixels
    half = 50  # 100 px = 75 m footprint
    crop = img[int(rc[0]) - half:int(rc[0]) + half, int(rc[1]) - half:int(rc[1]) + half]
    view = UavView(image=cv2.resize(crop, (96, 96), interpolation=cv2.INTER_AREA), footprint_m=100 * side_m / 600)
    fix = loc.localize(view, window_of(img, side_m))
    assert fix is not None
    err_px = math.hypot(fix.row - rc[0], fix.col - rc[1])
    assert err_px < 6.0, (fix, err_px)


@pytest.mark.parametrize("opts", [dict(scale_match="yes"), dict(min_sat_px=100), dict(max_sat_px=0),
                                  dict(min_sat_px=512, max_sat_px=256)])
def test_bad_scale_options_name_the_value(tiny_weights, opts):
    with pytest.raises(LocalizerError, match="scale_match|sat_px"):
        create_localizer("osfpi", weights=str(tiny_weights), threads=1, bf16=False, **opts)
