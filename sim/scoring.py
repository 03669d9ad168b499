"""Score received fixes against ground truth and write the replay report.

Distances are WGS84 geodesic (pyproj ``Geod``). ``within_m`` fractions are of *all* frames: a frame without a fix
counts as a miss, so a localizer cannot look better by refusing hard frames. The metric definitions (CEP,
time to first fix, lock losses, sigma calibration, latency, RDS) are in :mod:`sim.metrics`; each one can be
recomputed from ``per_frame``.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np
from pyproj import Geod

from . import metrics as m
from .metrics import WITHIN_M
from .sequence import SequenceItem

_GEOD = Geod(ellps="WGS84")


@dataclass(frozen=True)
class FrameResult:
    """One frame's outcome. ``t_s``: sequence time; ``truth_*``: WGS84 ground truth; ``state``: the daemon's track
    state after the frame (``None`` when unknown); ``latency_ms``: frame push -> message receipt (wall clock), for
    every frame whose message arrived, a claimed fix or not;
    ``rds``: RDS against the frame's label window (``None`` without one)."""

    index: int
    name: str
    fixed: bool
    error_m: float | None
    fix_lat_deg: float | None = None
    fix_lon_deg: float | None = None
    sigma_m: float | None = None
    accepted: bool | None = None  # by the emulated autopilot (None: no fix)
    reject_reason: str | None = None  # its reason text when it refused the fix
    t_s: float = 0.0
    truth_lat_deg: float | None = None
    truth_lon_deg: float | None = None
    state: str | None = None
    latency_ms: float | None = None
    rds: float | None = None
    integrity_risk: float | None = None


@dataclass(frozen=True)
class FrameObservation:
    """What the replay saw for one frame: whether it was readable, when it was pushed (``time.monotonic``), the
    daemon's track state afterwards, and the position message received for it (``None``: none), with its
    receipt time, reported 1-sigma (DRMS, m), fix quality (``good``: a 3D fix / healthy quality) and the
    emulated autopilot's verdict."""

    item: SequenceItem
    readable: bool = True
    push_monotonic_s: float | None = None
    state: str | None = None
    fix_lat_deg: float | None = None
    fix_lon_deg: float | None = None
    sigma_m: float | None = None
    good: bool = False
    rx_monotonic_s: float | None = None
    accepted: bool | None = None
    reject_reason: str | None = None  # the verdict's text, e.g. "hacc 7.2 m > 5.0 m"
    reject_code: str | None = None  # its short code, e.g. "hacc"
    integrity_risk: float | None = None  # the daemon's track integrity risk after the frame (navsvc.integrity)


