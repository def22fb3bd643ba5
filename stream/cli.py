"""The ``oralstream`` command.

::

    oralstream --source SRC [flags]          run the pipeline (same as ``oralstream run``)
    oralstream depth IMAGE --out DEPTH.npy   one image's depth (stream.depth_cli)
    oralstream record | inspect | recover | regress ...   (see SUBCOMMANDS)

Flags override the ``--config`` TOML file; everything is validated before the first
frame.  Every error of the project reaches the user as one line,
``oralstream: error: <message>``, with exit status 2.  A run ends with 0 at the end of
the stream or at ``--max-frames``, 130 after SIGINT (Ctrl-C), 143 after SIGTERM, and 1
when it reached its end but an output was lost on the way (a full disk, a write error,
a viewer that could not be reached): the other outputs are complete, and the summary
names the failed one and the frames it lost.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import sys
from collections.abc import Collection, Sequence
from typing import Any, NoReturn

import cv2

from nav.errors import NavError
from sfs.config import INTEGRATORS, MODELS, WORK_SIZES, WORK_WIDTH
from sfs.errors import SFSError
from stream.config import PACES, load_config
from stream.console import Console
from stream.errors import ConfigError, SinkError, StreamError

PROG = "oralstream"
#: Exit status for any error of the project or of the command line (argparse's convention).
EXIT_ERROR = 2
#: Exit status when a second Ctrl-C interrupts the clean stop.
EXIT_INTERRUPTED = 130
#: Exit status when stdout's reader closed the pipe (128 + SIGPIPE, as a shell reports it).
EXIT_BROKEN_PIPE = 141

#: Subcommands besides ``run``: name -> (module, its function that registers the subparser,
#: its function that runs the parsed arguments and returns the exit status).  A new
#: subcommand is one line here.
SUBCOMMANDS: dict[str, tuple[str, str, str]] = {
    "depth": ("stream.depth_cli", "add_parser", "run"),
    "record": ("stream.record", "add_parser", "run"),
    "inspect": ("stream.mcap_tools", "add_inspect_parser", "run_inspect"),
    "recover": ("stream.mcap_tools", "add_recover_parser", "run_recover"),
    "regress": ("stream.regress", "add_parser", "run"),
}


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors take the same one-line path as every other error."""

    def error(self, message: str) -> NoReturn:
        raise ConfigError(f"{message}; see '{self.prog} --help'")


def _add_run_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--source", required=True, metavar="SRC",
                        help="video file, image, folder of images, .mcap recording, /dev/videoN or v4l2:N")
    parser.add_argument("--config", metavar="FILE.toml", help="settings file; flags override it")
    run = parser.add_argument_group("pacing")
    run.add_argument("--pace", choices=PACES, help="play files at their frame rate, or as fast as possible "
                                                   "(live cameras always run in real time)")
    run.add_argument("--max-frames", type=int, metavar="N", help="stop after N processed frames")
    camera = parser.add_argument_group("live camera format")
    camera.add_argument("--width", type=int, help="requested capture width in pixels")
    camera.add_argument("--height", type=int, help="requested capture height in pixels")
    camera.add_argument("--fps", type=float, help="requested capture rate (also the rate of an image folder)")
    sfs = parser.add_argument_group("shape from shading")
    sfs.add_argument("--model", help=f"shading model: {', '.join(MODELS)}")
    sfs.add_argument("--integrator", help=f"gradient integrator of the paper model: {', '.join(INTEGRATORS)}")
    lens = sfs.add_mutually_exclusive_group()
    lens.add_argument("--hfov", type=float, metavar="DEG", help="horizontal field of view in degrees")
    lens.add_argument("--intrinsics", metavar="FX,FY,CX,CY", help="pinhole intrinsics in input pixels")
    sfs.add_argument("--gamma", type=float, metavar="G", help="camera response: linear = (I/255)**G")
    sfs.add_argument("--work-size", metavar="auto|full|WxH",
                     help=f"size SFS runs at: auto (default: inputs wider than {WORK_WIDTH} px are scaled to that "
                          "width, aspect kept), full (the input size) or WxH, e.g. 320x240; depth and masks are "
                          "always returned at the input size")
    out = parser.add_argument_group("outputs")
    out.add_argument("--mcap", metavar="PATH", help="record frames, depth and commands to this MCAP file")
    out.add_argument("--rrd", metavar="PATH", help="save the Rerun recording to this .rrd file")
    out.add_argument("--connect", metavar="URL", help="stream to a running Rerun viewer at URL")
    out.add_argument("--serve", action="store_true", default=None, help="serve a Rerun web viewer")
    out.add_argument("--bind", metavar="ADDR", help="address the web viewer binds (default 127.0.0.1)")
    out.add_argument("--headless", action="store_true", default=None, help="open no viewer")
    out.add_argument("--stats-json", metavar="PATH",
                     help="write frames, drops, fps, latency and each sink's counts here at the end")
    out.add_argument("--quiet", action="store_true", help="no progress line and no summary")


