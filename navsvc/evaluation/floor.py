"""The model card's checks against the goal and the floor, from the eval entries (:func:`.card.entries`).

- goal (the paper's UL14 level) on the hard set: RDS >= 76, MA@5 >= 44 %, MA@10 >= 72 %;
- floor, per held-out set that has both: the shipped ``osfpi`` (with the offset refinement, what ``navsvc run``
  uses) beats ``ncc`` in RDS, and on the real-photo set its median error is <= 10 m. Each line says how many pairs
  the comparison rests on, so a check on the first images of a set is not read as one on the whole set.
"""

from __future__ import annotations

from typing import Any

#: the paper's UL14 level (goal) and the floor of the OS-FPI campaign
GOAL = {"rds": 76.0, "ma5": 44.0, "ma10": 72.0}
FLOOR_REAL_MEDIAN_M = 10.0
FLOOR_BASELINE = "ncc"

Table = dict[str, dict[str, dict[str, Any]]]


def osfpi_entry(ds: dict[str, dict[str, Any]]) -> tuple[str, dict[str, Any]] | None:
    """The osfpi configuration ``navsvc run`` uses (with the offset refinement), else any osfpi column."""
    cands = [(k, e) for k, e in ds.items() if e["localizer"] == "osfpi"]
    for k, e in cands:
        if e["variant"] == "offset":
            return k, e
    return cands[0] if cands else None


def _fmt(v: float | None) -> str:
    return "–" if v is None else f"{v:.1f}"


def _met(ok: bool) -> str:
    return f"**{'met' if ok else 'not met'}**"


def goal_lines(table: Table, hard: str | None) -> list[str]:
    """One line: the paper's level on the hard set, met or not."""
    oe = osfpi_entry(table[hard]) if hard else None
    if oe is None:
        return ["- goal: osfpi not evaluated on a hard-profile dataset"]
    m = oe[1]["metrics"]
    checks = [("RDS", m["rds"], GOAL["rds"]), ("MA@5", m["ma"]["5"], GOAL["ma5"]),
              ("MA@10", m["ma"]["10"], GOAL["ma10"])]
    ok = all(v is not None and v >= g for _, v, g in checks)
    return [f"- goal (the paper's UL14 level) on {hard}: "
            + ", ".join(f"{n} {_fmt(v)} (≥ {g:g})" for n, v, g in checks) + f" — {_met(ok)}"]


def floor_lines(table: Table, real: str | None) -> list[str]:
    """Per dataset with both an osfpi and an ``ncc`` entry: RDS against ``ncc``; on ``real``: the median error."""
    out = []
    for lab, ds in table.items():
        oe = osfpi_entry(ds)
        base = next(((k, e) for k, e in ds.items() if e["localizer"] == FLOOR_BASELINE), None)
        if oe is None or base is None:
            continue
        o, b = oe[1]["metrics"]["rds"], base[1]["metrics"]["rds"]
        ok = o is not None and b is not None and o > b
        pairs = oe[1]["eval"].get("n_pairs")
        line = (f"- floor on {lab} ({pairs} pairs): `{oe[0]}` RDS {_fmt(o)} vs `{FLOOR_BASELINE}` {_fmt(b)} "
                f"({'+' if ok else ''}{_fmt(None if o is None or b is None else o - b)}) — {_met(ok)}")
        if lab == real:
            med = oe[1]["metrics"]["median_m"]
            ok_m = med is not None and med <= FLOOR_REAL_MEDIAN_M
            line += f"; median error {_fmt(med)} m (≤ {FLOOR_REAL_MEDIAN_M:g} m) — {_met(ok_m)}"
        out.append(line)
    missing = [lab for lab, ds in table.items() if osfpi_entry(ds) is None]
    if missing:
        out.append(f"- not checked (no osfpi eval): {', '.join(missing)}")
    if not out:
        out.append(f"- floor: no dataset has both an osfpi and a `{FLOOR_BASELINE}` eval")
    return out
