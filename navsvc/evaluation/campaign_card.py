"""The training-campaign sections of the model card (``navsvc card --campaign DIR ... --levers FILE``).

A campaign folder is the committed snapshot of :mod:`model.campaign`: ``snapshot.pt`` (counters), ``config.json``
(arch, validation set, planned steps), ``val.csv`` (the learning curve across every stretch), ``stretches.csv``
(one row per stretch: machine, precision, threads, throughput) and, optionally, ``NOTE.md`` (the human "why", e.g.
why it has not trained yet). Each folder becomes a section "Training campaign: <arch>"; the curves of all folders
go to one PNG beside the card (:data:`CURVE_PNG`): one line per campaign, the marker shape giving the machine kind
of each point's stretch, dashed marks where a stretch starts. ``--levers`` adds a human-written markdown file,
verbatim, as "Levers tried".

A val.csv row at step ``s`` belongs to the stretch with ``start_step < s <= end_step`` (the step-0 row to the
stretch starting at 0): validation runs after the step that reaches ``s``.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import logging
import re
import statistics
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

from .card import REF_ALWAYS_CENTRE_RDS, REF_UNIFORM_RANDOM_RDS, checkpoint_counters, read_csv_rows
from .report import markdown_table
from .ul14_eval import EvalError

log = logging.getLogger(__name__)

CURVE_PNG = "campaign_curve.png"
MAX_CURVE_ROWS = 25
_STRETCH_INTS = ("stretch", "threads", "start_step", "end_step", "start_samples", "end_samples")
_STRETCH_FLOATS = ("train_s", "samples_per_s")
_VAL_FIELDS = ("step", "samples", "elapsed_s", "rds", "median_m", "ma10")
_STRETCH_HEADER = ["stretch", "dates (UTC)", "machine", "precision", "threads", "pairs in stretch", "samples/s",
                   "pairs seen at end", "resumed from"]


@dataclass(frozen=True)
class Campaign:
    """One campaign folder, read: ``counters`` are snapshot.pt's step / samples / elapsed_s (empty without one)."""

    folder: Path
    arch: str
    config: dict[str, Any]
    counters: dict[str, Any]
    stretches: list[dict[str, Any]]
    curve: list[dict[str, float]]
    note: str | None

    @property
    def trained(self) -> bool:
        return self.counters.get("samples", 0) > 0 or any(r["samples"] > 0 for r in self.curve)


def _numbers(path: Path, rows: list[dict[str, str]], ints: Sequence[str], floats: Sequence[str],
             texts: Sequence[str] = ()) -> list[dict]:
    missing = [k for k in (*ints, *floats, *texts) if rows and k not in rows[0]]
    if missing:
        raise EvalError(f"{path}: no column {', '.join(missing)}")
    out = []
    for i, row in enumerate(rows, start=2):  # line 1 is the header
        r: dict[str, Any] = dict(row)
        for key in (*ints, *floats):
            try:
                v = float(row[key])
            except (KeyError, TypeError, ValueError):
                raise EvalError(f"{path}: line {i}: {key}={row.get(key)!r} is not a number") from None
            r[key] = int(v) if key in ints else v
        out.append(r)
    return out


def load_campaign(folder: str | Path) -> Campaign:
    """Read a campaign folder; :class:`EvalError` if it is no folder or holds neither config.json nor snapshot.pt."""
    from model.campaign import SNAPSHOT_FILE, read_snapshot, read_stretches
    from model.errors import CheckpointError

    folder = Path(folder)
    if not folder.is_dir():
        raise EvalError(f"--campaign {folder}: not a folder")
    cfg: dict[str, Any] = {}
    if (folder / "config.json").is_file():
        try:
            cfg = json.loads((folder / "config.json").read_text(encoding="utf-8"))
        except ValueError as exc:
            raise EvalError(f"{folder / 'config.json'}: not JSON: {exc}") from exc
    counters: dict[str, Any] = {}
    snap_arch = None
    if (folder / SNAPSHOT_FILE).is_file():
        try:
            snap = read_snapshot(folder / SNAPSHOT_FILE)
        except CheckpointError as exc:
            raise EvalError(str(exc)) from exc
        counters = {"step": int(snap["step"]), "samples": int(snap["samples"]), "elapsed_s": float(snap["elapsed_s"])}
        snap_arch = snap["arch"]
    arch = cfg.get("arch") or snap_arch
    if not arch:
        raise EvalError(f"--campaign {folder}: neither config.json nor {SNAPSHOT_FILE} (not a campaign folder)")
    if snap_arch and snap_arch != arch:
        raise EvalError(f"{folder}: {SNAPSHOT_FILE} is arch {snap_arch!r}, config.json says {arch!r}")
    stretches = _numbers(folder / "stretches.csv", read_stretches(folder / "stretches.csv"), _STRETCH_INTS,
                         _STRETCH_FLOATS, ("started_utc", "ended_utc", "machine", "precision", "resumed_from"))
    curve = _numbers(folder / "val.csv", read_csv_rows(folder / "val.csv"), ("step", "samples"), _VAL_FIELDS[2:])
    note = (folder / "NOTE.md").read_text(encoding="utf-8").strip() if (folder / "NOTE.md").is_file() else None
    return Campaign(folder, arch, cfg, counters, stretches, curve, note)