def build_parser(commands: Collection[str] | None = None) -> argparse.ArgumentParser:
    """The parser of ``oralstream`` with ``commands`` (default: ``run`` and all of :data:`SUBCOMMANDS`).

    Each subcommand's module is imported only when it is registered, so a run does not
    pay for the tools it does not use.
    """
    parser = _Parser(prog=PROG, description="Endoscope video to relative depth (shape from shading) and a "
                                            "steering command. 'oralstream --source SRC' is short for "
                                            "'oralstream run --source SRC'.")
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    wanted = ("run", *SUBCOMMANDS) if commands is None else commands
    if "run" in wanted:
        run = subparsers.add_parser("run", help="run the pipeline on a source (the default command)",
                                    description="Run source -> SFS depth -> navigation -> sinks.")
        _add_run_arguments(run)
        run.set_defaults(handler=_run)
    for name, (module_name, add_function, run_function) in SUBCOMMANDS.items():
        if name in wanted:
            module = importlib.import_module(module_name)
            getattr(module, add_function)(subparsers).set_defaults(handler=getattr(module, run_function))
    return parser


def _numbers(text: str, *, flag: str, separator: str, count: int, kind: type, example: str) -> list[Any]:
    """Split a flag value such as ``320x240`` into ``count`` numbers, or say how to write it."""
    try:
        values = [kind(part) for part in text.lower().split(separator)]
    except ValueError:
        values = []
    if len(values) != count:
        raise ConfigError(f"{flag} expects {count} numbers separated by {separator!r}, got {text!r}; "
                          f"e.g. {flag} {example}")
    return values


def build_overrides(args: argparse.Namespace) -> dict[str, dict[str, Any]]:
    """The ``load_config`` overrides given by the run flags (only flags that were given)."""
    def given(**values: Any) -> dict[str, Any]:
        return {key: value for key, value in values.items() if value is not None}

    camera = given(gamma=args.gamma)
    if args.hfov is not None:
        # A field of view on the command line replaces intrinsics from the file, not the reverse.
        camera.update(hfov_deg=args.hfov, intrinsics=None)
    if args.intrinsics is not None:
        camera["intrinsics"] = _numbers(args.intrinsics, flag="--intrinsics", separator=",", count=4, kind=float,
                                        example="300,300,160,120")
    sfs = given(model=args.model, integrator=args.integrator)
    if args.work_size in WORK_SIZES:
        sfs["work_size"] = args.work_size
    elif args.work_size is not None:
        sfs["work_size"] = _numbers(args.work_size, flag="--work-size", separator="x", count=2, kind=int,
                                     example="320x240 (or auto, full)")
    if camera:
        sfs["camera"] = camera
    sections = {
        "source": given(width=args.width, height=args.height, fps=args.fps),
        "pipeline": given(pace=args.pace, max_frames=args.max_frames),
        "sfs": sfs,
        "sinks": given(mcap=args.mcap, rrd=args.rrd, connect=args.connect, serve=args.serve, bind=args.bind,
                       headless=args.headless),
    }
    return {name: values for name, values in sections.items() if values}


