"""Calibrate a localizer's sigma and the track-integrity model on one set of flights and check them on another.

``python -m sim.calibration [--localizer ncc] [--calibrate SPEC]... [--check SPEC]... [--wrong-per-flight 3]
[--synthetic-frames 40] [--sweep 0.01,0.02,0.03,0.05] [--no-track] [--work DIR] [--json FILE]``

SPECs as in :mod:`sim.calibration_data` (folder-csv flights, ``synthetic:MAPS``). Default: calibrate on the
embedded Seneca flight, no check set; ``make calibration`` calibrates on it and rendered flights over the shared
training maps and checks on the shared real flights and a rendered flight over the validation map.

1. Samples: every frame of every flight localized alone near its truth, on the right map and on its wrong maps
   (:func:`sim.calibration_data.alone_samples`).
2. Fit, on the calibration set only (:func:`fit`):
   - the true class and the right map's false matches from the set's real flights (rendered flights match their
     own map's pixels: their true fixes are far easier than a camera's), the wrong maps' false matches from all;
   - ``sigma_scale``: ``sqrt(mean((error / sigma)^2))`` over the true fixes, so that ``sigma_scale x`` the
     localizer's ``sigma_m`` is the DRMS of its true matches;
   - ``confidence_lr`` ``(a, b)``: ``log(f_false(c) / f_true(c)) = a + b c``, a logistic regression of false on
     confidence with the classes given equal weight (so its log-odds are the log density ratio), and within the
     false class the right map's false fixes (look-alikes on the right map) and the wrong maps' equal weight;
   - ``fix_rate``: the share of wrong-map frames (other maps, mirror) with a fix of at least ``accept_confidence``;
     ``accept_rate``: the share of right-map frames with a true fix of at least ``accept_confidence``;
     ``false_match_prob``: the share of false fixes among the right map's fixes of at least ``accept_confidence``;
     ``accept_lr_factor``: the share of wrong-map frames with any fix over that of right-map frames with a true one
     (reported: the monitor takes it as 1).
3. Evaluate on both sets: the sigma's coverage of true fixes (within 1 / 2 / 3 sigma, RMS error / sigma), the
   confidence likelihood ratio per bin (measured against fitted) and the rates.
4. Track replays (:func:`sim.offline.run_track`) of the calibration set's right maps with those values: the
   false-match rates after an accepted frame and after one without, and the prior's tail (:func:`fit_track`).
5. Track replays with all fitted values on every right and wrong map of both sets, with the integrity rule off,
   then counted at each ``--sweep`` threshold: fixes sent, sent on the frames the localizer alone puts within
   10 m, sent beyond 3 sigma, sent on wrong maps; the largest threshold with none beyond 3 sigma and none sent on
   a wrong map of the calibration set; and per flight at the configured threshold.

Prints Markdown tables; ``--json`` writes every number. The values in ``navsvc/config.py`` and ncc's ``sigma_px``
are the ones this prints (README, "Track integrity").
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import shutil
import tempfile
import time
from pathlib import Path

from navsvc.config import NavConfig

from .calibration_data import CalFlight, Sample, alone_samples, build_set
from .calibration_fit import Fit, apply_fit, apply_track_fit, confidence_bins, fit, fit_track, sigma_coverage
from .errors import SimConfigError
from .offline import TrackFrame, run_track

log = logging.getLogger(__name__)

_ROOT = Path(__file__).resolve().parents[1]
def _rule_off(config: NavConfig) -> NavConfig:
    return dataclasses.replace(config, gps_input=dataclasses.replace(config.gps_input, max_integrity_risk=1.0))


def track_runs(flights: list[CalFlight], config: NavConfig, localizer: str) -> list[dict]:
    """Every flight on its right map and each wrong map through :func:`sim.offline.run_track`, rule off."""
    runs = []
    for f in flights:
        for case, name, path in [("right", "right", f.map_path)] + [(w.kind, w.name, w.path) for w in f.wrong]:
            t0 = time.perf_counter()
            frames = run_track(f.sequence, path, localizer, _rule_off(config))
            runs.append({"flight": f.name, "case": case, "map": name, "frames": frames})
            log.info("calibration: %s on %s: %.1f s", f.name, name, time.perf_counter() - t0)
    return runs


def _good_frames(samples: list[Sample]) -> dict[str, set[int]]:
    """Per flight, the frames the localizer alone puts within ``TRUE_M`` on the right map."""
    good: dict[str, set[int]] = {}
    for s in samples:
        if s.case == "right" and s.label is True:
            good.setdefault(s.flight, set()).add(s.index)
    return good


def sweep(runs: list[dict], samples: list[Sample], thresholds: list[float]) -> list[dict]:
    """Per threshold: sent fixes, sent on alone-good frames / alone-good frames, beyond 3 sigma (right maps) and
    sent / beyond on wrong maps."""
    good = _good_frames(samples)
    out = []
    for th in thresholds:
        row = {"max_integrity_risk": th, "sent": 0, "sent_on_good": 0, "good": 0, "beyond_3_sigma": 0,
               "wrong_sent": 0, "wrong_beyond_3_sigma": 0, "wrong_maps_with_sent": 0}
        for r in runs:
            frames: tuple[TrackFrame, ...] = r["frames"]
            sent = [x for x in frames if x.sent and x.risk <= th]
            beyond = sum(1 for x in sent if x.beyond_3_sigma)
            if r["case"] == "right":
                g = good.get(r["flight"], set())
                row["sent"] += len(sent)
                row["sent_on_good"] += sum(1 for x in sent if x.index in g)
                row["good"] += len(g)
                row["beyond_3_sigma"] += beyond
            else:
                row["wrong_sent"] += len(sent)
                row["wrong_beyond_3_sigma"] += beyond
                row["wrong_maps_with_sent"] += bool(sent)
        out.append(row)
    return out


def run_rows(runs: list[dict], samples: list[Sample], threshold: float) -> list[dict]:
    """Per flight and map at ``threshold``: frames, sent, sent on alone-good frames, beyond 3 sigma, max error."""
    good = _good_frames(samples)
    out = []
    for r in runs:
        sent = [x for x in r["frames"] if x.sent and x.risk <= threshold]
        out.append({"flight": r["flight"], "map": r["map"], "frames": len(r["frames"]), "sent": len(sent),
                    "sent_on_good": sum(1 for x in sent if x.index in good.get(r["flight"], set())),
                    "good": len(good.get(r["flight"], set())) if r["case"] == "right" else None,
                    "beyond_3_sigma": sum(1 for x in sent if x.beyond_3_sigma),
                    "max_error_m": max((x.error_m for x in sent), default=None)})
    return out


def _md(rows: list[list[str]]) -> str:
    head, body = rows[0], rows[1:]
    return "\n".join(["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
                     + ["| " + " | ".join(r) + " |" for r in body])


def _f(v: float | None, d: int = 2) -> str:
    return "-" if v is None else f"{v:.{d}f}"


def report(name: str, samples: list[Sample], f: Fit, accept_confidence: float) -> str:
    """One set's sample tables against the fit."""
    cov = sigma_coverage(samples, f.sigma_scale)
    bins = confidence_bins(samples, f.confidence_lr)
    try:
        ref = fit(samples, f.localizer, accept_confidence)
    except SimConfigError:
        ref = f
    lines = [f"### {name}: {len(samples)} frames, {ref.n_true} true fixes, {ref.n_false_right} false on the right "
             f"map, {ref.n_false_wrong} on wrong maps", "",
             f"sigma (x {f.sigma_scale:.3f}): true fixes within 1/2/3 sigma {_f(cov.get('within_1'))} / "
             f"{_f(cov.get('within_2'))} / {_f(cov.get('within_3'))}, RMS error/sigma {_f(cov.get('rms_ratio'))} "
             f"(this set alone would fit x {ref.sigma_scale:.3f})",
             f"rates: fix_rate {ref.fix_rate:.3f}, accept_rate {ref.accept_rate:.3f}, false_match_prob "
             f"{ref.false_match_prob:.3f} (this set alone would fit confidence_lr [{ref.confidence_lr[0]:.2f}, "
             f"{ref.confidence_lr[1]:.2f}])", ""]
    rows = [["confidence", "true", "false", "LR false/true measured", "LR fitted"]]
    rows += [[f"{b['bin'][0]:.1f}-{b['bin'][1]:.1f}", str(b["true"]), str(b["false"]), _f(b["lr_measured"], 3),
              _f(b["lr_fitted"], 3)] for b in bins]
    return "\n".join(lines) + _md(rows)