def stretch_of(step: int, stretches: Sequence[dict[str, Any]]) -> dict[str, Any] | None:
    """The stretch a val.csv row at ``step`` belongs to (see the module docstring), ``None`` if no stretch has it."""
    for s in stretches:
        if s["start_step"] < step <= s["end_step"]:
            return s
    return next((s for s in stretches if s["start_step"] == step), None)


def short_machine(machine: str) -> str:
    """``Intel(R) Xeon(R) Processor, 2 CPUs`` -> ``Xeon 2c``; a CUDA device keeps its model (``H100 80GB``)."""
    s = re.sub(r"\((R|TM)\)", "", machine, flags=re.I)
    s = re.sub(r"\b(Intel|AMD|NVIDIA|Processor|Platinum|Gold|Silver|Bronze|CPU @ [\d.]+GHz|\d+-Core|"
               r"with Radeon Graphics)\b", "", s)
    s = re.sub(r",?\s*(\d+) CPUs", r" \1c", s)
    return re.sub(r"\s+", " ", s.replace(",", " ")).strip() or machine


def machine_kind(stretch: dict[str, Any]) -> str:
    """Machine, precision and threads of a stretch, short: ``Xeon 2c bf16 1t``."""
    return f"{short_machine(stretch['machine'])} {stretch['precision']} {stretch['threads']}t"


def _count(n: int, word: str, plural: str = "s") -> str:
    return f"{n} {word}{'' if n == 1 else plural}"


def _span(start: str, end: str) -> str:
    a, b = (x.replace("T", " ").rstrip("Z")[:16] for x in (start, end))
    if a == b or not b:
        return a
    return f"{a} – {b[11:]}" if a[:10] == b[:10] and len(a) > 10 else f"{a} – {b}"


def _thin(n: int, must: set[int], limit: int = MAX_CURVE_ROWS) -> list[int]:
    """At most ~``limit`` row indices out of ``n``: ``must`` (when it leaves room) plus an even spread."""
    if n <= limit:
        return list(range(n))
    keep = set(must) if len(must) <= limit // 2 else {0, n - 1}
    k = limit - len(keep)
    keep.update(round(i * (n - 1) / max(1, k - 1)) for i in range(k))
    return sorted(keep)


def _stretch_rows(c: Campaign) -> list[list[str]]:
    return [[str(s["stretch"]), _span(s["started_utc"], s["ended_utc"]),
             s["machine"] + "".join(f"; {v}" for v in (s.get("cpu_capability"), s.get("device")) if v and v != "cpu"),
             s["precision"], str(s["threads"]), f"{s['end_samples'] - s['start_samples']:,}",
             f"{s['samples_per_s']:.2f}", f"{s['end_samples']:,}", s["resumed_from"] or "—"] for s in c.stretches]


def _kind_rows(c: Campaign) -> list[list[str]]:
    kinds: dict[str, list[dict[str, Any]]] = {}
    for s in c.stretches:
        kinds.setdefault(machine_kind(s), []).append(s)
    return [[k, str(len(ss)), f"{sum(s['end_samples'] - s['start_samples'] for s in ss):,}",
             f"{sum(s['train_s'] for s in ss) / 3600:.2f}", f"{statistics.median(s['samples_per_s'] for s in ss):.2f}"]
            for k, ss in kinds.items()]


