"""``navsvc eval`` and ``navsvc card`` (registered through the ``navsvc.commands`` entry point ``eval``)."""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path
from typing import Any

from model.errors import ModelError

from ..errors import NavsvcError
from ..localizers import available_localizers, create_localizer
from .errors import EvalError

log = logging.getLogger(__name__)


def register(sub: argparse._SubParsersAction) -> tuple[type[Exception], ...]:
    p = sub.add_parser("eval", help="evaluate a localizer on a UL14-layout test set (RDS, MA@K per scale)")
    p.add_argument("dataset", help="UL14-layout folder (its test/ split is read)")
    p.add_argument("--localizer", default="osfpi", choices=available_localizers())
    p.add_argument("--weights", help="osfpi: weights file (default: the shipped model/weights/osfpi.pt)")
    p.add_argument("--arch", help="osfpi: override the architecture recorded in the weights")
    p.add_argument("--no-offset", action="store_true",
                   help="osfpi: primary result without the offset refinement (both are always computed)")
    p.add_argument("--threads", type=int, help="osfpi: torch CPU threads")
    p.add_argument("--option", action="append", default=[], metavar="KEY=VALUE",
                   help="any localizer option (VALUE parsed as JSON when it parses), repeatable")
    p.add_argument("--uav-footprint-m", type=float,
                   help="UAV image ground side in metres when the dataset does not record it (ncc, sift need it)")
    p.add_argument("--limit", type=int, help="only the first N UAV images (all their scales)")
    p.add_argument("--name", help="dataset label in the report and the model card (default: the folder name)")
    p.add_argument("--out", help="output folder (default: reports/eval/<name>-<localizer>)")
    p.set_defaults(func=_eval)

    c = sub.add_parser("card", help="generate the model card (MODEL_CARD.md) from eval JSONs and a training run")
    c.add_argument("--evals", nargs="+", required=True, help="eval.json files written by navsvc eval")
    c.add_argument("--train-run", required=True, help="training run folder (config.json, val.csv, last.pt) or a "
                   "campaign snapshot folder (snapshot.pt instead of last.pt)")
    c.add_argument("--campaign", action="append", default=[], metavar="DIR",
                   help="campaign snapshot folder (snapshot.pt, val.csv, stretches.csv, optional NOTE.md): a "
                   "'Training campaign' section each and one campaign_curve.png beside the card; repeatable")
    c.add_argument("--levers", help="a human-written markdown file included verbatim as the 'Levers tried' section")
    c.add_argument("--weights", help="the shipped weights file (default: model/weights/osfpi.pt when present)")
    c.add_argument("--hard-set", help="dataset label of the hard-profile set (default: the set written with "
                   "--profile hard, else the label containing 'hard')")
    c.add_argument("--real-set", help="dataset label of the real-photo set (default: the set written from photos, "
                   "else the label containing 'seneca')")
    c.add_argument("--notes", help="a markdown file appended as the card's Notes section (the human 'why')")
    c.add_argument("--out", default="model/weights/MODEL_CARD.md", help="card path")
    c.set_defaults(func=_card)
    return (EvalError, ModelError, NavsvcError)


def _parse_options(items: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise EvalError(f"--option wants KEY=VALUE, got {item!r}")
        try:
            out[key.replace("-", "_")] = json.loads(value)
        except ValueError:
            out[key.replace("-", "_")] = value
    return out


def localizer_options(args: argparse.Namespace) -> dict[str, Any]:
    opts = _parse_options(args.option)
    osfpi_only = {"weights": args.weights, "arch": args.arch, "threads": args.threads}
    if args.localizer == "osfpi":
        opts.update({k: v for k, v in osfpi_only.items() if v is not None})
        if args.no_offset:
            opts["use_offset"] = False
    else:
        given = [f"--{k}" for k, v in osfpi_only.items() if v is not None] + (["--no-offset"] if args.no_offset else [])
        if given:
            raise EvalError(f"{', '.join(given)}: only for --localizer osfpi")
    return opts


def _eval(args: argparse.Namespace) -> int:
    from .plots import per_scale_plots
    from .report import format_result
    from .ul14_eval import evaluate_ul14, write_records

    opts = localizer_options(args)
    loc = create_localizer(args.localizer, **opts)
    root = Path(args.dataset)
    if not root.is_dir():
        raise EvalError(f"{root}: dataset folder does not exist")
    name = args.name or root.resolve().name
    with loc:
        res, run = evaluate_ul14(root, loc, uav_footprint_m=args.uav_footprint_m, limit=args.limit, name=name,
                                 options=opts, progress=True)
    print(format_result(res))
    out = Path(args.out) if args.out else Path("reports") / "eval" / f"{name}-{args.localizer}"
    out.mkdir(parents=True, exist_ok=True)
    (out / "eval.json").write_text(json.dumps(res, indent=2) + "\n", encoding="utf-8")
    write_records(run, out / "pairs.csv")
    plots = per_scale_plots(res, out)
    print(f"wrote {out / 'eval.json'}, {out / 'pairs.csv'}, " + ", ".join(str(p) for p in plots))
    return 0


def _card(args: argparse.Namespace) -> int:
    from .card import write_card

    path = write_card(args.evals, args.train_run, args.out, weights=args.weights, hard_set=args.hard_set,
                      real_set=args.real_set, notes=args.notes, campaigns=args.campaign, levers=args.levers)
    print(f"wrote {path}")
    return 0
