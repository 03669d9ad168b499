"""The model card, generated (never typed) from a training run and ``navsvc eval`` JSONs.

``build_card`` reads:
- the run folder: ``config.json`` (data and recipe), ``val.csv`` (learning curve), ``last.pt`` or the shipped
  weights (steps, samples seen, training seconds), ``metrics.csv`` (throughput); a campaign snapshot folder
  (:mod:`model.campaign`, ``snapshot.pt`` instead of ``last.pt``) works as a run folder too;
- the eval JSONs: one per (dataset, localizer); OS-FPI JSONs carry both the offset and no-offset variants.
It writes markdown with the results side by side, the goal/floor checks (:mod:`.floor`) and the default-localizer
decision (``osfpi`` only if it beats ``ncc`` and ``sift`` in RDS on the hard set), plus ``learning_curve.png``
beside the card. The training-campaign sections (``--campaign``) and "Levers tried" (``--levers``) come from
:mod:`.campaign_card`.
"""

from __future__ import annotations

import csv
import datetime as _dt
import hashlib
import inspect
import json
import os
import platform
import sys
from pathlib import Path
from typing import Any, Sequence

from .floor import floor_lines, goal_lines, osfpi_entry
from .report import MA_KEYS, METRIC_HEADER, markdown_table, metric_cells, variant_label
from .ul14_eval import EvalError

#: RDS of trivial predictors on windows whose target lies within +-42.5 % of the centre
#: (the project notes on training feasibility)
REF_ALWAYS_CENTRE_RDS = 14.7
REF_UNIFORM_RANDOM_RDS = 9.4
CLASSICAL = ("ncc", "sift")


