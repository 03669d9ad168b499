"""The GPU training path on the CPU: .npz ground rasters, the map export, the rasterio-free import chain, and
``scripts/train_gpu.sh`` end to end at toy size (2 steps of osfpi_s, one rendering worker)."""

from __future__ import annotations

import csv
import hashlib
import io
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from model import gpu_train
from model.data.npz_maps import export_npz_maps, read_manifest
from model.data.raster import GroundRaster, load_ground_raster, read_npz_raster, save_ground_raster
from model.errors import DataError
from model.gpu_train import GpuTrainer
from model.train import TrainConfig
from tests.conftest import ORIGIN_E, ORIGIN_N, UTM17_EPSG, texture, write_geotiff

ROOT = Path(__file__).resolve().parents[2]
BLOCKED = ("rasterio", "pyproj", "pymavlink")


def _raster(name: str, px: int = 600, seed: int = 0, m_per_px: float = 1.0) -> GroundRaster:
    valid = np.ones((px, px), bool)
    valid[:, : px // 12] = False  # an off-map strip
    return GroundRaster(name=name, image=texture(px, px, seed=seed), valid=valid, m_per_px=m_per_px)


def _blocking_path(tmp_path: Path) -> Path:
    """A folder whose rasterio / pyproj / pymavlink fail to import, to put first on PYTHONPATH."""
    block = tmp_path / "block"
    for name in BLOCKED:
        (block / name).mkdir(parents=True)
        (block / name / "__init__.py").write_text(f"raise ImportError('{name} is blocked in this test')\n")
    return block


def test_npz_round_trip_raw_and_jpeg(tmp_path):
    r = _raster("tile", px=200, seed=4, m_per_px=0.75)
    raw = read_npz_raster(save_ground_raster(r, tmp_path / "raw.npz", jpeg_quality=None))
    assert (raw.name, raw.m_per_px, raw.window) == ("tile", 0.75, None)
    assert np.array_equal(raw.image, r.image) and np.array_equal(raw.valid, r.valid)
    jpg = load_ground_raster(save_ground_raster(r, tmp_path / "jpg.npz", jpeg_quality=90), 0.75)
    assert np.array_equal(jpg.valid, r.valid) and jpg.image.dtype == np.uint8
    err = np.abs(jpg.image.astype(int) - r.image.astype(int))[r.valid]
    assert err.mean() < 5.0  # JPEG at quality 90
    half = load_ground_raster(tmp_path / "raw.npz", 1.5)  # resampled to the asked resolution
    assert half.shape == (100, 100) and half.m_per_px == pytest.approx(1.5)


def test_npz_errors_name_the_offending_value(tmp_path):
    r = _raster("tile", px=64)
    with pytest.raises(DataError, match="must end in .npz"):
        save_ground_raster(r, tmp_path / "tile.png")
    np.savez_compressed(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(DataError, match=r"not a ground raster \(has \['x'\]\)"):
        load_ground_raster(tmp_path / "other.npz", 1.0)
    with pytest.raises(DataError, match="m_per_px must be positive, got -1"):
        GroundRaster(name="x", image=r.image, valid=r.valid, m_per_px=-1.0)
    with pytest.raises(DataError, match=r"valid must be \(64, 64\) bool"):
        GroundRaster(name="x", image=r.image, valid=r.valid[:10], m_per_px=1.0)


def test_geotiff_raster_keeps_its_window_and_resolution(tmp_path):
    tif = write_geotiff(tmp_path / "a.tif", texture(300, 300, seed=1), ORIGIN_E, ORIGIN_N, 1.0, UTM17_EPSG)
    r = load_ground_raster(tif, 2.0)  # a square around the map's extent in its local ENU frame
    assert r.window is not None and r.m_per_px == pytest.approx(2.0) and 150 <= r.shape[0] == r.shape[1] < 160


def test_export_npz_maps_writes_train_val_and_manifest(tmp_path):
    maps = tmp_path / "maps"
    (maps / "train").mkdir(parents=True)
    for i, name in enumerate(("a", "b", "held")):
        write_geotiff(maps / "train" / f"{name}.tif" if name != "held" else maps / "held.tif",
                      texture(240, 240, seed=i), ORIGIN_E, ORIGIN_N, 0.5, UTM17_EPSG)
    res = export_npz_maps([maps / "train"], tmp_path / "out", 1.0, val=maps / "held.tif", jpeg_quality=85)
    assert [p.name for p in res.train] == ["a.npz", "b.npz"] and res.val.name == "held.npz"
    man = read_manifest(tmp_path / "out")
    assert man["m_per_px"] == 1.0 and man["total_bytes"] == res.total_bytes and man["val"] == "held.npz"
    assert 120 <= read_npz_raster(res.val).shape[0] < 130  # 120 m at 1 m/px, squared in the ENU frame
    with pytest.raises(DataError, match="also a training map"):
        export_npz_maps([maps / "train"], tmp_path / "out2", 1.0, val=maps / "train" / "a.tif")
    with pytest.raises(DataError, match=r"over the 0.001 MB budget"):
        export_npz_maps([maps / "train"], tmp_path / "out3", 1.0, max_mb=0.001)


@pytest.mark.timeout(60)
def test_worker_batches_and_fallback_to_in_process_rendering(tmp_path, monkeypatch):
    maps = [str(save_ground_raster(_raster(n, px=300, seed=i), tmp_path / f"{n}.npz")) for i, n in enumerate("ab")]
    cfg = TrainConfig(arch="osfpi_s", maps=tuple(maps), out_dir=str(tmp_path / "run"), m_per_px=1.0, uav_px=48,
                      sat_px=192, batch_size=3)
    t = GpuTrainer(cfg, device="cpu", workers=1)
    try:
        uav, sat, gt = t.next_batch("hard")
        assert uav.shape == (3, 3, 48, 48) and sat.shape == (3, 3, 192, 192) and gt.shape == (3, 2)
        assert uav.dtype == sat.dtype == torch.float32 and 0 <= float(sat.min()) and float(sat.max()) <= 1
        assert t.workers == 1
    finally:
        t.close()
    real_iter = gpu_train.PairStream.__iter__

    def fails_in_workers(self):
        if gpu_train.get_worker_info() is not None:
            raise RuntimeError("worker broke")
        return real_iter(self)

    monkeypatch.setattr(gpu_train.PairStream, "__iter__", fails_in_workers)
    t = GpuTrainer(cfg, device="cpu", workers=1)
    try:
        assert t.next_batch("hard")[1].shape == (3, 3, 192, 192) and t.workers == 0
    finally:
        t.close()


@pytest.mark.timeout(60)
def test_gpu_training_path_imports_no_rasterio_pyproj_or_pymavlink(tmp_path):
    npz = save_ground_raster(_raster("t", px=64), tmp_path / "t.npz")
    code = ("import sys\n"
            f"for m in {BLOCKED!r}: sys.modules[m] = None\n"
            "import model.gpu_train, model.gpu_train_cli\n"
            "from model.data.raster import load_ground_raster\n"
            f"r = load_ground_raster({str(npz)!r}, 1.0)\n"
            f"bad = sorted(m for m, v in sys.modules.items() if v is not None and m.split('.')[0] in "
            f"{BLOCKED + ('maps',)!r})\n"
            "print(r.shape, bad)\n"
            "sys.exit(1 if bad else 0)\n")
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=50)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "(64, 64) []" in res.stdout


@pytest.mark.timeout(150)
def test_train_gpu_script_runs_end_to_end_on_cpu(tmp_path):
    data, out = tmp_path / "data", tmp_path / "out"
    save_ground_raster(_raster("a", seed=1), data / "train" / "a.npz")
    save_ground_raster(_raster("b", seed=2), data / "train" / "b.npz")
    save_ground_raster(_raster("v", seed=3), data / "val" / "v.npz")
    extra = {"uav_px": 48, "sat_px": 192, "val_pairs": 4, "log_every": 1, "threads": 1}
    env = dict(os.environ, DEVICE="cpu", STEPS="2", BATCH="2", WORKERS="1", ARCH="osfpi_s", DATA=str(data),
               OUT=str(out), RUN_DIR=str(tmp_path / "run"), PY=sys.executable, BUDGET_S="120",
               MAX_FILE_MIB="1", CONFIG_JSON=json.dumps(extra),
               PYTHONPATH=os.pathsep.join([str(_blocking_path(tmp_path)), str(ROOT)]))
    res = subprocess.run(["bash", str(ROOT / "scripts" / "train_gpu.sh")], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=140)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]

    files = sorted(p.relative_to(out) for p in out.rglob("*") if p.is_file())
    assert len(files) <= 8 and all(len(f.parts) <= 3 for f in files)  # what the run tool returns
    assert all(re.fullmatch(r"[A-Za-z0-9._-]+", part) for f in files for part in f.parts)
    summary = json.loads((out / "summary.json").read_text())
    assert (summary["steps"], summary["samples"], summary["batch_size"]) == (2, 4, 2)
    assert summary["arch"] == "osfpi_s" and summary["device"].startswith("cpu") and summary["samples_per_s"] > 0
    val = list(csv.DictReader(open(out / "val.csv")))
    assert [int(r["step"]) for r in val] == [0, 2] and summary["best_val_rds"] == max(float(r["rds"]) for r in val)
    assert [int(r["step"]) for r in csv.DictReader(open(out / "metrics.csv"))] == [1, 2]
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["uav_px"] == 48 and all("/train/" in m for m in cfg["maps"]) and cfg["val_map"].endswith("v.npz")
    # the 1.8 MB weights come back in 1 MiB parts that join to the exported file
    parts = summary["weights_files"]
    assert parts == ["osfpi_s_gpu.pt.part0", "osfpi_s_gpu.pt.part1"]
    blob = b"".join((out / p).read_bytes() for p in parts)
    assert hashlib.sha256(blob).hexdigest() == summary["weights_sha256"]
    payload = torch.load(io.BytesIO(blob), weights_only=True)
    assert payload["arch"] == "osfpi_s" and payload["step"] == 2
    assert all(v.dtype == torch.float16 for v in payload["state_dict"].values() if v.is_floating_point())
    assert "model.gpu_train_cli" in (out / "train.log").read_text()
