"""The synthetic frames' fast camera shift (sim.camera_shift) against model.data.augment.apply_shift, and a short
flight's frames: not the map's pixels, the same for a seed, another for another seed. Small images only."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from maps import Mosaic
from model.data.augment import PROFILES, apply_shift
from sim.appearance import Appearance
from sim.camera_shift import camera_shift
from sim.errors import SimConfigError
from sim.synthetic import CameraSpec, SyntheticFlight, SyntheticSequence, render_frame
from tests.conftest import ORIGIN_E, ORIGIN_N, texture
from tests.sim.render_helpers import utm17_to_latlon

HARD = PROFILES["hard"]


@pytest.mark.parametrize("jpeg", [(100, 100), HARD.jpeg_quality])
def test_without_noise_it_is_apply_shift_to_a_grey_level(jpeg):
    """Same draws in the same order, same operations: only float rounding differs (noise has its own generator)."""
    profile = dataclasses.replace(HARD, noise_sigma=(0.0, 0.0), jpeg_quality=jpeg)
    image = texture(72, 96, seed=3)
    for seed in range(6):
        ref = apply_shift(image, profile, np.random.default_rng(seed)).astype(int)
        fast = camera_shift(image, profile, np.random.default_rng(seed)).astype(int)
        assert fast.shape == ref.shape and np.abs(fast - ref).max() <= 2 and np.abs(fast - ref).mean() < 0.1


def test_noise_has_the_drawn_sigma_and_is_fixed_by_the_seed():
    plain = dataclasses.replace(HARD, exposure=(1.0, 1.0), white_balance=0.0, gamma=(1.0, 1.0), saturation=(1.0, 1.0),
                                haze=0.0, blur_sigma=(0.0, 0.0), noise_sigma=(6.0, 6.0), jpeg_quality=(100, 100))
    grey = np.full((64, 80, 3), 128, np.uint8)
    a, b = (camera_shift(grey, plain, np.random.default_rng(1)) for _ in range(2))
    c = camera_shift(grey, plain, np.random.default_rng(2))
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert a.astype(float).std() == pytest.approx(6.0, rel=0.1) and abs(a.astype(float).mean() - 128.0) < 0.5


def test_refuses_a_frame_that_is_not_rgb_uint8():
    with pytest.raises(SimConfigError):
        camera_shift(np.zeros((8, 8), np.uint8), HARD, np.random.default_rng(0))


def _frames(map_path, tmp_path, seed: int) -> tuple[list[np.ndarray], SyntheticSequence]:
    south, west = utm17_to_latlon(ORIGIN_E + 60.0, ORIGIN_N - 100.0)
    north, east = utm17_to_latlon(ORIGIN_E + 140.0, ORIGIN_N - 100.0)
    fl = SyntheticFlight(waypoints=((south, west), (north, east)), alt_agl_m=40.0, speed_mps=8.0, frame_rate_hz=2.0,
                         n_frames=4, camera=CameraSpec(width_px=96, height_px=72), seed=seed,
                         appearance=Appearance(seed=seed))
    with SyntheticSequence(map_path, fl, cache_dir=tmp_path / f"seed{seed}") as seq:
        images = [cv2.cvtColor(cv2.imread(str(f.item.image_path)), cv2.COLOR_BGR2RGB) for f in seq.frames]
    return images, seq


def test_flight_frames_differ_from_the_map_crop_and_repeat_for_a_seed(textured_map, tmp_path):
    first, seq = _frames(textured_map, tmp_path, seed=4)
    again, _ = _frames(textured_map, tmp_path / "again", seed=4)
    other, _ = _frames(textured_map, tmp_path, seed=5)
    assert all(np.array_equal(a, b) for a, b in zip(first, again))
    assert all(np.abs(a.astype(int) - b).mean() > 2.0 for a, b in zip(first, other))
    fl = seq.flight
    with Mosaic(textured_map) as mosaic:
        for f, image in zip(seq.frames, first):
            plain, _ = render_frame(mosaic, f.vehicle_lat_deg, f.vehicle_lon_deg, f.item.yaw_deg, fl.alt_agl_m,
                                    fl.camera)
            assert image.shape == plain.shape and np.abs(image.astype(int) - plain).mean() > 5.0
    # the camera shift is drawn per frame: consecutive frames of one flight get different exposures and colours
    means = [image.reshape(-1, 3).mean(axis=0) for image in first]
    assert max(np.abs(means[i + 1] - means[i]).max() for i in range(len(means) - 1)) > 3.0
