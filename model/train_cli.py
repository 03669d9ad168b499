"""``navsvc train``: train a zoo variant on rendered pairs (see :mod:`model.train`).

Registering the command imports nothing heavy: :mod:`model.train` (torch) is imported when it runs."""

from __future__ import annotations

import argparse
import dataclasses
import logging

from model.errors import ModelError

log = logging.getLogger(__name__)


def register(sub: argparse._SubParsersAction) -> tuple[type[Exception], ...]:
    p = sub.add_parser("train", help="train a model variant on pairs rendered from orthophotos")
    p.add_argument("--config", help="training config JSON (fields of model.train.TrainConfig)")
    p.add_argument("--arch", help="override: model variant")
    p.add_argument("--maps", nargs="+", help="override: training maps (files or folders of .tif)")
    p.add_argument("--val-map", help="override: held-out map for the learning curve")
    p.add_argument("--out", help="override: run folder")
    p.add_argument("--steps", type=int, help="train this many steps; replaces the config's schedule (its 'minutes' "
                                             "included); with --minutes: whichever ends first")
    p.add_argument("--minutes", type=float, help="train for this much training time (the cosine runs over it); "
                                                 "replaces the config's schedule; with --steps: whichever ends first")
    p.add_argument("--batch-size", type=int, help="override: batch size")
    p.add_argument("--init", help="ImageNet Twins-PCPVT-S weights (timm names) for the backbone")
    p.add_argument("--resume", nargs="?", const="last", choices=("last", "auto"),
                   help="continue: 'last' (the default when given bare) from RUN/last.pt; 'auto' from the newer of "
                        "RUN/last.pt and the config's committed snapshot (a new machine resumes from the snapshot)")
    p.add_argument("--stop-minutes", type=float, help="stop this process after this much training time")
    p.add_argument("--snapshot-only", action="store_true",
                   help="write the compact snapshot of the newest checkpoint (resume auto) and exit, no training")
    p.add_argument("--export", help="after training, write fp16 weights here")
    p.add_argument("--device", help="cpu or cuda (default: cuda when available)")
    p.set_defaults(func=_train)
    return (ModelError,)


def _train(args: argparse.Namespace) -> int:
    from model.train import Trainer, TrainConfig, export_weights
    from model.train_config import schedule_text, with_schedule

    cfg = TrainConfig.from_json(args.config) if args.config else TrainConfig()
    configured = schedule_text(cfg)
    over = {"arch": args.arch, "maps": tuple(args.maps) if args.maps else None, "val_map": args.val_map,
            "out_dir": args.out, "batch_size": args.batch_size, "stop_minutes": args.stop_minutes}
    cfg = with_schedule(dataclasses.replace(cfg, **{k: v for k, v in over.items() if v is not None}), args.steps,
                        args.minutes)
    cfg.validate()
    if args.steps is None and args.minutes is None:
        source = f"from {args.config or 'the defaults'}"
    else:
        source = f"from the command line, replacing {args.config or 'the defaults'}'s {configured}"
    print(f"schedule: {schedule_text(cfg)} ({source})"
          + (f"; this process stops after {cfg.stop_minutes:g} min" if cfg.stop_minutes else ""), flush=True)
    trainer = Trainer(cfg, device=args.device)
    if args.init:
        from model.checkpoint import load_twins_backbone, read_state_dict

        report = load_twins_backbone(trainer.model.backbone, read_state_dict(args.init))
        log.warning("loaded %s: %s", args.init, report)
    if args.snapshot_only:
        if not cfg.snapshot:
            raise ModelError("--snapshot-only needs a config with a 'snapshot' folder")
        trainer.resume_auto()
        print(f"snapshot: {trainer.write_snapshot()}")
        return 0
    last = trainer.run(resume=args.resume or False)

    print(f"checkpoint: {last}")
    if args.export:
        print(f"weights: {export_weights(last, args.export)}")
    return 0
