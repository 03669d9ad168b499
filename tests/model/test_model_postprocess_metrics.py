import math

import numpy as np
import pytest
import torch

from model import haversine_m, ma_at_k, postprocess, rds

pytestmark = pytest.mark.timeout(60)


def test_postprocess_returns_known_peak_plus_offset():
    logits = torch.full((2, 1, 128, 128), -6.0)
    rr, cc = torch.meshgrid(torch.arange(128.0), torch.arange(128.0), indexing="ij")
    peaks = [(40, 90), (100, 15)]
    for i, (r, c) in enumerate(peaks):
        logits[i, 0] = -6 + 10 * torch.exp(-((rr - r) ** 2 + (cc - c) ** 2) / (2 * 5.0 ** 2))
    offset = torch.zeros(2, 2, 128, 128)
    offset[0, 0], offset[0, 1] = 0.3, -0.2
    offset[1, 0], offset[1, 1] = -0.45, 0.25
    pred = postprocess(logits, offset)
    assert pred.peak_rc.tolist() == [list(p) for p in peaks]
    torch.testing.assert_close(pred.rc, torch.tensor([[40.3, 89.8], [99.55, 15.25]]))
    assert pred.heatmap.shape == (2, 128, 128) and pred.filtered.shape == (2, 128, 128)
    assert float(pred.heatmap.max()) <= 1.0 and pred.score.shape == (2,)


def test_hanning_filter_prefers_broad_peak_over_single_pixel_spike():
    logits = torch.full((1, 1, 96, 96), -8.0)
    logits[0, 0, 10, 10] = 8.0              # sharp spike, highest raw value
    logits[0, 0, 55:66, 65:76] = 4.0        # broad plateau centred at (60, 70)
    pred = postprocess(logits, None)
    assert pred.peak_rc.tolist() == [[60, 70]]
    assert pred.rc.tolist() == [[60.0, 70.0]]


def test_rds_hand_computed():
    gt = [[100.0, 200.0], [0.0, 0.0], [50.0, 50.0]]
    pred = [[100.0, 200.0], [0.0, 38.4], [50.0 + 38.4, 50.0 + 38.4]]
    got = rds(pred, gt, (384, 384))
    assert got[0] == pytest.approx(1.0)
    assert got[1] == pytest.approx(math.exp(-10 * math.sqrt(0.01 / 2)))   # dx = 0.1 w
    assert got[2] == pytest.approx(math.exp(-10 * math.sqrt(0.02 / 2)))   # dx = dy = 0.1
    # non-square window: dy is relative to h, dx to w
    assert rds([[10.0, 0.0]], [[0.0, 0.0]], (100, 1000))[0] == pytest.approx(math.exp(-10 * math.sqrt(0.01 / 2)))


def test_haversine_and_ma_at_k_hand_computed():
    one_mdeg_m = 6378137.0 * math.radians(1e-4)  # 1e-4 degree of latitude on R = 6378.137 km: 11.132 m
    assert haversine_m(46.0, 8.0, 46.0001, 8.0) == pytest.approx(one_mdeg_m, rel=1e-9)
    assert haversine_m(0.0, 0.0, 0.0, 1.0) == pytest.approx(6378137.0 * math.pi / 180, rel=1e-9)
    d = np.array([1.0, 4.0, 9.9, 10.0, 25.0, 60.0])
    ma = ma_at_k(d)
    assert ma == {3: 1 / 6, 5: 2 / 6, 10: 3 / 6, 20: 4 / 6, 30: 5 / 6, 40: 5 / 6, 50: 5 / 6}
    assert math.isnan(ma_at_k([])[3])



def test_border_bias_of_the_hanning_filter_is_small():
    """Zero padding pulls a peak on the window border inwards by a few pixels at most; interior peaks are exact
    (the documented choice in model/postprocess.py)."""
    import torch

    from model.postprocess import postprocess

    h = w = 96
    rr, cc = torch.meshgrid(torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32), indexing="ij")
    found = {}
    for row in (0, 3, 8, 40):
        blob = torch.exp(-((rr - row) ** 2 + (cc - 50) ** 2) / (2 * 4.0 ** 2))
        logits = torch.logit(blob.clamp(1e-6, 1 - 1e-6)).view(1, 1, h, w)
        found[row] = postprocess(logits, None, filter_size=33).peak_rc[0].tolist()
    assert found[8] == [8, 50] and found[40] == [40, 50]
    assert all(abs(found[r][0] - r) <= 4 and found[r][1] == 50 for r in (0, 3))


@pytest.mark.parametrize("size", [1, 5, 33])
def test_separable_hanning_filter_equals_the_2d_kernel_convolution(size):
    import torch.nn.functional as F

    from model.losses import hanning_window
    from model.postprocess import hanning_filter

    g = torch.Generator().manual_seed(size)
    heat = torch.rand(2, 61, 47, generator=g)
    k = hanning_window(size).float()
    k = (k / k.sum()).view(1, 1, size, size)
    ref = F.conv2d(heat.unsqueeze(1), k, padding=size // 2).squeeze(1)
    out = hanning_filter(heat, size)
    assert out.shape == heat.shape
    assert torch.allclose(out, ref, atol=1e-6, rtol=1e-5)
