"""``oralstream depth``: one image in, its relative depth map out (and the paper's figure).

::

    oralstream depth IMAGE --out DEPTH.npy [--model NAME] [--integrator dct|dft]
                     [--hfov DEG | --intrinsics FX,FY,CX,CY] [--gamma G] [--figure FIG.png]

The depth is written as a float32 ``.npy`` of the image's size, normalized to [0, 1]
(0 nearest, 1 deepest), NaN where there is no estimate.  Every problem with the inputs
or outputs is one line on stderr, ``oralstream depth: error: <file>: <problem>; <fix>``,
and exit code 2.  Until ``stream.cli`` wires it in, run it as
``python -m stream.depth_cli IMAGE --out DEPTH.npy``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from sfs.config import INTEGRATORS, MODELS, CameraConfig, SFSConfig
from sfs.depth import DepthEstimator
from sfs.errors import SFSError
from stream.errors import ConfigError, SinkError, SourceError, SourceNotFoundError, StreamError
from stream.outputs import check_outputs, reserved_outputs
from stream.paths import check_path
from stream.sources.images import ImageDecodeError, read_image_file

PROG = "oralstream depth"
#: Exit code for a usage or input/output problem (argparse's convention).
EXIT_USAGE = 2


def parse_intrinsics(text: str) -> tuple[float, float, float, float]:
    """A ``--intrinsics FX,FY,CX,CY`` argument (pixels), for the commands that take one (depth, calibrate)."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 4:
        raise argparse.ArgumentTypeError(f"expected four numbers FX,FY,CX,CY in pixels, got {text!r}")
    return values  # type: ignore[return-value]


def add_camera_arguments(parser: argparse.ArgumentParser, *, as_used: str = "") -> None:
    """The camera of one image: ``--hfov`` or ``--intrinsics``, and ``--gamma`` (depth, calibrate).

    ``as_used`` is appended to the two lens flags' help (calibrate: the runs must use the same camera).
    """
    camera = parser.add_mutually_exclusive_group()
    camera.add_argument("--hfov", type=float, default=None, metavar="DEG",
                        help=f"horizontal field of view in degrees (default: 90){as_used}")
    camera.add_argument("--intrinsics", type=parse_intrinsics, default=None, metavar="FX,FY,CX,CY",
                        help=f"pinhole intrinsics in pixels of the image{as_used}")
    parser.add_argument("--gamma", type=float, default=1.0,
                        help="camera response: linear = (I / 255) ** gamma (default 1; sRGB video ~2.2)")


def _add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("image", help="the image (png, jpg, bmp, tif; 8- or 16-bit, gray or colour)")
    parser.add_argument("--out", required=True, help="where to write the depth map (float32 .npy)")
    parser.add_argument("--force", action="store_true", help="replace an existing --out even if it is not a .npy file")
    parser.add_argument("--model", choices=MODELS, default=SFSConfig().model,
                        help=f"shading model (default: {SFSConfig().model})")
    parser.add_argument("--integrator", choices=INTEGRATORS, default="dct",
                        help="gradient integrator of the paper model (default: dct)")
    add_camera_arguments(parser)
    parser.add_argument("--figure", default=None, metavar="FIG.png",
                        help="also write the paper's combined figure: image, 3-D contour map, left and top views")


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``oralstream depth``; the command runs with :func:`run`."""
    parser = subparsers.add_parser(
        "depth", help="estimate the relative depth of one image",
        description="Estimate the relative depth of one endoscope image by shape from shading and write it as a "
                    "float32 .npy (0 nearest, 1 deepest, NaN without estimate).")
    _add_arguments(parser)
    return parser


def read_image(path: str) -> np.ndarray:
    """Read an image file as cv2 delivers it (8- or 16-bit, gray, BGR or BGRA).

    Raises
    ------
    SourceNotFoundError
        When ``path`` does not exist.
    SourceError
        When it is a directory or not a decodable image.
    """
    file = check_path(path, flag="IMAGE")
    if not file.exists():
        raise SourceNotFoundError(f"{path}: no such file; check the path")
    if file.is_dir():
        raise SourceError(f"{path}: is a directory; pass one image file")
    try:
        return read_image_file(file)
    except ImageDecodeError as error:
        raise SourceError(f"{path}: {error}") from None


def _config(args: argparse.Namespace) -> SFSConfig:
    try:
        camera = CameraConfig(hfov_deg=90.0 if args.hfov is None else args.hfov, intrinsics=args.intrinsics,
                              gamma=args.gamma)
        return SFSConfig(model=args.model, integrator=args.integrator, camera=camera)
    except SFSError as error:
        raise ConfigError(f"{args.image}: {error}; fix --hfov, --intrinsics or --gamma") from error


#: File formats matplotlib writes for --figure (by extension).
FIGURE_FORMATS = ("eps", "jpeg", "jpg", "pdf", "png", "ps", "svg", "tif", "tiff", "webp")


def _depth(args: argparse.Namespace) -> None:
    if args.figure is not None and Path(args.figure).suffix.lstrip(".").lower() not in FIGURE_FORMATS:
        raise ConfigError(f"--figure {args.figure!r}: the extension says no format matplotlib writes; end it in "
                          f"one of {', '.join('.' + name for name in FIGURE_FORMATS)} (.png recommended)")
    planned = check_outputs(inputs={"IMAGE": args.image}, outputs={"--out": args.out, "--figure": args.figure},
                            examples={"--out": "depth.npy", "--figure": "figure.png"},
                            formats={"--out": "npy", "--figure": "figure"}, force=args.force)
    config = _config(args)
    image = read_image(args.image)
    try:
        result = DepthEstimator(config)(image)
    except SFSError as error:
        raise SourceError(f"{args.image}: {error}") from error
    # Written under temporary names and renamed at the end: a failure leaves any previous file as it was.
    with reserved_outputs(planned) as reserved:
        try:
            with reserved.part("--out").open("wb") as stream:
                np.save(stream, result.depth.astype(np.float32, copy=False))
        except OSError as error:
            raise SinkError(f"{args.out}: cannot be written ({error.strerror}); choose a writable path") from error
        if args.figure is not None:
            # matplotlib is imported only for --figure: it costs ~0.5 s to load.
            from stream.figure import write_depth_figure

            try:
                write_depth_figure(reserved.part("--figure"), image, result, title=Path(args.image).name,
                                   file_format=Path(args.figure).suffix.lstrip(".").lower())
            except OSError as error:
                raise SinkError(f"{args.figure}: cannot be written ({error.strerror}); choose a writable path") \
                    from error


def run(args: argparse.Namespace) -> int:
    """Run ``oralstream depth`` with parsed arguments; return the exit code.

    0 on success; 2 with one line ``oralstream depth: error: ...`` on stderr for a
    missing or unreadable image, an unwritable output or a bad setting.
    """
    try:
        _depth(args)
    except (StreamError, SFSError) as error:
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return EXIT_USAGE
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Stand-alone entry point: ``python -m stream.depth_cli IMAGE --out DEPTH.npy ...``."""
    parser = argparse.ArgumentParser(prog=PROG, description="Estimate the relative depth of one endoscope image.")
    _add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
