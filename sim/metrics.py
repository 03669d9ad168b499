"""Replay metrics computed from the per-frame results: accuracy, availability, calibration and latency.

Every function takes plain per-frame values, so a test (or a reader of ``report.json``) can recompute each number
from ``per_frame``. Definitions:

- ``within_m`` {K: share of *all* frames whose fix is closer than K m} for K in :data:`WITHIN_M`; a frame without
  a fix is a miss.
- ``cep50_m`` / ``cep95_m``: circular error probable, the 50th / 95th percentile of the horizontal (geodesic) error
  over the frames *with* a fix (linear interpolation between order statistics, numpy's default); ``None`` without
  fixes.
- ``time_to_first_fix_s``: sequence time from the loss of GNSS (the last frame sent with GPS_RAW_INT: the first
  frame in a replay) to the first frame with a fix; 0 when that frame itself gets one, ``None`` when none does.
- ``lock_losses``: transitions out of TRACKING. Source ``daemon_state`` when the track state after every frame is
  known (the replay reads the daemon's ``estimator.state`` once the daemon has finished the frame): a frame whose
  state is not TRACKING after a frame whose state was; otherwise source ``fix_gaps``: a frame without a fix after
  one with a fix. ``lock_loss_source`` says which.
- ``sigma_calibration``: share of fixes whose error is within 1, 2 and 3 times the reported 1-sigma. The reported
  sigma (GPS_INPUT ``horiz_accuracy``, HIL_GPS ``eph`` / 100, ODOMETRY ``sqrt(var_n + var_e)``) is navsvc's DRMS
  (``sqrt(var_e + var_n)``, see :mod:`navsvc.outputs.gps_input`), not a per-axis sigma: for a circular Gaussian
  error the radial error is Rayleigh distributed and P(error <= k DRMS) = 1 - exp(-k^2), i.e. 63.2 %, 98.2 % and
  99.99 % (``expected``). Shares well below those mean the reported sigma is optimistic.
- ``latency_ms`` {p50, p95, n}: wall-clock milliseconds (``time.monotonic``) from pushing a frame into the daemon's
  camera interface to the emulator receiving the position message for it, over the frames with a message.
- ``rds_mean``: relative distance score (``exp(-k sqrt(((dx / w)^2 + (dy / h)^2) / 2))``, k = 10, dx / w and dy / h
  the error as fractions of the label window's width and height), averaged over all frames that carry a label
  window (a frame without a fix scores 0); ``None`` when no frame has one.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

WITHIN_M = (3, 5, 10, 20, 30, 40, 50)
SIGMA_MULTIPLES = (1, 2, 3)
RDS_K = 10.0
TRACKING = "TRACKING"


def error_stats(errors_m: Sequence[float]) -> dict[str, float | None]:
    """mean / median / p95 / max of the errors of the fixes (``None`` each without fixes)."""
    e = np.asarray(errors_m, dtype=float)
    if not e.size:
        return {"mean": None, "median": None, "p95": None, "max": None}
    return {"mean": float(e.mean()), "median": float(np.median(e)), "p95": float(np.percentile(e, 95)),
            "max": float(e.max())}


def within_fractions(errors_m: Sequence[float], frames: int,
                     thresholds_m: Sequence[int] = WITHIN_M) -> dict[str, float]:
    """{str(K): share of ``frames`` whose error is below K m}."""
    e = np.asarray(errors_m, dtype=float)
    return {str(k): (float((e < k).sum()) / frames if frames else 0.0) for k in thresholds_m}


def cep_m(errors_m: Sequence[float], percent: float) -> float | None:
    """The ``percent`` percentile of the radial errors of the fixes, metres."""
    e = np.asarray(errors_m, dtype=float)
    return float(np.percentile(e, percent)) if e.size else None


def time_to_first_fix_s(t_s: Sequence[float], fixed: Sequence[bool], gnss_lost_index: int = 0) -> float | None:
    """Sequence seconds from frame ``gnss_lost_index`` (the last with GNSS) to the first frame from it on with a
    fix."""
    for t, ok in zip(t_s[gnss_lost_index:], fixed[gnss_lost_index:]):
        if ok:
            return float(t - t_s[gnss_lost_index])
    return None


def lock_losses(states: Sequence[str | None], fixed: Sequence[bool]) -> tuple[int, str]:
    """(count, source): transitions out of TRACKING from the per-frame track states when every frame has one,
    else fixed -> unfixed transitions."""
    if states and all(s is not None for s in states):
        return sum(1 for a, b in zip(states, states[1:]) if a == TRACKING and b != TRACKING), "daemon_state"
    return sum(1 for a, b in zip(fixed, fixed[1:]) if a and not b), "fix_gaps"


def sigma_calibration(errors_m: Sequence[float], sigmas_m: Sequence[float]) -> dict:
    """Shares of fixes with error <= k x reported sigma (k = 1, 2, 3), with the Gaussian (Rayleigh) expectation."""
    pairs = [(e, s) for e, s in zip(errors_m, sigmas_m)
             if e is not None and s is not None and math.isfinite(s) and s > 0]
    n = len(pairs)
    share = {str(k): (sum(1 for e, s in pairs if e <= k * s) / n if n else None) for k in SIGMA_MULTIPLES}
    return {"n": n, "within_sigma": share, "sigma": "DRMS (sqrt(var_e + var_n))",
            "expected": {str(k): 1.0 - math.exp(-k * k) for k in SIGMA_MULTIPLES}}


def latency_ms(latencies_ms: Sequence[float]) -> dict[str, float | int | None]:
    """p50 / p95 of the per-frame push-to-receipt latencies (ms)."""
    a = np.asarray([v for v in latencies_ms if v is not None], dtype=float)
    if not a.size:
        return {"p50": None, "p95": None, "n": 0}
    return {"p50": float(np.percentile(a, 50)), "p95": float(np.percentile(a, 95)), "n": int(a.size)}


def rds_score(fix_fraction: tuple[float, float] | None, truth_fraction: tuple[float, float],
              k: float = RDS_K) -> float:
    """RDS of one frame from (row / H, col / W) positions in its label window; 0 without a fix."""
    if fix_fraction is None:
        return 0.0
    dy = fix_fraction[0] - truth_fraction[0]
    dx = fix_fraction[1] - truth_fraction[1]
    return float(math.exp(-k * math.sqrt((dx * dx + dy * dy) / 2.0)))


def rds_mean(scores: Sequence[float | None]) -> float | None:
    """Mean RDS over the frames that have a label window (``None`` entries have none)."""
    vals = [s for s in scores if s is not None]
    return float(np.mean(vals)) if vals else None
