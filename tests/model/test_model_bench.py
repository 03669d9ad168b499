"""``python -m model.bench --profile PATH``: where a path's time per frame goes, by operator group."""

from __future__ import annotations

import pytest

from model.bench import main, profile_path

pytestmark = pytest.mark.timeout(120)


def test_profile_groups_cover_the_frame():
    ms = profile_path("fp32", frames=1)
    wall = ms.pop("wall_ms_profiled")
    groups = {k: v for k, v in ms.items()}
    for name in ("linear layers (compiled: GELU fused in)", "convolutions", "attention (SDPA)", "FFT transforms"):
        assert groups[name] > 0, name
    # self times of the main thread's operators add up to about the frame (OpenMP workers run inside them)
    assert 0.5 * wall <= sum(groups.values()) <= 1.2 * wall


def test_profile_cli_refuses_an_unknown_path(capsys):
    with pytest.raises(SystemExit):
        main(["--profile", "warp9"])
    assert "warp9" in capsys.readouterr().err
