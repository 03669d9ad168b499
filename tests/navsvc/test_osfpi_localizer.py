"""The osfpi localizer: loads exported weights (tiny random ones written here, never the shipped file), returns a
Fix in the window's pixel convention, and reports a missing weights file by its path."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from affine import Affine

from maps import GeoTransform, LocalFrame, Window
from model.base import FPIOutput
from navsvc.errors import LocalizerError
from navsvc.localizers import Fix, available_localizers, create_localizer
from navsvc.preprocess import UavView
from tests.conftest import texture
from tests.navsvc.eval_fixtures import one_torch_thread  # noqa: F401  (fixture)
from tests.navsvc.eval_fixtures import write_tiny_weights

pytestmark = [pytest.mark.timeout(120), pytest.mark.usefixtures("one_torch_thread")]




@pytest.fixture(scope="module")
def tiny_weights(tmp_path_factory) -> Path:
    return write_tiny_weights(tmp_path_factory.mktemp("w") / "osfpi_s_tiny.pt")


def make_window(px: int, side_m: float, seed: int = 1) -> Window:
    frame = LocalFrame(46.5, 9.8)
    m = side_m / px
    georef = GeoTransform(Affine(m, 0, -side_m / 2, 0, -m, side_m / 2), frame)
    return Window(image=texture(px, px, seed=seed), valid=np.ones((px, px), bool), georef=georef,
                  center_lat_deg=46.5, center_lon_deg=9.8, side_m=side_m)


def test_registered_and_loads_random_weights(tiny_weights):
    assert "osfpi" in available_localizers()
    loc = create_localizer("osfpi", weights=str(tiny_weights), threads=1, bf16=False, scale_match=False)
    assert loc.arch == "osfpi_s" and loc.window_px(300.0) == 384 and loc.needs_footprint is False
    win = make_window(200, 300.0)  # not the network's size: the fix is scaled back to 200 px
    view = UavView(image=texture(80, 80, seed=2), footprint_m=100.0)
    fix = loc.localize(view, win)
    assert isinstance(fix, Fix)
    assert 0.0 <= fix.row <= 200.0 and 0.0 <= fix.col <= 200.0
    assert 0.0 <= fix.confidence <= 1.0 and fix.sigma_m > 0
    both = loc.localize_variants(view, win)
    assert set(both) == {"offset", "no_offset"}
    assert (both["offset"].row, both["offset"].col) == (fix.row, fix.col)
    # no_offset sits on a pixel centre of the 384 grid
    r384 = both["no_offset"].row * 384 / 200 - 0.5
    assert abs(r384 - round(r384)) < 1e-6


def test_missing_weights_file_names_the_path(tmp_path):
    missing = tmp_path / "nope" / "osfpi.pt"
    with pytest.raises(LocalizerError, match=str(missing)):
        create_localizer("osfpi", weights=str(missing))


def test_default_weights_path_is_inside_the_model_package():
    import model
    from navsvc.localizers.osfpi import DEFAULT_WEIGHTS

    assert DEFAULT_WEIGHTS == Path(model.__file__).resolve().parent / "weights" / "osfpi.pt"


def test_bad_file_and_bad_option(tmp_path, tiny_weights):
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a torch file")
    with pytest.raises(LocalizerError, match="junk.pt"):
        create_localizer("osfpi", weights=str(junk))
    with pytest.raises(LocalizerError, match="bf16"):
        create_localizer("osfpi", weights=str(tiny_weights), bf16="sometimes")
    with pytest.raises(LocalizerError, match="does not fit|weights"):
        create_localizer("osfpi", weights=str(tiny_weights), arch="osfpi_fpn")


class _PeakNet(torch.nn.Module):
    """Stub network: logits with peaks at given 384-grid indices and a constant offset."""

    uav_size, sat_size = 96, 384

    def __init__(self, peaks, offset=(0.25, -0.5)):
        super().__init__()
        self.peaks, self.offset = peaks, offset

    def forward(self, uav, sat):
        cls = torch.full((1, 1, 384, 384), -10.0)
        for r, c in self.peaks:
            cls[0, 0, r, c] = 10.0
        off = torch.empty(1, 2, 384, 384)
        off[:, 0], off[:, 1] = self.offset
        return FPIOutput(cls, off)


def test_pixel_convention_offset_and_confidence(tiny_weights):
    loc = create_localizer("osfpi", weights=str(tiny_weights), bf16=False)
    loc.net = _PeakNet([(100, 250)])
    win = make_window(192, 240.0)
    view = UavView(image=texture(64, 64, seed=3), footprint_m=80.0)
    v = loc.localize_variants(view, win)
    s = 192 / 384
    assert v["no_offset"].row == pytest.approx((100 + 0.5) * s) and v["no_offset"].col == pytest.approx(250.5 * s)
    assert v["offset"].row == pytest.approx((100.25 + 0.5) * s) and v["offset"].col == pytest.approx(250.0 * s)
    assert v["offset"].confidence > 0.95  # one isolated peak
    # sigma: 3 network pixels of (240 m / 384) at full confidence
    assert v["offset"].sigma_m == pytest.approx(3.0 * 240.0 / 384 / v["offset"].confidence)
    loc.use_offset = False
    assert loc.localize(view, win) == v["no_offset"]
    loc.net = _PeakNet([(100, 100), (300, 300)])  # two equal, distant peaks: ambiguous
    assert loc.localize(view, win).confidence < 0.05


def test_construction_warms_the_inference_path_up(tiny_weights, monkeypatch):
    """The runner runs once at construction (on the ``compile`` path that is the compilation), at the network's
    input sizes, so the daemon's first camera frame does not pay for it."""
    import navsvc.localizers.osfpi as osfpi_mod

    shapes: list[tuple] = []
    real = osfpi_mod.make_runner

    def counting(net, path, device=None):
        run = real(net, path, device)

        def wrapped(uav, sat):
            shapes.append((tuple(uav.shape), tuple(sat.shape)))
            return run(uav, sat)
        return wrapped

    monkeypatch.setattr(osfpi_mod, "make_runner", counting)
    loc = create_localizer("osfpi", weights=str(tiny_weights), threads=1, bf16=False)
    assert shapes == [((1, 3, loc.uav_size, loc.uav_size), (1, 3, loc.sat_size, loc.sat_size))]
    loc.localize(UavView(image=texture(80, 80, seed=2), footprint_m=100.0), make_window(384, 300.0))
    assert len(shapes) == 2


def test_no_match_is_placed_on_off_map_pixels(tiny_weights):
    """Two equal peaks, one over the window's invalid (off-map) half: the fix is the one on the map, and the masked
    peak no longer makes it ambiguous; with the only peak off the map, the fix (osfpi always gives one by default) is
    on the map with confidence 0."""
    loc = create_localizer("osfpi", weights=str(tiny_weights), bf16=False)
    loc.net = _PeakNet([(100, 50), (300, 300)])
    full = make_window(384, 300.0)
    valid = np.ones((384, 384), bool)
    valid[:, :192] = False
    half = Window(image=full.image, valid=valid, georef=full.georef, center_lat_deg=46.5, center_lon_deg=9.8,
                  side_m=300.0)
    view = UavView(image=texture(64, 64, seed=3), footprint_m=80.0)
    assert loc.localize(view, full).confidence < 0.05  # the control: ambiguous on a whole window
    fix = loc.localize(view, half)
    assert fix.col > 192 and fix.row == pytest.approx(300.25 + 0.5) and fix.confidence > 0.95
    loc.net = _PeakNet([(100, 50)])
    flat = loc.localize(view, half)
    assert flat.col > 192 and flat.confidence == 0.0
