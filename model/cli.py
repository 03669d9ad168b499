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


def info_main(argv: Sequence[str]) -> int:
    """``model info --arch NAME [--json] [--uav-size N] [--sat-size N]``; returns the exit status."""
    ap = argparse.ArgumentParser(prog="navsvc model info",
                                 description="Parameters (total, per part) and GMac of a model variant, measured "
                                             "on a real forward pass at the variant's input sizes.")
    ap.add_argument("--arch", required=True, help=f"variant: {', '.join(list_models())}")
    ap.add_argument("--json", action="store_true", help="print JSON")
    ap.add_argument("--uav-size", type=int, default=None, help="UAV image side in pixels (default: the variant's)")
    ap.add_argument("--sat-size", type=int, default=None, help="satellite window side (default: the variant's)")
    args = ap.parse_args(list(argv))
    try:
        d = info(args.arch, args.uav_size, args.sat_size)
    except ModelError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(d, indent=2) if args.json else _info_text(d))
    return 0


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


def table_main(argv: Sequence[str]) -> int:
    """``model table [--arch NAME ...]``: print the markdown table; returns the exit status."""
    ap = argparse.ArgumentParser(prog="navsvc model table", description="Markdown table of params and GMac.")
    ap.add_argument("--arch", action="append", default=None, help="restrict to these variants (repeatable)")
    args = ap.parse_args(list(argv))
    try:
        print(markdown_table(args.arch))
    except ModelError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


def export_main(argv: Sequence[str]) -> int:
    """``model export --format onnx|torchscript --out FILE [--weights W] [--arch A]``; returns the exit status."""
    from pathlib import Path

    from model.checkpoint import load_network
    from model.export import FORMATS, export

    default = Path(__file__).resolve().parent / "weights" / "osfpi.pt"
    ap = argparse.ArgumentParser(prog="navsvc model export",
                                 description="Export trained weights as TorchScript or ONNX (checked after writing).")
    ap.add_argument("--format", required=True, choices=FORMATS)
    ap.add_argument("--out", required=True, help="output file (.pt / .onnx)")
    ap.add_argument("--weights", default=str(default), help="weights file (default: the shipped osfpi.pt)")
    ap.add_argument("--arch", help="override the architecture recorded in the weights")
    args = ap.parse_args(list(argv))
    try:
        net, meta = load_network(args.weights, args.arch)
        path = export(net, args.format, args.out)
    except ModelError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"{args.format}: {path} ({meta['arch']}, inputs {net.uav_size}/{net.sat_size}, "
          f"{path.stat().st_size / 2**20:.1f} MB; checked against PyTorch)")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m model.cli {info,table,export} ...``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    commands = {"info": info_main, "table": table_main, "export": export_main}
    if not argv or argv[0] not in commands:
        print("usage: python -m model.cli {info,table,export} [options]", file=sys.stderr)
        return 2
    return commands[argv[0]](argv[1:])


if __name__ == "__main__":
    sys.exit(main())


def register(sub: argparse._SubParsersAction) -> tuple[type[Exception], ...]:
    """Add ``navsvc model {info,table} ...`` (the ``navsvc.commands`` entry point)."""
    p = sub.add_parser("model", help="the model zoo: parameter and MAC counts (info, table), export")
    p.add_argument("action", choices=["info", "table", "export"])
    p.add_argument("args", nargs=argparse.REMAINDER)
    p.set_defaults(func=lambda a: {"info": info_main, "table": table_main, "export": export_main}[a.action](a.args))
    return (ModelError,)
