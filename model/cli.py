"""Command-line helpers of the model zoo.

``info_main`` implements ``navsvc model info --arch NAME [--json]``; ``table_main`` prints the README's
markdown table of every variant beside the paper's numbers. ``python -m model.cli {info,table} ...`` runs them
without the ``navsvc`` entry point. Importing this module (what :func:`register` needs) does not import torch:
the commands import :mod:`model.complexity` and the networks when they run.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from typing import TYPE_CHECKING, Any, Sequence

from model.errors import ModelError
from model.registry import ModelSpec, create_model, get_spec, list_models

if TYPE_CHECKING:
    from model.complexity import Complexity

logger = logging.getLogger(__name__)

LAYER_CONVENTION = ("conv/linear layers only (thop convention of the published tables: no attention products, "
                    "no functional correlation)")


def _info_dict(spec: ModelSpec, c: Complexity) -> dict[str, Any]:
    from model.complexity import COUNTED

    g = 1e9
    out: dict[str, Any] = {
        "arch": spec.name,
        "ours": spec.ours,
        "description": spec.description,
        "input": {"uav": [c.uav_size, c.uav_size], "sat": [c.sat_size, c.sat_size], "batch": 1},
        "params": {"total": c.params, **c.params_by_part},
        "params_m": round(c.params / 1e6, 4),
        "gmac": round(c.macs / g, 4),
        "gmac_by_part": {k: round(v / g, 4) for k, v in c.macs_by_part.items()},
        "gmac_layers": round(c.layer_macs / g, 4),
        "gmac_layers_by_part": {k: round(v / g, 4) for k, v in c.layer_macs_by_part.items()},
        "counted": {"gmac": COUNTED, "gmac_layers": LAYER_CONVENTION},
        "paper": None,
    }
    if spec.paper is not None:
        p = spec.paper
        out["paper"] = {
            "params_m": p.params_m, "gmac": p.gmac, "source": p.source,
            "params_rel_diff": round(c.params / 1e6 / p.params_m - 1.0, 5),
            "gmac_layers_rel_diff": round(c.layer_macs / g / p.gmac - 1.0, 5),
            "gmac_rel_diff": round(c.macs / g / p.gmac - 1.0, 5),
        }
    return out


def _info_text(d: dict[str, Any]) -> str:
    p = d["params"]
    paper = d["paper"]
    lines = [f"{d['arch']}{' (ours, not published)' if d['ours'] else ''}: {d['description']}",
             f"inputs: UAV {d['input']['uav'][0]}x{d['input']['uav'][1]}, "
             f"satellite {d['input']['sat'][0]}x{d['input']['sat'][1]}, batch 1",
             f"parameters: {p['total']:,} ({d['params_m']:.3f} M)"
             + (f"   paper {paper['params_m']} M ({paper['params_rel_diff']:+.2%})" if paper else "")]
    lines += [f"  {k:<9} {v:>12,}" for k, v in p.items() if k != "total"]
    lines.append(f"GMac, {LAYER_CONVENTION}: {d['gmac_layers']:.3f}"
                 + (f"   paper {paper['gmac']} ({paper['gmac_layers_rel_diff']:+.2%})" if paper else ""))
    lines += [f"  {k:<9} {v:>9.3f}" for k, v in d["gmac_layers_by_part"].items()]
    lines.append(f"GMac, all matrix products (attention and correlation included): {d['gmac']:.3f}"
                 + (f"   ({paper['gmac_rel_diff']:+.2%} vs paper)" if paper else ""))
    lines += [f"  {k:<9} {v:>9.3f}" for k, v in d["gmac_by_part"].items()]
    lines.append(f"counted: {d['counted']['gmac']}")
    return "\n".join(lines)


def info(arch: str, uav_size: int | None = None, sat_size: int | None = None) -> dict[str, Any]:
    """Measure variant ``arch`` at its (or the given) input sizes; returns the JSON-able info dict."""
    from model.complexity import measure

    spec = get_spec(arch)
    net = create_model(arch)
    return _info_dict(spec, measure(net, uav_size, sat_size))


def _info_parser(ap: argparse.ArgumentParser) -> argparse.ArgumentParser:
    ap.add_argument("--arch", required=True, help="variant, e.g. osfpi or osfpi_s (navsvc model table lists them; "
                                                  "listing them here would import torch for --help)")
    ap.add_argument("--json", action="store_true", help="print JSON")
    ap.add_argument("--uav-size", type=int, default=None, help="UAV image side in pixels (default: the variant's)")
    ap.add_argument("--sat-size", type=int, default=None, help="satellite window side (default: the variant's)")
    ap.set_defaults(func=_info)
    return ap


def _info(args: argparse.Namespace) -> int:
    d = info(args.arch, args.uav_size, args.sat_size)
    print(json.dumps(d, indent=2) if args.json else _info_text(d))
    return 0


INFO_HELP = "parameters and GMac of one variant"
INFO_DESCRIPTION = ("Parameters (total, per part) and GMac of a model variant, measured on a real forward pass at "
                    "the variant's input sizes.")


def info_main(argv: Sequence[str]) -> int:
    """``model info --arch NAME [--json] [--uav-size N] [--sat-size N]``; returns the exit status."""
    return _run(_info_parser(argparse.ArgumentParser(prog="navsvc model info", description=INFO_DESCRIPTION)),
                argv)


def markdown_table(archs: Sequence[str] | None = None) -> str:
    """Markdown table of every variant: measured params and GMac beside the paper's numbers."""
    from model.complexity import COUNTED, measure

    rows = ["| variant | inputs (UAV/sat) | params (M) | paper params (M) | GMac conv/linear | paper GMac "
            "| GMac all matmuls |", "|---|---|---|---|---|---|---|"]
    names = list(archs) if archs else sorted(list_models(), key=lambda n: get_spec(n).ours)
    for arch in names:
        spec = get_spec(arch)
        d = _info_dict(spec, measure(create_model(arch)))
        paper = d["paper"]
        name = f"`{arch}`" + (" (ours)" if spec.ours else "")
        rows.append(
            f"| {name} | {d['input']['uav'][0]}/{d['input']['sat'][0]} | {d['params_m']:.2f} | "
            f"{paper['params_m'] if paper else '—'} | {d['gmac_layers']:.2f} | {paper['gmac'] if paper else '—'} "
            f"| {d['gmac']:.2f} |")
    rows.append("")
    rows.append(f"GMac conv/linear: {LAYER_CONVENTION}. GMac all matmuls: {COUNTED}. "
                "Generated by `python -m model.cli table`.")
    return "\n".join(rows)


