"""Accuracy guard on a small sample: the daemon's default inference path puts the shipped network's heatmap peak
where float32 puts it (the full check over 960 pairs is in ``make bench``)."""

from __future__ import annotations

import pytest
import torch

from model.fastpath import auto_path, bf16_supported
from navsvc.dataset import write_ul14
from navsvc.evaluation.guard import check_fast_paths
from tests.conftest import SENECA
from tests.navsvc.eval_fixtures import one_torch_thread  # noqa: F401  (fixture)

pytestmark = pytest.mark.timeout(300)


@pytest.fixture(scope="module")
def seneca_pairs(tmp_path_factory):
    root = tmp_path_factory.mktemp("guard") / "UL14"
    return write_ul14(SENECA / "ortho_0p30m.tif", root, n_positions=3, photos_dir=SENECA / "photos",
                      gps_csv=SENECA / "flight.csv", seed=3)


def test_default_path_matches_float32_on_real_photos(seneca_pairs, one_torch_thread):
    fast, = check_fast_paths(seneca_pairs, ["auto"])
    assert fast.fast_path == auto_path("cpu")
    assert fast.pairs == 36
    # the full guard demands 99 % over 960 pairs; on 36 pairs allow at most one outlier, and no large jump
    assert fast.within_tol >= fast.pairs - 1, fast.as_dict()
    if fast.fast_path == "fp32":
        assert fast.max_deviation_px == 0.0


def test_the_guard_can_fail(seneca_pairs, one_torch_thread):
    """A tolerance no numerical path can meet flags pairs: the check measures, it does not rubber-stamp."""
    if not bf16_supported():
        pytest.skip("no fast bf16 on this CPU: every path is float32")
    fast, = check_fast_paths(seneca_pairs, ["bf16_cl"], tol_px=1e-6, min_share=1.0)
    assert fast.max_deviation_px > 0 and not fast.holds