def _curve_lines(c: Campaign) -> list[str]:
    rows = c.curve
    best = max(range(len(rows)), key=lambda i: rows[i]["rds"])
    ends = {max((i for i, r in enumerate(rows) if stretch_of(r["step"], c.stretches) is s), default=0)
            for s in c.stretches}
    table = []
    for i in _thin(len(rows), {0, len(rows) - 1, best} | ends):
        r = rows[i]
        s = stretch_of(r["step"], c.stretches)
        rds = f"{r['rds']:.1f}"
        table.append([f"{r['samples']:,}", str(r["step"]), f"{r['elapsed_s'] / 3600:.2f}",
                      f"**{rds}**" if i == best else rds, f"{r['median_m']:.1f}", f"{100 * r['ma10']:.0f}",
                      f"{s['stretch']} · {machine_kind(s)}" if s else "— (no stretch covers this step)"])
    b, last = rows[best], rows[-1]
    where = stretch_of(b["step"], c.stretches)
    return [markdown_table(["pairs seen", "step", "hours", "RDS", "median m", "MA@10 %", "stretch · machine"],
                           table), "",
            f"- best RDS **{b['rds']:.1f}** at {b['samples']:,} pairs"
            + (f" (stretch {where['stretch']})" if where else "")
            + f"; last RDS **{last['rds']:.1f}** at {last['samples']:,} pairs; first {rows[0]['rds']:.1f} at "
              f"{rows[0]['samples']:,} pairs",
            f"- against the reference points: last {last['rds'] - REF_ALWAYS_CENTRE_RDS:+.1f} vs always-centre (RDS "
            f"{REF_ALWAYS_CENTRE_RDS}), {last['rds'] - REF_UNIFORM_RANDOM_RDS:+.1f} vs uniform random (RDS "
            f"{REF_UNIFORM_RANDOM_RDS}); best {b['rds'] - REF_ALWAYS_CENTRE_RDS:+.1f} / "
            f"{b['rds'] - REF_UNIFORM_RANDOM_RDS:+.1f}"]


def _totals_lines(c: Campaign, weights: Path | None) -> list[str]:
    cfg, n = c.config, c.counters
    src = c.folder / "snapshot.pt"
    if not n and c.stretches:
        last = c.stretches[-1]
        n = {"step": last["end_step"], "samples": last["end_samples"],
             "elapsed_s": sum(s["train_s"] for s in c.stretches)}
        src = c.folder / "stretches.csv"
    out = [f"- pairs seen: **{n['samples']:,}** ({n['step']:,} steps"
           + (f" of {cfg['steps']:,} planned, {100 * n['step'] / cfg['steps']:.0f} %" if cfg.get("steps")
              and not cfg.get("minutes") else "") + f"), {n['elapsed_s'] / 3600:.2f} h of training compute — "
           f"from `{src}`"]
    kinds = {machine_kind(s) for s in c.stretches}
    hours = sum(s["train_s"] for s in c.stretches) / 3600
    out.append(f"- {_count(len(c.stretches), 'stretch', 'es')} on {_count(len(kinds), 'machine kind')}, "
               f"{hours:.2f} h in stretches.csv"
               + ("" if abs(hours - n["elapsed_s"] / 3600) < 0.01 else
                  f" (the snapshot counts {n['elapsed_s'] / 3600:.2f} h: stretches.csv does not cover all of it)"))
    shipped = checkpoint_counters(weights) if weights else None
    if shipped and c.counters:
        same = (shipped["step"], shipped["samples"]) == (c.counters["step"], c.counters["samples"])
        out.append(f"- the shipped weights `{weights}` (step {shipped['step']:,}, {shipped['samples']:,} pairs) "
                   + ("are this snapshot's state" if same else "are not this snapshot's state"))
    return out