def sweep_report(name: str, rows: list[dict]) -> str:
    table = [["max_integrity_risk", "sent (right maps)", "sent on alone <10 m", "beyond 3 sigma",
              "sent on wrong maps", "wrong maps with a sent fix"]]
    table += [[f"{r['max_integrity_risk']:g}", str(r["sent"]), f"{r['sent_on_good']}/{r['good']} "
               f"({100 * r['sent_on_good'] / max(1, r['good']):.0f} %)", str(r["beyond_3_sigma"]),
               str(r["wrong_sent"]), str(r["wrong_maps_with_sent"])] for r in rows]
    return f"### {name}: track replays\n\n" + _md(table)


def runs_report(name: str, rows: list[dict], threshold: float) -> str:
    table = [["flight", "map", "frames", "sent", "sent on alone <10 m", "beyond 3 sigma", "max error m"]]
    table += [[r["flight"], r["map"], str(r["frames"]), str(r["sent"]),
               "-" if r["good"] is None else f"{r['sent_on_good']}/{r['good']}", str(r["beyond_3_sigma"]),
               _f(r["max_error_m"], 1)] for r in rows if r["good"] is not None or r["sent"]]
    return f"### {name}: per flight at max_integrity_risk {threshold:g} (wrong maps listed when they sent)\n\n" \
        + _md(table)