def _table_parser(ap: argparse.ArgumentParser) -> argparse.ArgumentParser:
    ap.add_argument("--arch", action="append", default=None, help="restrict to these variants (repeatable)")
    ap.set_defaults(func=lambda args: print(markdown_table(args.arch)) or 0)
    return ap


TABLE_HELP = "markdown table of every variant's params and GMac beside the paper's"


def table_main(argv: Sequence[str]) -> int:
    """``model table [--arch NAME ...]``: print the markdown table; returns the exit status."""
    return _run(_table_parser(argparse.ArgumentParser(prog="navsvc model table", description=TABLE_HELP)), argv)


EXPORT_HELP = "export trained weights as TorchScript or ONNX (checked after writing)"


def _export_parser(ap: argparse.ArgumentParser) -> argparse.ArgumentParser:
    from pathlib import Path

    default = Path(__file__).resolve().parent / "weights" / "osfpi.pt"
    ap.add_argument("--format", required=True, choices=("torchscript", "onnx"))  # model.export.FORMATS (imports torch)
    ap.add_argument("--out", required=True, help="output file (.pt / .onnx)")
    ap.add_argument("--weights", default=str(default), help="weights file (default: the shipped osfpi.pt)")
    ap.add_argument("--arch", help="override the architecture recorded in the weights")
    ap.set_defaults(func=_export)
    return ap


def _export(args: argparse.Namespace) -> int:
    from model.checkpoint import load_network
    from model.export import export

    net, meta = load_network(args.weights, args.arch)
    path = export(net, args.format, args.out)
    print(f"{args.format}: {path} ({meta['arch']}, inputs {net.uav_size}/{net.sat_size}, "
          f"{path.stat().st_size / 2**20:.1f} MB; checked against PyTorch)")
    return 0


def export_main(argv: Sequence[str]) -> int:
    """``model export --format onnx|torchscript --out FILE [--weights W] [--arch A]``; returns the exit status."""
    return _run(_export_parser(argparse.ArgumentParser(prog="navsvc model export", description=EXPORT_HELP)), argv)


def _run(ap: argparse.ArgumentParser, argv: Sequence[str]) -> int:
    """Parse ``argv`` with ``ap`` and run its command; a :class:`ModelError` is one ``navsvc: error:`` line, 2."""
    args = ap.parse_args(list(argv))
    try:
        return int(args.func(args) or 0)
    except ModelError as exc:
        print(f"navsvc: error: {exc}", file=sys.stderr)
        return 2


def _add_actions(sub: argparse._SubParsersAction) -> None:
    _info_parser(sub.add_parser("info", help=INFO_HELP, description=INFO_DESCRIPTION))
    _table_parser(sub.add_parser("table", help=TABLE_HELP, description=TABLE_HELP))
    _export_parser(sub.add_parser("export", help=EXPORT_HELP, description=EXPORT_HELP))


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m model.cli {info,table,export} ...``."""
    ap = argparse.ArgumentParser(prog="python -m model.cli", description="the model zoo")
    _add_actions(ap.add_subparsers(dest="action", required=True, metavar="ACTION"))
    try:
        return _run(ap, sys.argv[1:] if argv is None else argv)
    except SystemExit as exc:  # argparse: usage errors exit 2, --help 0
        return int(exc.code or 0)


def register(sub: argparse._SubParsersAction) -> tuple[type[Exception], ...]:
    """Add ``navsvc model {info,table,export} ...`` (the ``navsvc.commands`` entry point)."""
    p = sub.add_parser("model", help="the model zoo: parameter and MAC counts (info, table), export",
                       description="The OS-FPI model zoo. ACTION: info (one variant's params and GMac), table "
                                   "(every variant beside the paper), export (TorchScript / ONNX); "
                                   "navsvc model ACTION --help for its options.")
    _add_actions(p.add_subparsers(dest="action", required=True, metavar="ACTION"))
    return (ModelError,)


if __name__ == "__main__":
    sys.exit(main())