@dataclass
class ReplayReport:
    sequence: str
    map: str
    localizer: str
    frames: int
    fixes: int
    unreadable_frames: int
    daemon_errors: int
    fps: float
    wall_s: float
    error_m: dict[str, float | None]
    within_m: dict[str, float]
    autopilot: str = "ardupilot"
    accepted_fixes: int = 0  # fixes the emulated autopilot accepted under its rules (sim.acceptance)
    rejected: dict[str, int] = field(default_factory=dict)  # scored fixes refused by the autopilot, by reason code
    accepted_error_m: dict[str, float | None] = field(default_factory=dict)  # error_m over accepted fixes only
    accepted_within_m: dict[str, float] = field(default_factory=dict)  # within_m counting accepted fixes only
    output: str = "gps_input"  # the position message scored (GPS_INPUT, HIL_GPS or ODOMETRY)
    autopilot_params: dict[str, float] = field(default_factory=dict)  # parameters set over the flavour's defaults
    realtime: bool = False
    spacing: dict[str, float | None] = field(default_factory=dict)  # median_dt_s / median_distance_m between frames
    cep50_m: float | None = None
    cep95_m: float | None = None
    time_to_first_fix_s: float | None = None
    lock_losses: int = 0
    lock_loss_source: str = "fix_gaps"
    sigma_calibration: dict = field(default_factory=dict)
    latency_ms: dict = field(default_factory=dict)
    rds_mean: float | None = None
    closed_loop: dict | None = None
    stacks: dict | None = None  # further stacks judging the same run (sim.stacks.StackPanel.summary)
    plots: dict = field(default_factory=dict)
    per_frame: list[FrameResult] = field(default_factory=list)

    def to_json(self) -> dict:
        return asdict(self)

    def write(self, folder: str | Path) -> Path:
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / "report.json"
        path.write_text(json.dumps(self.to_json(), indent=2) + "\n", encoding="utf-8")
        return path

    def summary_table(self) -> str:
        e = self.error_m

        def fmt(v: float | None, unit: str = "") -> str:
            return "-" if v is None else f"{v:.1f}{unit}"

        cal = self.sigma_calibration.get("within_sigma", {})
        rows = [
            ("sequence", self.sequence), ("localizer", self.localizer),
            ("frames", str(self.frames)),
            ("frame spacing: median dt s / distance m",
             f"{fmt(self.spacing.get('median_dt_s'))} / {fmt(self.spacing.get('median_distance_m'))}"),
            (f"fixes ({self.output.upper()} received)", str(self.fixes)),
            ("unreadable frames", str(self.unreadable_frames)),
            ("error m: mean / median / p95 / max",
             f"{fmt(e['mean'])} / {fmt(e['median'])} / {fmt(e['p95'])} / {fmt(e['max'])}"),
            ("within 3 / 5 / 10 / 20 m (of frames)",
             " / ".join(f"{100 * self.within_m[str(k)]:.0f}%" for k in WITHIN_M[:4])),
            ("within 30 / 40 / 50 m (of frames)",
             " / ".join(f"{100 * self.within_m[str(k)]:.0f}%" for k in WITHIN_M[4:])),
            ("CEP50 / CEP95 m", f"{fmt(self.cep50_m)} / {fmt(self.cep95_m)}"),
            ("time to first fix s", fmt(self.time_to_first_fix_s)),
            (f"lock losses ({self.lock_loss_source})", str(self.lock_losses)),
            ("errors within 1 / 2 / 3 sigma",
             " / ".join("-" if cal.get(str(k)) is None else f"{100 * cal[str(k)]:.0f}%" for k in (1, 2, 3))),
            ("latency ms p50 / p95", f"{fmt(self.latency_ms.get('p50'))} / {fmt(self.latency_ms.get('p95'))}"),
            (f"accepted by autopilot ({self.autopilot} rules)",
             f"{self.accepted_fixes} of {self.fixes} fixes; rejected: "
             + (", ".join(f"{k} {n}" for k, n in self.rejected.items()) or "none")),
            ("frames per second", f"{self.fps:.2f}"),
        ]
        if self.rds_mean is not None:
            rows.insert(10, ("RDS mean (x100)", f"{100 * self.rds_mean:.1f}"))
        if self.closed_loop:
            c = self.closed_loop

            def drift(name: str) -> str:
                d = c[name]
                return f"{d['max_drift_m']:.1f} ({'inside' if d['within_corridor'] else 'OUT'})"

            rows.append((f"closed loop: max drift m (corridor {c['corridor_m']:g} m)",
                         f"navsvc {drift('navsvc')}, dead reckoning {drift('dead_reckoning')}"))
        width = max(len(k) for k, _ in rows)
        return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)


