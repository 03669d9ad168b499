"""Accuracy guard on a small sample: the daemon's default inference path puts the shipped network's heatmap peak
where float32 puts it (the full check over 960 pairs is in ``make bench``).

The work is bounded by pairs, not by a wall time: one photo's 12 scales where ``auto`` picks a reduced-precision
path (at most one outlier; a subset of the 36 pairs the check used to run), 4 of them where ``auto`` is ``fp32`` —
there the fast path is the reference itself, equality is exact and needs no statistics, and each pair costs two
float32 runs of the full-size network (seconds each on a loaded 2-core machine)."""

from __future__ import annotations

import dataclasses

import pytest

from model.data.ul14 import read_ul14_test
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


def _guard_samples(root, path: str) -> list:
    """The first photo with its 12 satellite scales; every third scale when ``path`` is ``fp32``."""
    first = read_ul14_test(root)[:1]
    if path == "fp32":
        first = [dataclasses.replace(s, crops=s.crops[::3]) for s in first]
    return first


def test_default_path_matches_float32_on_real_photos(seneca_pairs, one_torch_thread):
    """``auto`` as the daemon resolves it here (the suite turns the probe off: the capability's pick; a probe would
    pick among the same float32 family on such a CPU, held by the [fp32_cl] case of the next test)."""
    path = auto_path("cpu")
    samples = _guard_samples(seneca_pairs, path)
    fast, = check_fast_paths(seneca_pairs, ["auto"], samples=samples)
    assert fast.fast_path == path
    assert fast.pairs == sum(len(s.crops) for s in samples) == (4 if path == "fp32" else 12)
    if path == "fp32":
        assert fast.max_deviation_px == 0.0 and fast.refined_max_deviation_px == 0.0, fast.as_dict()
    else:  # the full guard demands 99 % over 960 pairs; on 12 pairs allow at most one outlier
        assert fast.within_tol >= fast.pairs - 1, fast.as_dict()


def test_float32_candidates_hold_the_guard_on_real_photos(seneca_pairs, one_torch_thread):
    """What the probe may pick where bf16 is not fast: channels-last float32 puts every peak where fp32 does (4
    pairs, float32 numerics: no outlier allowed)."""
    samples = _guard_samples(seneca_pairs, "fp32")
    fast, = check_fast_paths(seneca_pairs, ["fp32_cl"], samples=samples)
    assert fast.fast_path == "fp32_cl" and fast.pairs == 4
    assert fast.within_tol == fast.pairs and fast.refined_share_within_tol == 1.0, fast.as_dict()


def test_the_guard_can_fail(seneca_pairs, one_torch_thread):
    """A tolerance no numerical path can meet flags pairs: the check measures, it does not rubber-stamp."""
    if not bf16_supported():
        pytest.skip("no fast bf16 on this CPU: auto picks fp32 here, and a bf16_cl guard over 36 full-size pairs would "
                    "run emulated bf16 for minutes")
    fast, = check_fast_paths(seneca_pairs, ["bf16_cl"], tol_px=1e-6, min_share=1.0)
    assert fast.max_deviation_px > 0 and not fast.holds