def _default(paths: list[str]) -> list[str]:
    return [p for p in paths if Path(p.split(":", 1)[-1]).exists()]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m sim.calibration", description=__doc__.splitlines()[0])
    p.add_argument("--localizer", default="ncc")
    p.add_argument("--calibrate", action="append", default=None, metavar="SPEC")
    p.add_argument("--check", action="append", default=None, metavar="SPEC")
    p.add_argument("--wrong-per-flight", type=int, default=3)
    p.add_argument("--synthetic-frames", type=int, default=40)
    p.add_argument("--sweep", default="0.01,0.02,0.03,0.05,0.1,0.2,0.3,1")
    p.add_argument("--no-track", action="store_true", help="samples and fits only, no track replays")
    p.add_argument("--work", type=Path, default=None, help="work folder (default: a temporary one, removed)")
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    calibrate = args.calibrate or _default([str(_ROOT / "data" / "seneca")])
    check = args.check or []
    thresholds = [float(v) for v in args.sweep.split(",") if v.strip()]
    work = args.work or Path(tempfile.mkdtemp(prefix="navsvc-calibration-"))
    base = NavConfig()
    accept = base.estimator.accept_confidence
    out: dict = {"calibrate": calibrate, "check": check, "localizer": args.localizer}
    try:
        sets = {"calibrate": build_set(calibrate, work / "calibrate", args.wrong_per_flight, args.synthetic_frames),
                "check": build_set(check, work / "check", args.wrong_per_flight, args.synthetic_frames)}
        samples = {k: [s for f in v for s in alone_samples(f, args.localizer)] for k, v in sets.items()}
        fitted = fit(samples["calibrate"], args.localizer, accept)
        out["fit"] = dataclasses.asdict(fitted)
        print(f"## Fit on the calibration set ({', '.join(calibrate)})\n\n{json.dumps(out['fit'])}\n")
        for k in sets:
            if samples[k]:
                print(report(k, samples[k], fitted, accept) + "\n")
                out[f"{k}_coverage"] = sigma_coverage(samples[k], fitted.sigma_scale)
                out[f"{k}_bins"] = confidence_bins(samples[k], fitted.confidence_lr)
        if not args.no_track:
            cfg = apply_fit(base, fitted)
            right = [dataclasses.replace(f, wrong=()) for f in sets["calibrate"]]
            tfit = fit_track(track_runs(right, cfg, args.localizer))
            out["track_fit"] = tfit
            print(f"## Fit on the calibration set's track replays\n\n{json.dumps(tfit)}\n")
            cfg = apply_track_fit(cfg, tfit)
            for k, flights in sets.items():
                if flights:
                    runs = track_runs(flights, cfg, args.localizer)
                    if k == "check":
                        out["check_track_fit"] = fit_track(runs)
                        print(f"(the check set alone would fit {json.dumps(out['check_track_fit'])})\n")
                    rows = sweep(runs, samples[k], thresholds)
                    out[f"{k}_sweep"] = rows
                    ok = [r["max_integrity_risk"] for r in rows if r["beyond_3_sigma"] == 0 and r["wrong_sent"] == 0]
                    if k == "calibrate":
                        out["chosen_max_integrity_risk"] = max(ok) if ok else None
                        print(f"largest max_integrity_risk with no fix beyond 3 sigma and none sent on a wrong "
                              f"map: {out['chosen_max_integrity_risk']}\n")
                    per = run_rows(runs, samples[k], base.gps_input.max_integrity_risk)
                    out[f"{k}_runs"] = per
                    print(sweep_report(k, rows) + "\n\n" + runs_report(k, per, base.gps_input.max_integrity_risk)
                          + "\n")
    finally:
        if args.work is None:
            shutil.rmtree(work, ignore_errors=True)
    if args.json:
        args.json.write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