def geodesic_error_m(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    _, _, dist = _GEOD.inv(lon1, lat1, lon2, lat2)
    return float(dist)


def frame_spacing(t_s: Sequence[float], lat_deg: Sequence[float], lon_deg: Sequence[float]) -> dict[str, float | None]:
    """Median time (s) and median geodesic ground distance (m, between the truth positions) from one frame to the
    next: tells a sparse photo survey from a video-rate flight. ``None`` each with fewer than two frames."""
    if len(t_s) < 2:
        return {"median_dt_s": None, "median_distance_m": None}
    lat, lon = np.asarray(lat_deg, dtype=float), np.asarray(lon_deg, dtype=float)
    _, _, dist = _GEOD.inv(lon[:-1], lat[:-1], lon[1:], lat[1:])
    return {"median_dt_s": float(np.median(np.diff(np.asarray(t_s, dtype=float)))),
            "median_distance_m": float(np.median(dist))}


def summarise(errors_m: list[float], frames: int) -> tuple[dict[str, float | None], dict[str, float]]:
    """Error statistics over fixes, and within-K fractions over all ``frames``."""
    return m.error_stats(errors_m), m.within_fractions(errors_m, frames)


def frame_result(obs: FrameObservation) -> FrameResult:
    """Score one observation against its item's ground truth."""
    it = obs.item
    base = dict(t_s=it.t_us / 1e6, truth_lat_deg=it.truth_lat_deg, truth_lon_deg=it.truth_lon_deg, state=obs.state,
                integrity_risk=obs.integrity_risk)
    lw = it.label_window
    latency = None
    if obs.rx_monotonic_s is not None and obs.push_monotonic_s is not None:
        latency = 1000.0 * (obs.rx_monotonic_s - obs.push_monotonic_s)
    if not obs.good or obs.fix_lat_deg is None or obs.fix_lon_deg is None:
        rds = None if lw is None else 0.0
        return FrameResult(it.index, it.image_path.name, False, None, rds=rds, latency_ms=latency, **base)
    err = geodesic_error_m(obs.fix_lat_deg, obs.fix_lon_deg, it.truth_lat_deg, it.truth_lon_deg)
    rds = None if lw is None else m.rds_score(lw.to_fraction(obs.fix_lat_deg, obs.fix_lon_deg),
                                              lw.to_fraction(it.truth_lat_deg, it.truth_lon_deg))
    return FrameResult(it.index, it.image_path.name, True, err, obs.fix_lat_deg, obs.fix_lon_deg, obs.sigma_m,
                       accepted=bool(obs.accepted), reject_reason=None if obs.accepted else obs.reject_reason,
                       latency_ms=latency, rds=rds, **base)


def score(observations: Sequence[FrameObservation], **report_fields) -> ReplayReport:
    """The report for a run: per-frame results plus every metric of :mod:`sim.metrics`. ``report_fields``: the
    run's identity and counters (sequence, map, localizer, daemon_errors, fps, wall_s, autopilot, output,
    rejected, ...)."""
    results = [frame_result(o) for o in observations]
    n = len(results)
    fixed = [r for r in results if r.fixed]
    errors = [r.error_m for r in fixed]
    accepted = [r.error_m for r in fixed if r.accepted]
    rejected: dict[str, int] = {}
    for o, r in zip(observations, results):
        if r.fixed and not r.accepted:
            rejected[o.reject_code or "?"] = rejected.get(o.reject_code or "?", 0) + 1
    states = [r.state for r in results]
    losses, source = m.lock_losses(states, [r.fixed for r in results])
    return ReplayReport(
        frames=n, fixes=len(fixed), unreadable_frames=sum(1 for o in observations if not o.readable),
        error_m=m.error_stats(errors), within_m=m.within_fractions(errors, n),
        accepted_fixes=len(accepted), rejected=dict(sorted(rejected.items(), key=lambda kv: (-kv[1], kv[0]))),
        accepted_error_m=m.error_stats(accepted),
        accepted_within_m=m.within_fractions(accepted, n),
        cep50_m=m.cep_m(errors, 50), cep95_m=m.cep_m(errors, 95),
        time_to_first_fix_s=m.time_to_first_fix_s([r.t_s for r in results], [r.fixed for r in results]),
        lock_losses=losses, lock_loss_source=source,
        sigma_calibration=m.sigma_calibration(errors, [r.sigma_m for r in fixed]),
        latency_ms=m.latency_ms([r.latency_ms for r in results]),
        rds_mean=m.rds_mean([r.rds for r in results]),
        spacing=frame_spacing([r.t_s for r in results], [r.truth_lat_deg for r in results],
                              [r.truth_lon_deg for r in results]),
        per_frame=results, **report_fields)
