"""``navsvc dataset ul14``: write a UL14-layout dataset from an orthophoto (registered through the
``navsvc.commands`` entry point; :mod:`.ul14_writer`, which imports torch, loads when the command runs)."""

from __future__ import annotations

import argparse
import logging

from model.data.profiles import PROFILES
from model.errors import ModelError

log = logging.getLogger(__name__)


def register(sub: argparse._SubParsersAction) -> tuple[type[Exception], ...]:
    p = sub.add_parser("dataset", help="write evaluation / training datasets")
    dsub = p.add_subparsers(dest="dataset_command", required=True, metavar="FORMAT")
    u = dsub.add_parser("ul14", help="a UL14-layout test (or train) set from a georeferenced orthophoto",
                        description="UAV views rendered from the map (default) or real photos (--photos + --gps); "
                                    "satellite crops at 12 scales of 180-463 m, JSON from the georeference.")
    u.add_argument("--map", required=True, help="georeferenced orthophoto (GeoTIFF)")
    u.add_argument("--out", required=True, help="dataset root: <OUT>/<split>/... is written")
    u.add_argument("--photos", help="real-photo mode: folder of the photos")
    u.add_argument("--gps", help="real-photo mode: flight CSV (file, center_lat, center_lon, "
                                 "image_up_azimuth_deg, agl_m)")
    u.add_argument("--hfov-deg", type=float, help="camera horizontal field of view (default: camera.json beside "
                                                  "the CSV)")
    u.add_argument("--positions", type=int, help="UAV positions (rendered: default 200; photos: at most this many, "
                                                 "default all)")
    u.add_argument("--profile", default="hard", choices=sorted(PROFILES), help="shift profile of rendered views")
    u.add_argument("--split", default="test", choices=("test", "val", "train"))
    u.add_argument("--seed", type=int, default=0)
    u.add_argument("--place", help="place name of the folders (default: the map's file stem without '_')")
    u.add_argument("--uav-px", type=int, help="UAV image size (default: test 256, train 512)")
    u.add_argument("--sat-px", type=int, help="satellite crop size (default: test 768, train 1280)")
    u.add_argument("--scales-m", type=_scales, metavar="LO:HI|S1,S2,...",
                   help="satellite crop sides in metres: LO:HI for 12 evenly spaced (default UL14's 180:463), or a "
                        "list (e.g. a range that fits a small map)")
    u.add_argument("--min-valid-frac", type=float, default=0.0,
                   help="skip crops with less than this share of valid map pixels (logged, counted per scale in "
                        "navsvc_ul14_<split>.json; default 0: keep every crop, off-map parts padded)")
    u.add_argument("--overwrite", action="store_true", help="replace an existing <OUT>/<split> folder")
    u.set_defaults(func=_ul14)
    return (ModelError,)  # DatasetError is a NavsvcError, which navsvc.cli reports


def _scales(text: str) -> tuple[float, ...]:
    """``LO:HI`` (the 12 UL14-spaced sides between them) or ``S1,S2,...`` metres."""
    from .ul14_writer import ul14_scales_m

    try:
        if ":" in text:
            lo, hi = (float(v) for v in text.split(":"))
            if not 0 < lo < hi:
                raise ValueError
            return ul14_scales_m(lo=lo, hi=hi)
        sides = tuple(float(v) for v in text.split(","))
        if not all(0 < v < float("inf") for v in sides):
            raise ValueError
        return sides
    except ValueError:
        raise argparse.ArgumentTypeError(f"want LO:HI (0 < LO < HI) or a comma list of positive metres, got {text!r}") from None


def _ul14(args: argparse.Namespace) -> int:
    from .ul14_writer import generate_ul14

    n = args.positions if args.positions is not None else (None if args.photos else 200)
    s = generate_ul14(args.map, args.out, n_positions=n, profile=args.profile, photos_dir=args.photos,
                      gps_csv=args.gps, hfov_deg=args.hfov_deg, seed=args.seed, split=args.split,
                      uav_px=args.uav_px, sat_px=args.sat_px, place=args.place, scales_m=args.scales_m,
                      min_valid_frac=args.min_valid_frac, overwrite=args.overwrite)
    print(f"UL14 {args.split}: {s.written} folders x {s.crops_per_sample} satellite crops"
          + (f" ({s.skipped} off-map skipped)" if s.skipped else "")
          + (f" ({s.crops_skipped} crops under {args.min_valid_frac:g} valid skipped)" if s.crops_skipped else "")
          + f", {s.bytes_written / 1e6:.1f} MB in {s.seconds:.1f} s: {s.split_dir}")
    return 0
