"""``oralstream calibrate``: the scope's falloff from one white-plane image, for ``--flat-field``.

::

    oralstream calibrate --white IMAGE --distance-mm D --out scope.json
                         [--light-offset-mm X,Y] [--hfov DEG | --intrinsics FX,FY,CX,CY] [--gamma G]
    oralstream --source VIDEO --flat-field scope.json ...

Image a flat, matte white target square to the scope at ``D`` mm (50 mm or more: the light's
offset from the lens then matters little), lit by the scope's own light, not clipped.  The
falloff ``F(theta)`` (beam x vignetting, :mod:`sfs.flatfield`) is fitted and written as JSON;
``--flat-field`` gives it to the run (``[sfs.camera.flat_field]``), which divides it out of each
frame before the SFS and the navigator's lumen features (the gates read the recorded frame).
Give the same ``--hfov`` / ``--intrinsics`` and ``--gamma`` as the runs will use.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from sfs.calibrate import flat_field_from_image
from sfs.camera import CameraConfig
from sfs.errors import SFSError
from sfs.flatfield import MAX_DISTANCE_MM, MAX_LIGHT_OFFSET_MM
from stream.depth_cli import add_camera_arguments, read_image
from stream.errors import ConfigError, SinkError, StreamError
from stream.outputs import check_outputs, reserved_outputs
from stream.paths import read_input

PROG = "oralstream calibrate"
#: The ``format`` of a scope file, checked when it is read back.
SCOPE_FORMAT = "oralstream flat field 1"
#: Largest scope file read (a few hundred bytes are written).
MAX_SCOPE_BYTES = 1 << 20
EXIT_USAGE = 2


def _pair(text: str) -> tuple[float, float]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 2 or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"expected two numbers X,Y in mm, got {text!r}")
    return values  # type: ignore[return-value]


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``oralstream calibrate``; the command runs with :func:`run`."""
    parser = subparsers.add_parser(
        "calibrate", help="estimate the scope's falloff from a white-plane image (for --flat-field)",
        description="Estimate the scope's radial falloff (beam x vignetting) from one image of a flat white target "
                    "square to the scope at a known distance, and write it as JSON for 'oralstream --flat-field'.")
    parser.add_argument("--white", required=True, metavar="IMAGE", help="the white-plane image (png, jpg, ...)")
    parser.add_argument("--distance-mm", required=True, type=float, metavar="D",
                        help="the target's distance from the lens along the axis, in mm (50 or more recommended)")
    parser.add_argument("--out", required=True, metavar="scope.json", help="where to write the falloff (JSON)")
    parser.add_argument("--light-offset-mm", type=_pair, default=(0.0, 0.0), metavar="X,Y",
                        help="the light's offset from the lens in the image's x and y, in mm (default 0,0: at the "
                             "lens)")
    add_camera_arguments(parser, as_used=", as the runs will use")
    parser.add_argument("--force", action="store_true", help="replace an existing --out even if it is not JSON")
    return parser


def _calibrate(args: argparse.Namespace) -> str:
    if not 0.0 < args.distance_mm <= MAX_DISTANCE_MM:  # NaN compares False
        raise ConfigError(f"--distance-mm must be a distance in (0, {MAX_DISTANCE_MM:g}] mm, got {args.distance_mm!r}")
    if not all(abs(v) <= MAX_LIGHT_OFFSET_MM for v in args.light_offset_mm):
        raise ConfigError(f"--light-offset-mm must be two numbers X,Y within +-{MAX_LIGHT_OFFSET_MM:g} mm, got "
                          f"{','.join(map(repr, args.light_offset_mm))}")
    planned = check_outputs(inputs={"--white": args.white}, outputs={"--out": args.out},
                            examples={"--out": "scope.json"}, formats={"--out": "json"}, force=args.force)
    try:
        camera = CameraConfig(hfov_deg=90.0 if args.hfov is None else args.hfov, intrinsics=args.intrinsics,
                              gamma=args.gamma)
    except SFSError as error:
        raise ConfigError(f"{error}; fix --hfov, --intrinsics or --gamma") from None
    image = read_image(args.white)
    try:
        flat = flat_field_from_image(image, camera, distance_mm=args.distance_mm,
                                     light_offset_mm=args.light_offset_mm)
    except SFSError as error:
        raise ConfigError(f"--white {args.white}: {error}") from None
    edge = float(flat.falloff(math.radians(flat.theta_max_deg)))
    document = {
        "format": SCOPE_FORMAT,
        "flat_field": {"coefficients": list(flat.coefficients), "theta_max_deg": flat.theta_max_deg},
        "calibration": {"white": str(args.white), "distance_mm": args.distance_mm,
                        "light_offset_mm": list(args.light_offset_mm), "hfov_deg": camera.hfov_deg,
                        "intrinsics": None if camera.intrinsics is None else list(camera.intrinsics),
                        "gamma": camera.gamma, "falloff_at_theta_max": edge},
    }
    with reserved_outputs(planned) as reserved:
        try:
            reserved.part("--out").write_text(json.dumps(document, indent=2) + "\n", encoding="utf-8")
        except OSError as error:
            raise SinkError(f"--out {args.out}: cannot be written ({error.strerror}); choose a writable path") \
                from None
    return (f"{args.out}: falloff {edge:.2f} at {flat.theta_max_deg:.1f} deg off the axis (1 on it); "
            f"run with --flat-field {args.out}")


def load_flat_field(path: str) -> dict[str, Any]:
    """The ``[sfs.camera.flat_field]`` table of a scope file written by ``oralstream calibrate``.

    Raises
    ------
    ConfigError
        For a missing, unreadable or malformed file (one line, with the fix); the values themselves
        are validated by :class:`sfs.flatfield.FlatField` when the configuration is built.
    """
    fix = "pass a scope.json written by 'oralstream calibrate'"
    try:
        text = read_input(Path(path), what="--flat-field", fix=fix, limit=MAX_SCOPE_BYTES).decode("utf-8-sig")
    except FileNotFoundError:
        raise ConfigError(f"--flat-field {path!r} does not exist; {fix}") from None
    except IsADirectoryError:
        raise ConfigError(f"--flat-field {path!r} is a directory; {fix}") from None
    except (OSError, UnicodeDecodeError) as error:
        raise ConfigError(f"--flat-field {path!r} cannot be read ({error}); {fix}") from None
    try:
        document = json.loads(text)
    except json.JSONDecodeError as error:
        raise ConfigError(f"--flat-field {path!r} is not JSON ({error}); {fix}") from None
    if not isinstance(document, dict) or document.get("format") != SCOPE_FORMAT \
            or not isinstance(document.get("flat_field"), dict):
        raise ConfigError(f"--flat-field {path!r} is not a scope file (no format {SCOPE_FORMAT!r} with a flat_field "
                          f"table); {fix}")
    table = document["flat_field"]
    missing = [key for key in ("coefficients", "theta_max_deg") if key not in table]
    if missing:
        raise ConfigError(f"--flat-field {path!r}: its flat_field table lacks {' and '.join(missing)}; {fix}")
    return table


def run(args: argparse.Namespace) -> int:
    """Run ``oralstream calibrate``; 0 on success, 2 with one line on stderr for a bad input or output."""
    try:
        message = _calibrate(args)
    except (StreamError, SFSError) as error:
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return EXIT_USAGE
    print(message)
    return 0
