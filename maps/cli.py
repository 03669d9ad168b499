"""``navsvc map ...``: map preparation commands (registered through the ``navsvc.commands`` entry point).

- ``navsvc map info MAP [MAP ...] [--json]``: CRS, extent in metres and lat/lon, resolution, overviews, nodata,
  valid footprint, size (several maps: their VRT mosaic).
- ``navsvc map crop MAP --lat --lon --side-m --px OUT.png|OUT.tif [--rotation-deg]``: one window with its
  georeference (PNG + ``.pgw`` world file + ``.aux.xml`` CRS, or GeoTIFF).
- ``navsvc map build --out COG.tif (--inputs A.tif B.tif ... | --xyz DIR [--zoom Z] [--tms] |
  --ul14 TESTDIR --place NAME [--res-m M])``: a tiled COG with overviews.
- ``navsvc map overviews MAP``: add overviews (internal for GeoTIFF, else ``.ovr``).
"""

from __future__ import annotations

import argparse

from .errors import MapError


def register(sub: argparse._SubParsersAction) -> tuple[type[Exception], ...]:
    p = sub.add_parser("map", help="inspect, crop and build georeferenced maps")
    msub = p.add_subparsers(dest="map_command", required=True, metavar="MAP_COMMAND")

    i = msub.add_parser("info", help="CRS, extent, resolution, overviews, nodata and valid footprint of a map")
    i.add_argument("map", nargs="+", help="map file(s); several are shown as their VRT mosaic")
    i.add_argument("--json", action="store_true", help="print JSON")
    i.set_defaults(func=_info)

    c = msub.add_parser("crop", help="cut one georeferenced window (PNG + world file, or GeoTIFF)")
    c.add_argument("map", help="map file")
    c.add_argument("--lat", type=float, required=True, help="window centre latitude, WGS84 degrees")
    c.add_argument("--lon", type=float, required=True, help="window centre longitude, WGS84 degrees")
    c.add_argument("--side-m", type=float, required=True, help="window side on the ground, metres")
    c.add_argument("--px", type=int, required=True, help="window side in pixels")
    c.add_argument("--rotation-deg", type=float, default=0.0,
                   help="heading of the window's top edge, degrees clockwise from north (default 0: north-up)")
    c.add_argument("--resampling", choices=("bilinear", "nearest"), default="bilinear")
    c.add_argument("out", help="output .png (with .pgw world file) or .tif")
    c.set_defaults(func=_crop)

    b = msub.add_parser("build", help="build a tiled COG with overviews")
    b.add_argument("--out", required=True, help="output COG (.tif)")
    src = b.add_mutually_exclusive_group(required=True)
    src.add_argument("--inputs", nargs="+", help="georeferenced rasters in one CRS (later ones on top)")
    src.add_argument("--xyz", help="folder of XYZ tiles, <z>/<x>/<y>.jpg|png (EPSG:3857)")
    src.add_argument("--ul14", help="UL14 test folder (its satellite crops, placed by GPS_info.json)")
    b.add_argument("--zoom", type=int, help="XYZ zoom level (default: the deepest present)")
    b.add_argument("--tms", action="store_true", help="XYZ folder uses the TMS y axis (counted from the south)")
    b.add_argument("--place", help="UL14 place name (folder prefix before the first '_')")
    b.add_argument("--res-m", type=float, help="UL14 output resolution, m/px (default: the finest crop's)")
    b.add_argument("--compress", default="JPEG", help="COG compression (JPEG, DEFLATE, LZW, WEBP, NONE)")
    b.add_argument("--quality", type=int, default=90, help="JPEG/WEBP quality (default 90)")
    b.add_argument("--blocksize", type=int, default=128, help="tile size in pixels (default 128)")
    b.set_defaults(func=_build)

    o = msub.add_parser("overviews", help="add overviews to a map (internal for GeoTIFF, else .ovr)")
    o.add_argument("map", help="map file")
    o.add_argument("--factors", type=int, nargs="+", help="decimation factors (default 2, 4, ... to ~256 px)")
    o.add_argument("--resampling", default="average", help="overview resampling (default average)")
    o.set_defaults(func=_overviews)
    return (MapError,)


def _info(args: argparse.Namespace) -> int:
    from .mosaic import Mosaic

    with Mosaic(args.map if len(args.map) > 1 else args.map[0]) as mosaic:
        info = mosaic.info()
    print(info.to_json() if args.json else info.summary())
    return 0


def _crop(args: argparse.Namespace) -> int:
    from .export import write_window
    from .mosaic import Mosaic

    with Mosaic(args.map) as mosaic:
        win = mosaic.crop(args.lat, args.lon, args.side_m, args.px, resampling=args.resampling,
                          rotation_deg=args.rotation_deg)
    files = write_window(win, args.out)
    print(f"wrote {', '.join(str(f) for f in files)} ({win.size_px} px, {win.m_per_px:.4f} m/px, "
          f"{100 * win.valid_fraction:.1f} % valid)")
    return 0


def _build(args: argparse.Namespace) -> int:
    from . import build

    opts = dict(compress=args.compress, quality=args.quality, blocksize=args.blocksize)
    if args.inputs:
        out = build.build_from_inputs(args.inputs, args.out, **opts)
    elif args.xyz:
        out = build.build_from_xyz(args.xyz, args.out, zoom=args.zoom, tms=args.tms, **opts)
    else:
        if not args.place:
            raise MapError("--ul14 needs --place NAME")
        out = build.build_from_ul14(args.ul14, args.place, args.out, res_m=args.res_m, **opts)
    print(f"wrote {out}")
    return 0


def _overviews(args: argparse.Namespace) -> int:
    from .build import build_overviews

    facs = build_overviews(args.map, args.factors, args.resampling)
    print(f"{args.map}: overviews {', '.join(map(str, facs)) or 'none needed'}")
    return 0