def _loss(lost: int, given: int) -> str:
    # "At least": a file written in chunks also loses the frames of the chunk that failed,
    # which its sink had counted as written (stream.sinks.writer.WriterStats).
    if lost:
        return f"at least {lost} of {given} frames lost"
    return f"all {given} frames were handed to it; its last ones may be missing"


def _run(args: argparse.Namespace) -> int:
    # Imported here: `oralstream depth` and `--help` need none of the pipeline.
    from stream.pipeline import run_pipeline
    from stream.sinks import check_output_path

    config = load_config(args.config, overrides=build_overrides(args))
    stats_path = None
    if args.stats_json is not None:
        stats_path = check_output_path(args.stats_json, flag="--stats-json", suffix=".json")
    console = Console(sys.stderr, quiet=args.quiet)
    try:
        result = run_pipeline(config, source=args.source, log=console.warn, progress=console.progress,
                              info=console.info)
    finally:
        console.end_line()  # so an error message starts on its own line
    sinks = config.sinks
    # Each sink's outputs as the user named them; a failed sink's are listed as failed, not written.
    labels = {"mcap": sinks.mcap, "rerun": " and ".join(target for target in (sinks.rrd, sinks.connect) if target)}
    failed = {labels.get(failure.sink) or failure.sink: f"{failure.reason}; {_loss(failure.lost, failure.given)}"
              for failure in result.sink_failures}
    failed_sinks = {failure.sink for failure in result.sink_failures}
    outputs = [path for sink, path in (("mcap", sinks.mcap), ("rerun", sinks.rrd)) if path and sink not in failed_sinks]
    if stats_path is not None:
        try:
            stats_path.write_text(json.dumps(result.stats, indent=2) + "\n", encoding="utf-8")
        except OSError as error:
            raise SinkError(f"--stats-json {str(stats_path)!r} cannot be written ({error.strerror}); "
                            "pass a writable path") from error
        outputs.append(str(stats_path))
    console.summary(result.stats, stop_reason=result.stop_reason, source=args.source, outputs=outputs,
                    failed=failed)
    return result.exit_code


def _quiet_native_logs() -> None:
    """Keep OpenCV's and FFmpeg's own stderr chatter out of the one-line errors (unless asked for)."""
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")  # AV_LOG_QUIET; read when the first file is opened
    if "OPENCV_LOG_LEVEL" not in os.environ:
        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``oralstream`` and ``python -m stream``; returns the exit status.

    A second Ctrl-C (``KeyboardInterrupt``) does not return: the process exits with 130 at once.
    """
    arguments = list(sys.argv[1:] if argv is None else argv)
    names = {"run", *SUBCOMMANDS}
    if not arguments or (arguments[0] not in names and arguments[0] not in ("-h", "--help")):
        arguments.insert(0, "run")
    _quiet_native_logs()
    try:
        args = build_parser([arguments[0]] if arguments[0] in names else None).parse_args(arguments)
        status = args.handler(args)
        sys.stdout.flush()  # a closed stdout pipe surfaces here, inside this try, not at exit
        return status
    except (StreamError, SFSError, NavError) as error:
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return EXIT_ERROR
    except BrokenPipeError:
        # Whoever read our stdout went away (`oralstream inspect f.mcap | head`): no
        # traceback; point stdout at /dev/null so the interpreter's final flush is quiet.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_BROKEN_PIPE
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        sys.stdout.flush()
        sys.stderr.flush()
        # A second Ctrl-C means now: skip the exit handlers, such as Rerun's, which waits
        # seconds for an unreachable viewer (the pipeline has already closed what it could).
        os._exit(EXIT_INTERRUPTED)
