"""The track log: every image-fix estimate with its covariance and track state, as CSV and GeoJSON.

``PATH.csv`` gets one row per estimate as it happens (flushed, so a crash loses nothing); ``PATH.geojson`` (a
FeatureCollection of Points, WGS84 lon/lat, with the same properties) is rewritten on :meth:`TrackLog.close`.
Units: time autopilot microseconds; positions degrees and mosaic-local ENU metres; covariances m^2 and m^2/s^2.
"""

from __future__ import annotations

import csv
import json
import logging
import math
import threading
from pathlib import Path

from .errors import ConfigError
from .estimator import Estimate

log = logging.getLogger(__name__)

COLUMNS = ("t_us", "lat_deg", "lon_deg", "east_m", "north_m", "sigma_m", "var_e_m2", "cov_en_m2", "var_n_m2",
           "vel_east_mps", "vel_north_mps", "var_ve", "cov_ven", "var_vn", "confidence", "state", "reset_counter",
           "alt_msl_m", "alt_agl_m", "integrity_risk")


def _num(v: float | None) -> float | None:
    return None if v is None or not math.isfinite(v) else float(v)


def estimate_row(e: Estimate) -> dict[str, object]:
    """The CSV/GeoJSON properties of one estimate (``None`` where a value is unknown)."""
    ve, ven, vn = e.vel_cov if e.vel_cov is not None else (None, None, None)
    var_e, cov_en, var_n = e.cov_enu_m2
    return {"t_us": int(e.t_us), "lat_deg": e.lat_deg, "lon_deg": e.lon_deg, "east_m": _num(e.east_m),
            "north_m": _num(e.north_m), "sigma_m": e.sigma_m, "var_e_m2": var_e, "cov_en_m2": cov_en,
            "var_n_m2": var_n, "vel_east_mps": _num(e.vel_east_mps), "vel_north_mps": _num(e.vel_north_mps),
            "var_ve": _num(ve), "cov_ven": _num(ven), "var_vn": _num(vn), "confidence": e.confidence,
            "state": e.state, "reset_counter": int(e.reset_counter), "alt_msl_m": _num(e.alt_msl_m),
            "alt_agl_m": _num(e.alt_agl_m), "integrity_risk": _num(e.integrity_risk)}


class TrackLog:
    """Writes ``PATH.csv`` (streaming) and ``PATH.geojson`` (on close) for the prefix ``path``."""

    def __init__(self, path: str | Path):
        prefix = Path(path)
        if prefix.suffix.lower() in (".csv", ".geojson"):
            prefix = prefix.with_suffix("")
        if not prefix.parent.is_dir():
            raise ConfigError(f"[tracklog] path: folder {str(prefix.parent)!r} does not exist")
        self.csv_path = prefix.with_suffix(".csv")
        self.geojson_path = prefix.with_suffix(".geojson")
        self._fh = open(self.csv_path, "w", newline="", encoding="utf-8")
        self._writer = csv.DictWriter(self._fh, fieldnames=COLUMNS)
        self._writer.writeheader()
        self._features: list[dict] = []
        self._lock = threading.Lock()

    def write(self, estimate: Estimate) -> None:
        row = estimate_row(estimate)
        with self._lock:
            self._writer.writerow({k: "" if v is None else v for k, v in row.items()})
            self._fh.flush()
            self._features.append({"type": "Feature", "properties": row,
                                   "geometry": {"type": "Point",
                                                "coordinates": [estimate.lon_deg, estimate.lat_deg]}})

    def close(self) -> None:
        with self._lock:
            if self._fh.closed:
                return
            self._fh.close()
            doc = {"type": "FeatureCollection", "features": self._features}
            self.geojson_path.write_text(json.dumps(doc), encoding="utf-8")
        log.info("track log: %s, %s (%d estimates)", self.csv_path, self.geojson_path, len(self._features))

    def __enter__(self) -> "TrackLog":
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()