# -- inputs ----------------------------------------------------------------------------------------------------------
def load_evals(paths: Sequence[str | Path]) -> list[dict[str, Any]]:
    out = []
    for p in map(Path, paths):
        try:
            d = json.loads(p.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise EvalError(f"{p}: cannot read eval JSON: {exc}") from exc
        if "variants" not in d or "localizer" not in d:
            raise EvalError(f"{p}: not an eval JSON written by navsvc eval")
        d["_path"] = str(p)
        out.append(d)
    if not out:
        raise EvalError("no eval JSON given")
    return out


def entries(evals: Sequence[dict[str, Any]]) -> dict[str, dict[str, dict[str, Any]]]:
    """``{dataset label: {column label: {"metrics": overall, "per_scale": [...], "eval": d, "variant": v}}}``,
    osfpi's offset variant first, then no offset, then the rest in input order."""
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for d in evals:
        ds = out.setdefault(d.get("dataset_name") or d["dataset"], {})
        order = sorted(d["variants"], key=lambda v: {"offset": 0, "no_offset": 1}.get(v, 2))
        for v in order:
            s = d["variants"][v]
            ds[variant_label(d["localizer"], v)] = {"metrics": s["overall"], "per_scale": s["per_scale"], "eval": d,
                                                    "variant": v, "localizer": d["localizer"]}
    return out


def _classical_entries(ds: dict[str, dict[str, Any]]) -> list[tuple[str, dict[str, Any]]]:
    return [(k, e) for k, e in ds.items() if e["localizer"] in CLASSICAL]


def _writer_meta(ds: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The ``navsvc dataset ul14`` description of a dataset (``mode``, ``profile``, ...), if its folder has one."""
    for e in ds.values():
        for v in (e["eval"].get("dataset_meta") or {}).values():
            if isinstance(v, dict) and v.get("format") == "UL14":
                return v
    return {}


def _pick_set(table: dict[str, dict[str, dict[str, Any]]], wanted: str | None, needle: str,
              meta_key: str, meta_value: str) -> str | None:
    """The dataset label given, else the one whose writer metadata has ``meta_key == meta_value``, else the one
    whose label contains ``needle``."""
    labels = list(table)
    if wanted:
        if wanted not in labels:
            raise EvalError(f"dataset label {wanted!r} is in none of the eval JSONs (have: {', '.join(labels)})")
        return wanted
    hits = [lab for lab in labels if _writer_meta(table[lab]).get(meta_key) == meta_value]
    hits += [lab for lab in labels if needle in lab.lower() and lab not in hits]
    return hits[0] if hits else None


def read_csv_rows(path: Path) -> list[dict[str, str]]:
    if not path.is_file():
        return []
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def checkpoint_counters(path: Path) -> dict[str, Any] | None:
    """``{"source", "step", "samples", "elapsed_s"}`` of a checkpoint, weights file or campaign snapshot; ``None``
    when the file is missing, unreadable or carries no counters."""
    import torch

    if not path.is_file():
        return None
    try:
        st = torch.load(path, map_location="cpu", weights_only=True)
    except Exception:  # noqa: BLE001  (an older checkpoint with extra pickled objects)
        return None
    if isinstance(st, dict) and "samples" in st:
        return {"source": str(path), "step": int(st["step"]), "samples": int(st["samples"]),
                "elapsed_s": float(st["elapsed_s"])}
    return None


def _training_state(run: Path, weights: Path | None) -> dict[str, Any]:
    """step / samples / elapsed_s from the shipped weights (preferred), the run's last.pt or a campaign folder's
    snapshot.pt, else metrics.csv."""
    from model.campaign import SNAPSHOT_FILE

    for p in ([weights] if weights else []) + [run / "last.pt", run / SNAPSHOT_FILE]:
        st = checkpoint_counters(p)
        if st:
            return st
    rows = read_csv_rows(run / "metrics.csv")
    if rows:
        r = rows[-1]
        return {"source": str(run / "metrics.csv"), "step": int(r["step"]), "samples": int(r["samples"]),
                "elapsed_s": float(r["elapsed_s"])}
    return {}


def hardware() -> dict[str, Any]:
    """The machine generating the card (the training machine when the card is generated where it trained)."""
    cpu = platform.processor() or platform.machine()
    flags = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name") and cpu in ("", platform.machine()):
                cpu = line.split(":", 1)[1].strip()
            if line.startswith("flags") and not flags:
                flags = line
    except OSError:
        pass
    mem_gb = None
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal"):
                mem_gb = round(int(line.split()[1]) / 1024 ** 2, 1)
    except OSError:
        pass
    try:
        import torch

        from model.fastpath import bf16_supported

        tv, bf16 = torch.__version__, bf16_supported()
        cuda = torch.cuda.get_device_name(0) if torch.cuda.is_available() else None
    except Exception:  # noqa: BLE001
        tv, bf16, cuda = None, None, None
    return {"cpu": cpu, "logical_cpus": os.cpu_count(), "memory_gb": mem_gb, "os": platform.platform(),
            "python": sys.version.split()[0], "torch": tv, "cpu_bf16": bf16, "amx": "amx_bf16" in flags,
            "cuda": cuda}


def _expand_maps(maps: Sequence[str]) -> list[str]:
    out = []
    for m in maps:
        p = Path(m)
        if p.is_dir():
            out += [str(q) for q in sorted(p.glob("*.tif"))]
        else:
            out.append(str(p))
    return out


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _fmt(v: float | None, fmt: str = "{:.1f}") -> str:
    return "—" if v is None else fmt.format(v)


# -- the card --------------------------------------------------------------------------------------------------------
def build_card(evals: Sequence[dict[str, Any]], train_run: str | Path, *, weights: str | Path | None = None,
               hard_set: str | None = None, real_set: str | None = None, curve_png: str | None = None,
               command: str | None = None, sections: Sequence[str] = ()) -> str:
    """The card's markdown; ``sections`` (markdown lines: the campaign sections, levers) follow the learning
    curve."""
    run = Path(train_run)
    cfg_path = run / "config.json"
    if not cfg_path.is_file():
        raise EvalError(f"{run}: no config.json (not a training run or campaign snapshot folder)")
    cfg = json.loads(cfg_path.read_text(encoding="utf-8"))
    weights_path = Path(weights) if weights else None
    table = entries(evals)
    labels = list(table)
    hard = _pick_set(table, hard_set, "hard", "profile", "hard")
    real = _pick_set(table, real_set, "seneca", "mode", "photos")
    if real == hard:
        real = None
    L: list[str] = []
    now = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    L += ["# OS-FPI model card", "",
          f"Generated by `{command or 'navsvc card'}` on {now} from the training run `{run}` and "
          f"{len(evals)} eval JSON(s); every number below is read from those files.", ""]

    # model
    arch = cfg.get("arch")
    L += ["## Model", ""]
    try:
        from model.registry import create_model, get_spec

        spec = get_spec(arch)
        n_params = sum(p.numel() for p in create_model(arch, **(cfg.get("model_kwargs") or {})).parameters())
        L.append(f"- architecture: `{arch}` — {spec.description}; {n_params / 1e6:.2f} M parameters; inputs UAV "
                 f"{spec.uav_size}², satellite {spec.sat_size}²" + (" (ours, not a published model)" if spec.ours
                                                                     else ""))
    except Exception as exc:  # noqa: BLE001
        L.append(f"- architecture: `{arch}` (not in this build's registry: {exc})")
    if weights_path and weights_path.is_file():
        L.append(f"- weights: `{weights_path}`, {weights_path.stat().st_size / 1e6:.1f} MB (fp16), sha256 "
                 f"`{_sha256(weights_path)[:16]}…`; load with `torch.load(weights_only=True)` "
                 "(`navsvc.localizers.osfpi.load_weights`)")
    elif weights_path:
        L.append(f"- weights: `{weights_path}` (**missing**)")
    L.append("")

    # data
    maps = _expand_maps(cfg.get("maps") or [])
    leaked = [m for m in maps if "/val/" in m.replace("\\", "/") or "seneca" in m.lower()
              or (cfg.get("val_map") and Path(m).name == Path(cfg["val_map"]).name)]
    L += ["## Data", "",
          f"Training maps ({len(maps)}, from `config.json` `maps` = {cfg.get('maps')}):", ""]
    L += [f"- `{m}`" for m in maps] or ["- (none recorded)"]
    L.append("")
    L.append(f"Held out: `{cfg.get('val_map')}` (learning curve only, never trained on) and the Seneca field "
             "(never trained on)." if not leaked else
             f"**WARNING: held-out data among the training maps: {', '.join(leaked)}**")
    try:
        from model.data.pairs import PairSampler

        defaults = {k: v.default for k, v in inspect.signature(PairSampler.__init__).parameters.items()
                    if v.default is not inspect.Parameter.empty}
        L.append("")
        L.append(f"Pairs are rendered on the fly from the maps at {cfg.get('m_per_px')} m/px (no files): UAV "
                 f"footprint {defaults.get('footprint_m')} m, satellite window side {defaults.get('sat_side_m')} m, "
                 f"target within ±{100 * defaults.get('max_offset_frac', 0):.1f} % of the window centre, shift "
                 f"profile `{cfg.get('profile')}` (the first {100 * cfg.get('mild_fraction', 0):.0f} % of training on "
                 "`mild`).")
    except Exception:  # noqa: BLE001
        pass
    L.append("")

    # recipe
    L += ["## Recipe", "", markdown_table(["field", "value"], [[f"`{k}`", f"`{json.dumps(v)}`"]
                                                               for k, v in cfg.items()]), ""]

    # hours and hardware
    st = _training_state(run, weights_path)
    hw = hardware()
    L += ["## Training time and hardware", ""]
    if st:
        sps = st["samples"] / st["elapsed_s"] if st["elapsed_s"] > 0 else None
        L.append(f"- {st['step']:,} steps, {st['samples']:,} pairs seen, {st['elapsed_s'] / 3600:.2f} h of training "
                 f"compute ({_fmt(sps, '{:.2f}')} pairs/s) — from `{st['source']}`")
    else:
        L.append("- no checkpoint or metrics found in the run folder")
    L.append(f"- torch threads (config): {cfg.get('threads')}")
    L.append(f"- machine generating this card: {hw['cpu']}, {hw['logical_cpus']} logical CPUs, "
             f"{_fmt(hw['memory_gb'])} GB RAM, {hw['os']}, Python {hw['python']}, torch {hw['torch']}, "
             f"CPU bf16 {'yes' if hw['cpu_bf16'] else 'no'} (AMX {'yes' if hw['amx'] else 'no'})"
             + (f", CUDA {hw['cuda']}" if hw["cuda"] else ", no CUDA GPU"))
    L.append("")

    # learning curve
    rows = read_csv_rows(run / "val.csv")
    L += ["## Learning curve", "",
          f"RDS on {cfg.get('val_pairs')} fixed held-out pairs from `{cfg.get('val_map')}` (`{cfg.get('profile')}` "
          f"profile, offset refinement on) against the reference points: always predicting the window centre "
          f"RDS {REF_ALWAYS_CENTRE_RDS}, a uniformly random pixel RDS {REF_UNIFORM_RANDOM_RDS}.", ""]
    if rows:
        idx = sorted(set([round(i * (len(rows) - 1) / 19) for i in range(20)] if len(rows) > 20
                         else range(len(rows))))
        best = max(rows, key=lambda r: float(r["rds"]))
        L.append(markdown_table(
            ["samples seen", "step", "hours", "RDS", "median m", "MA@10 %"],
            [[f"{int(rows[i]['samples']):,}", rows[i]["step"], f"{float(rows[i]['elapsed_s']) / 3600:.2f}",
              f"{float(rows[i]['rds']):.1f}", f"{float(rows[i]['median_m']):.1f}",
              f"{100 * float(rows[i]['ma10']):.0f}"] for i in idx]))
        last = rows[-1]
        L += ["", f"Best RDS {float(best['rds']):.1f} at {int(best['samples']):,} pairs; last {float(last['rds']):.1f}"
                  f" at {int(last['samples']):,} pairs ({float(last['rds']) - REF_ALWAYS_CENTRE_RDS:+.1f} vs "
                  "always-centre)."]
        if curve_png:
            L += ["", f"![learning curve]({curve_png})"]
    else:
        L.append("(no val.csv in the run folder)")
    L.append("")
    L += list(sections)

    # results
    L += ["## Results (`navsvc eval`)", "",
          "RDS ×100 (k = 10); MA@K = % of UAV-image/crop pairs within K m (haversine); a missing fix counts as RDS 0 "
          "and an infinite distance. `osfpi (offset)` is what `navsvc run` uses; `osfpi (no offset)` is the same "
          "forward pass without the offset head's refinement (Table 5 of the paper).", ""]
    ordered = [lab for lab in (hard, real) if lab] + [lab for lab in labels if lab not in (hard, real)]
    for lab in ordered:
        ds = table[lab]
        any_eval = next(iter(ds.values()))["eval"]
        tag = " — hard set" if lab == hard else " — real photos" if lab == real else ""
        wm = _writer_meta(ds)
        how = (f" Written by `navsvc dataset ul14` from `{wm.get('map')}` ({wm.get('mode')} UAV views"
               + (f", profile `{wm.get('profile')}`" if wm.get("mode") == "rendered" else "") + ")." if wm else "")
        L += [f"### {lab}{tag}", "",
              f"`{any_eval['dataset']}`: {any_eval['n_samples']} UAV images, {any_eval['n_pairs']} pairs.{how}", ""]
        L.append(markdown_table(["localizer"] + METRIC_HEADER + ["pairs/s"],
                                [[k] + metric_cells(e["metrics"]) + [_fmt(e["eval"].get("samples_per_s"), "{:.1f}")]
                                 for k, e in ds.items()]))
        scales = sorted({s["scale"] for e in ds.values() for s in e["per_scale"]})
        if len(scales) > 1:
            by = {k: {s["scale"]: s for s in e["per_scale"]} for k, e in ds.items()}
            L += ["", "RDS per scale (Fig. 6 style; scale = crop index, side in m):", ""]
            side = {s: next((by[k][s]["side_m"] for k in by if s in by[k]), None) for s in scales}
            L.append(markdown_table(["scale", "side m"] + list(ds),
                                    [[str(s), _fmt(side[s], "{:.0f}")] + [_fmt(by[k].get(s, {}).get("rds"))
                                                                         for k in ds] for s in scales]))
        L += ["", "Sources: " + ", ".join(sorted({f"`{e['eval']['_path']}`" for e in ds.values()})), ""]

    # goal / floor and the decision
    L += ["## Against the goal and the floor", ""]
    L += goal_lines(table, hard) + floor_lines(table, real)
    L += ["", "## Default localizer", ""]
    L += _decision_lines(table, hard)
    L += _loss_lines(table)
    L.append("")
    return "\n".join(L)


def default_localizer(table: dict[str, dict[str, dict[str, Any]]], hard: str | None) -> tuple[str | None, str]:
    """(name, reason): ``osfpi`` if its RDS beats every classical localizer's on the hard set, else the best
    classical one; ``None`` when the hard set lacks the entries to decide."""
    if not hard:
        return None, "no hard-profile eval to decide on"
    ds = table[hard]
    oe = osfpi_entry(ds)
    classical = _classical_entries(ds)
    missing = [c for c in CLASSICAL if c not in {e["localizer"] for _, e in classical}]
    if oe is None or missing:
        return None, f"the hard set lacks {', '.join((['osfpi'] if oe is None else []) + missing)}"
    o_rds = oe[1]["metrics"]["rds"]
    best_k, best_e = max(classical, key=lambda ke: ke[1]["metrics"]["rds"])
    b_rds = best_e["metrics"]["rds"]
    if o_rds > b_rds:
        return "osfpi", (f"on {hard}, `{oe[0]}` RDS {o_rds:.1f} beats the best classical localizer `{best_k}` "
                         f"(RDS {b_rds:.1f}) by {o_rds - b_rds:.1f} points")
    return best_e["localizer"], (f"on {hard}, `{oe[0]}` RDS {o_rds:.1f} does not beat `{best_k}` (RDS {b_rds:.1f}): "
                                 f"it is {b_rds - o_rds:.1f} points behind")


def _decision_lines(table, hard) -> list[str]:
    name, why = default_localizer(table, hard)
    if name is None:
        return [f"Undecided: {why}. The default of `navsvc replay/run` stays as it is."]
    from navsvc.config import LocalizerConfig

    actual = LocalizerConfig().name
    lines = [f"The rule (osfpi only if it beats both classical localizers on the hard set, else the better "
             f"classical one) picks **`{name}`** — {why}."]
    if actual == name:
        lines.append(f"The default of `navsvc replay/run` (`[localizer] name` in `navsvc/config.py`) is `{actual}`.")
    else:
        lines.append(f"The default of `navsvc replay/run` (`[localizer] name` in `navsvc/config.py`) is **`{actual}`**, "
                     "not the rule's pick; the Notes below say why.")
    return lines


def _loss_lines(table) -> list[str]:
    """Where osfpi (offset) loses to a classical localizer, by how much (RDS and MA@10)."""
    out = []
    for lab, ds in table.items():
        oe = osfpi_entry(ds)
        if oe is None:
            continue
        om = oe[1]["metrics"]
        for k, e in _classical_entries(ds):
            cm = e["metrics"]
            d_rds = (om["rds"] or 0) - (cm["rds"] or 0)
            d_ma = (om["ma"]["10"] or 0) - (cm["ma"]["10"] or 0)
            if d_rds < 0 or d_ma < 0:
                out.append(f"- {lab}: `{oe[0]}` vs `{k}`: RDS {d_rds:+.1f} points, MA@10 {d_ma:+.1f} points")
    if out:
        out = ["", "Where osfpi loses to a classical localizer:", ""] + out
    return out


def write_card(eval_paths: Sequence[str | Path], train_run: str | Path, out: str | Path, *,
               weights: str | Path | None = None, hard_set: str | None = None, real_set: str | None = None,
               notes: str | Path | None = None, campaigns: Sequence[str | Path] = (),
               levers: str | Path | None = None) -> Path:
    """Write the card to ``out`` and ``learning_curve.png`` beside it (and ``campaign_curve.png`` with
    ``campaigns``); returns the card's path."""
    from .campaign_card import campaign_lines, levers_lines
    from .plots import line_chart

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if weights is None:
        import model

        default = Path(model.__file__).resolve().parent / "weights" / "osfpi.pt"
        weights = default if default.is_file() else None
    rows = read_csv_rows(Path(train_run) / "val.csv")
    curve = None
    if rows:
        curve_path = out.parent / "learning_curve.png"
        line_chart({"val RDS": [(int(r["samples"]), float(r["rds"])) for r in rows]}, curve_path,
                   title=f"learning curve: {Path(train_run).name}", xlabel="pairs seen", ylabel="RDS",
                   ylim=(0, 100), hlines={f"centre {REF_ALWAYS_CENTRE_RDS}": REF_ALWAYS_CENTRE_RDS,
                                          f"random {REF_UNIFORM_RANDOM_RDS}": REF_UNIFORM_RANDOM_RDS})
        curve = curve_path.name
    cmd = ("navsvc card --evals " + " ".join(str(p) for p in eval_paths) + f" --train-run {train_run}"
           + "".join(f" --campaign {c}" for c in campaigns) + (f" --levers {levers}" if levers else "")
           + (f" --notes {notes}" if notes else "") + f" --out {out}")
    evals = load_evals(eval_paths)
    extra = campaign_lines(campaigns, out.parent, weights=weights) + (levers_lines(levers) if levers else [])
    text = build_card(evals, train_run, weights=weights, hard_set=hard_set, real_set=real_set,
                      curve_png=curve, command=cmd, sections=extra)
    if notes:
        text += "\n## Notes\n\n" + Path(notes).read_text(encoding="utf-8").strip() + "\n"
    out.write_text(text, encoding="utf-8")
    return out