def campaign_section(c: Campaign, *, curve_png: str | None = None, weights: Path | None = None) -> list[str]:
    """Markdown lines of one "Training campaign: <arch>" section."""
    L = [f"## Training campaign: {c.arch}" + ("" if c.folder.name == c.arch else f" (`{c.folder.name}`)"), ""]
    if not c.trained:
        L += [f"**Not trained yet**: `{c.folder}` holds no {'snapshot.pt' if not c.counters else 'trained snapshot'}"
              f" and no learning-curve rows past 0 pairs (arch `{c.arch}` from "
              f"{'config.json' if c.config else 'snapshot.pt'}).", ""]
        L += ([f"Reason, from `{c.folder / 'NOTE.md'}` (verbatim):", "", c.note, ""] if c.note
              else ["No `NOTE.md` in the folder gives the reason.", ""])
        if c.stretches:
            L += [markdown_table(_STRETCH_HEADER, _stretch_rows(c)), ""]
        return L
    cfg = c.config
    L += [f"Read from the committed snapshot folder `{c.folder}` (run directory `{cfg.get('out_dir')}`, outside the "
          "work tree); each stretch is one training session, possibly on another machine.", ""]
    L += ["Stretches (`stretches.csv`):", ""]
    L += [markdown_table(_STRETCH_HEADER, _stretch_rows(c)) if c.stretches else "(no stretches.csv rows)", ""]
    L += ["Totals:", ""] + _totals_lines(c, weights) + [""]
    if c.stretches:
        L += [markdown_table(["machine kind", "stretches", "pairs", "hours", "samples/s (median)"], _kind_rows(c)),
              ""]
    if c.curve:
        L += [f"Learning curve (`val.csv`, {len(c.curve)} points, at most {MAX_CURVE_ROWS} shown; best in bold): RDS "
              f"on {cfg.get('val_pairs')} fixed held-out pairs from `{cfg.get('val_map')}` "
              f"(`{cfg.get('val_profile') or cfg.get('profile')}` profile).", ""]
        L += _curve_lines(c) + [""]
    else:
        L += ["(no val.csv rows)", ""]
    if curve_png:
        L += [f"![training campaigns: RDS vs pairs seen]({curve_png})", ""]
    if c.note:
        L += [f"Note, from `{c.folder / 'NOTE.md'}` (verbatim):", "", c.note, ""]
    return L



def campaign_chart(campaigns: Sequence[Campaign], path: str | Path) -> Path | None:
    """One PNG of RDS vs pairs seen for every campaign with curve rows; ``None`` when none has any."""
    from .plots import MARKERS, line_chart

    drawn = [c for c in campaigns if c.curve]
    if not drawn:
        return None
    kinds: dict[str, int] = {}
    series, markers, vlines = {}, {}, []
    archs = [c.arch for c in drawn]
    for i, c in enumerate(drawn):
        label = c.arch if archs.count(c.arch) == 1 else f"{c.arch} ({c.folder.name})"
        series[label] = [(r["samples"], r["rds"]) for r in c.curve]
        shapes = []
        for r in c.curve:
            s = stretch_of(r["step"], c.stretches)
            shapes.append(kinds.setdefault(machine_kind(s) if s else "no stretch", len(kinds)) % len(MARKERS))
        markers[label] = shapes
        vlines += [(s["start_samples"], f"s{s['stretch']}", i) for s in c.stretches[1:]]
    return line_chart(series, path, xlabel="pairs seen", ylabel="RDS", ylim=(0, 100), markers=markers,
                      marker_legend={k: v % len(MARKERS) for k, v in kinds.items()}, vlines=vlines,
                      hlines={f"centre {REF_ALWAYS_CENTRE_RDS}": REF_ALWAYS_CENTRE_RDS,
                              f"random {REF_UNIFORM_RANDOM_RDS}": REF_UNIFORM_RANDOM_RDS},
                      title="training campaigns: held-out RDS (marker = machine kind, dashed = stretch start)")


def campaign_lines(folders: Sequence[str | Path], out_dir: str | Path, *,
                   weights: str | Path | None = None) -> list[str]:
    """The markdown lines of every campaign section; writes :data:`CURVE_PNG` into ``out_dir`` when a campaign has
    curve rows (linked from the first such section)."""
    campaigns = [load_campaign(f) for f in folders]
    png = campaign_chart(campaigns, Path(out_dir) / CURVE_PNG) if campaigns else None
    if png:
        log.info("campaign curve: %s", png)
    first = next((c for c in campaigns if c.curve and c.trained), None)
    out: list[str] = []
    for c in campaigns:
        out += campaign_section(c, curve_png=png.name if png and c is first else None,
                                weights=Path(weights) if weights else None)
    if png and first is None:
        out += [f"![training campaigns: RDS vs pairs seen]({png.name})", ""]
    return out


def levers_lines(path: str | Path) -> list[str]:
    """The "Levers tried" section: ``path`` verbatim, after a line saying where it came from."""
    p = Path(path)
    try:
        raw = p.read_bytes()
        text = raw.decode("utf-8").strip()
    except (OSError, UnicodeDecodeError) as exc:
        raise EvalError(f"--levers {p}: cannot read it as UTF-8 text: {exc}") from exc
    mtime = _dt.datetime.fromtimestamp(p.stat().st_mtime, _dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    sha = hashlib.sha256(raw).hexdigest()[:12]
    return ["## Levers tried", "",
            f"_Included verbatim from `{p}` (human-written, modified {mtime}, sha256 `{sha}…`): its numbers were "
            "measured and written down by people, not read from the files above._", "", text, ""]
