"""The ``oralstream`` command.

::

    oralstream --source SRC [flags]          run the pipeline (same as ``oralstream run``)
    oralstream depth IMAGE --out DEPTH.npy   one image's depth (stream.depth_cli)
    oralstream calibrate --white IMAGE --distance-mm D --out scope.json   the scope's falloff (stream.calibrate)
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
import importlib.metadata
import json
import os
import signal
import sys
import tempfile
import threading
from collections.abc import Collection, Iterator, Sequence
from contextlib import contextmanager
from datetime import datetime
from pathlib import Path
from typing import Any, NoReturn

import cv2

from nav.errors import NavError
from sfs.config import INTEGRATORS, MODELS, WORK_SIZES, WORK_WIDTH
from sfs.errors import SFSError
from stream.config import PACES, SFS_WORKER_MODES, SinkConfig, load_config
from stream.console import Console
from stream.errors import ConfigError, SinkError, StoppedBySignal, StreamError
from stream.sources.images import MAX_IMAGE_PIXELS

PROG = "oralstream"
#: Exit status for any error of the project or of the command line (argparse's convention).
EXIT_ERROR = 2
#: Exit status when a second Ctrl-C interrupts the clean stop.
EXIT_INTERRUPTED = 130
#: Exit status when stdout's reader closed the pipe (128 + SIGPIPE, as a shell reports it).
EXIT_BROKEN_PIPE = 141

#: Flags whose value may start with a minus sign (a number), see _join_negative_values.
_NUMBER_FLAGS = frozenset({"--work-size", "--intrinsics", "--hfov", "--gamma", "--fps", "--width", "--height",
                           "--max-frames"})

#: Subcommands besides ``run``: name -> (module, its function that registers the subparser,
#: its function that runs the parsed arguments and returns the exit status).  A new
#: subcommand is one line here.
SUBCOMMANDS: dict[str, tuple[str, str, str]] = {
    "depth": ("stream.depth_cli", "add_parser", "run"),
    "calibrate": ("stream.calibrate", "add_parser", "run"),
    "record": ("stream.record", "add_parser", "run"),
    "inspect": ("stream.mcap_tools", "add_inspect_parser", "run_inspect"),
    "recover": ("stream.mcap_tools", "add_recover_parser", "run_recover"),
    "regress": ("stream.regress", "add_parser", "run"),
    "batch": ("stream.batch", "add_parser", "run"),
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
    run.add_argument("--no-drop", action="store_true", default=None,
                     help="realtime playback of a file keeps every frame even when processing falls behind "
                          "(default: like a live camera, the newest frame wins and drops are counted)")
    run.add_argument("--sfs-worker", choices=SFS_WORKER_MODES,
                     help="where depth is estimated: in a worker process beside navigation at --pace asap and in "
                          "this process at realtime (asap, the default), always in the worker, or never (the same "
                          "results either way)")
    camera = parser.add_argument_group("live camera format")
    camera.add_argument("--width", type=int, help="requested capture width in pixels")
    camera.add_argument("--height", type=int, help="requested capture height in pixels")
    camera.add_argument("--fps", type=float, help="requested capture rate (also the rate of an image folder)")
    sfs = parser.add_argument_group("shape from shading")
    sfs.add_argument("--model", choices=MODELS, help="shading model (default: near-light)")
    sfs.add_argument("--integrator", choices=INTEGRATORS, help="gradient integrator of the paper model")
    lens = sfs.add_mutually_exclusive_group()
    lens.add_argument("--hfov", type=float, metavar="DEG", help="horizontal field of view in degrees")
    lens.add_argument("--intrinsics", metavar="FX,FY,CX,CY", help="pinhole intrinsics in input pixels")
    sfs.add_argument("--gamma", type=float, metavar="G", help="camera response: linear = (I/255)**G")
    sfs.add_argument("--flat-field", metavar="scope.json",
                     help="the scope's falloff from 'oralstream calibrate', divided out of each frame before the SFS "
                          "and the lumen finder (the exposure and covered-lens gates read the recorded frame); "
                          "default: none (uncalibrated)")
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
    out.add_argument("--force", action="store_true", default=None,
                     help="replace an existing --mcap / --rrd / --stats-json file even if it is not of that format")
    out.add_argument("--quiet", action="store_true", help="no progress line and no summary")
    out.add_argument("--command-out", action="append", metavar="URL",
                     help="send each steering command as a JSON datagram to udp://HOST:PORT (repeatable); "
                          "heartbeats while no frame is processed, a final stop at the end")


def build_parser(commands: Collection[str] | None = None) -> argparse.ArgumentParser:
    """The parser of ``oralstream`` with ``commands`` (default: ``run`` and all of :data:`SUBCOMMANDS`).

    Each subcommand's module is imported only when it is registered, so a run does not
    pay for the tools it does not use.
    """
    parser = _Parser(prog=PROG, description="Endoscope video to relative depth (shape from shading) and a "
                                            "steering command. 'oralstream --source SRC' is short for "
                                            "'oralstream run --source SRC'.")
    parser.add_argument("--version", action="version", version=f"{PROG} {_version()}")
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


def _version() -> str:
    try:
        return importlib.metadata.version("oralstream")
    except importlib.metadata.PackageNotFoundError:
        return "(not installed)"


def _join_negative_values(arguments: list[str]) -> list[str]:
    """Write ``--flag -320x240`` as ``--flag=-320x240``, so argparse reads a value, not an unknown option.

    Only for the flags that take numbers; the value then fails validation with its own message.
    """
    joined: list[str] = []
    position = 0
    while position < len(arguments):
        argument = arguments[position]
        following = arguments[position + 1] if position + 1 < len(arguments) else ""
        if argument in _NUMBER_FLAGS and following[:1] == "-" and following[1:2].isdigit():
            joined.append(f"{argument}={following}")
            position += 2
            continue
        joined.append(argument)
        position += 1
    return joined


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
    if args.flat_field is not None:
        from stream.calibrate import load_flat_field

        camera["flat_field"] = load_flat_field(args.flat_field)
    if args.intrinsics is not None:
        camera["intrinsics"] = _numbers(args.intrinsics, flag="--intrinsics", separator=",", count=4, kind=float,
                                        example="300,300,160,120")
    sfs = given(model=args.model, integrator=args.integrator)
    if args.work_size is not None and args.work_size.lower() in WORK_SIZES:
        sfs["work_size"] = args.work_size.lower()
    elif args.work_size is not None:
        sfs["work_size"] = _numbers(args.work_size, flag="--work-size", separator="x", count=2, kind=int,
                                     example="320x240 (or auto, full)")
    if camera:
        sfs["camera"] = camera
    sections = {
        "source": given(width=args.width, height=args.height, fps=args.fps),
        "pipeline": given(pace=args.pace, max_frames=args.max_frames, no_drop=args.no_drop,
                          sfs_worker=args.sfs_worker),
        "sfs": sfs,
        "sinks": given(mcap=args.mcap, rrd=args.rrd, connect=args.connect, serve=args.serve, bind=args.bind,
                       headless=args.headless, command_out=args.command_out and tuple(args.command_out),
                       force=args.force),
    }
    return {name: values for name, values in sections.items() if values}


#: The run flags that set a configuration key, by key: an error in that key's value, when the flag
#: was given (it wins over the file), names the flag the user typed.
FLAG_KEYS = {"sfs.camera.gamma": "--gamma", "sfs.camera.hfov_deg": "--hfov", "sfs.camera.intrinsics": "--intrinsics",
             "sfs.work_size": "--work-size", "source.width": "--width", "source.height": "--height",
             "sfs.camera.flat_field": "--flat-field", "source.fps": "--fps", "pipeline.max_frames": "--max-frames"}


def load_flagged_config(path: str | None, overrides: dict[str, dict[str, Any]]) -> Any:
    """``load_config(path, overrides)``, an error in a flag's value naming the flag besides its key."""
    try:
        return load_config(path, overrides=overrides)
    except ConfigError as error:
        message = str(error)
        for key, flag in FLAG_KEYS.items():
            *tables, name = key.split(".")
            section: Any = overrides
            for table in tables:
                section = section.get(table, {}) if isinstance(section, dict) else {}
            if message.startswith((f"{key} ", f"{key}.")) and isinstance(section, dict) and name in section:
                raise ConfigError(f"{flag}: {message}") from error
        raise


def _loss(lost: int, given: int) -> str:
    # "At least": a file written in chunks also loses the frames of the chunk that failed,
    # which its sink had counted as written (stream.sinks.writer.WriterStats).
    if lost:
        return f"at least {lost} of {given} frames lost"
    return f"all {given} frames were handed to it; its last ones may be missing"


class _StoppedBeforeStart(StoppedBySignal):
    """A stop signal arrived while the run was being set up: nothing was written."""

    def __init__(self, name: str) -> None:
        super().__init__(f"stopped by {name} before the first frame; no output was written", signal_name=name)


@contextmanager
def _deferred_stop_signals(*, until_exit: bool) -> Iterator[list[str]]:
    """Record SIGTERM, SIGHUP, SIGQUIT (and the other stop signals but Ctrl-C) instead of dying,
    around the pipeline's own handlers.

    Before the pipeline installs its handlers, a signal would kill the run between its
    outputs' reservation and their use; after it restores them, between the last frame and
    the rename.  Recorded instead, the setup stops at its next step and the end is finished.
    With ``until_exit`` (the process's own run) they are ignored from the end of the run to
    the exit, so a repeated signal that arrives after a quick finish does not turn the status
    into a kill (SIGKILL and Ctrl-C still end a stuck exit).
    """
    from stream.pipeline import mark_stop_handler, stop_signals

    pending: list[str] = []
    signums = [signum for signum in stop_signals() if signum != signal.SIGINT]  # Ctrl-C: KeyboardInterrupt

    @mark_stop_handler
    def record(signum: int, _frame: object) -> None:
        pending.append(signal.Signals(signum).name)

    if threading.current_thread() is not threading.main_thread():
        yield pending
        return
    previous = {signum: signal.signal(signum, record) for signum in signums}
    try:
        yield pending
    finally:
        for signum, old in previous.items():
            # Ignored, not recorded, to the exit: Python's finalization resets handlers it installed
            # to the default, which would let a late signal kill the finished process.
            signal.signal(signum, signal.SIG_IGN if until_exit else old)


def _check_default_rrd_folder(sinks: SinkConfig) -> None:
    """Fail in one line when the .rrd chosen for want of a display would land in an unwritable folder."""
    from stream.sinks import choose_targets

    targets = choose_targets(sinks, environ=os.environ, now=datetime.now(), cwd=Path.cwd())
    if targets is None or not targets.rrd_is_default:
        return
    try:
        tempfile.TemporaryFile(dir=Path.cwd()).close()
    except OSError as error:
        raise SinkError(f"no display was found, so the Rerun data would be saved in the current folder "
                        f"{str(Path.cwd())!r}, which is not writable ({error.strerror}); pass --rrd PATH in a "
                        f"writable folder, or --headless") from None


def _run(args: argparse.Namespace) -> int:
    with _deferred_stop_signals(until_exit=getattr(args, "process_entry", False)) as pending:
        return _run_outputs(args, pending)


def _run_outputs(args: argparse.Namespace, pending: list[str]) -> int:
    # Imported here: `oralstream depth` and `--help` need none of the pipeline.
    from stream.pipeline import Pipeline

    config = load_flagged_config(args.config, build_overrides(args))
    sinks = config.sinks
    console = Console(sys.stderr, quiet=args.quiet)
    # The pipeline guards the outputs (stream.outputs): --mcap and --rrd as its own, the stats as the
    # CLI's, which it reserves with them and leaves to be written here once the run has ended.
    pipeline = Pipeline(config, source=args.source, inputs={"--config": args.config},
                        outputs={"--stats-json": args.stats_json}, log=console.warn, progress=console.progress,
                        info=console.info)
    # --stats-json as a file (a directory, a missing or read-only folder) is checked by the guard when it opens.
    _check_default_rrd_folder(sinks)
    if pending:
        raise _StoppedBeforeStart(pending[0])
    try:
        for _ in pipeline:
            pass
    finally:
        console.end_line()  # so an error message starts on its own line
    result = pipeline.close()
    reserved = pipeline.outputs
    # Each sink's outputs as the user named them; a failed sink's are listed as failed, not written.
    labels = {"mcap": sinks.mcap,
              "rerun": " and ".join(target for target in (sinks.rrd, sinks.connect) if target)}
    failed = {labels.get(failure.sink) or failure.sink: f"{failure.reason}; {_loss(failure.lost, failure.given)}"
              for failure in result.sink_failures}
    failed_sinks = {failure.sink for failure in result.sink_failures}
    outputs = [path for sink, path in (("mcap", sinks.mcap), ("rerun", sinks.rrd))
               if path and sink not in failed_sinks]
    if args.stats_json is not None:
        try:
            reserved.part("--stats-json").write_text(json.dumps(result.stats, indent=2) + "\n", encoding="utf-8")
        except OSError as error:
            # Raised once the other outputs are in place: a lost report must not cost the recordings.
            reserved.discard("--stats-json")
            raise SinkError(f"--stats-json {args.stats_json!r} cannot be written ({error.strerror}); "
                            "pass a writable path") from None
        except BaseException:
            reserved.settle(RuntimeError("the report was not written"))
            raise
        reserved.commit("--stats-json")
        outputs.append(args.stats_json)
    console.summary(result.stats, stop_reason=result.stop_reason, source=args.source, outputs=outputs,
                    failed=failed)
    return result.exit_code


def _quiet_native_logs() -> None:
    """Keep OpenCV's and FFmpeg's own stderr chatter out of the one-line errors (unless asked for)."""
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")  # AV_LOG_QUIET; read when the first file is opened
    # OpenCV's own decode limit, for image formats whose header stream.sources.images does not parse.
    os.environ.setdefault("OPENCV_IO_MAX_IMAGE_PIXELS", str(MAX_IMAGE_PIXELS))
    if "OPENCV_LOG_LEVEL" not in os.environ:
        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``oralstream`` and ``python -m stream``; returns the exit status.

    A second Ctrl-C (``KeyboardInterrupt``) does not return: the process exits with 130 at once.
    """
    arguments = _join_negative_values(list(sys.argv[1:] if argv is None else argv))
    names = {"run", *SUBCOMMANDS}
    if not arguments:
        # A bare `oralstream` is someone finding out what it does: the help, on stdout, exit 2
        # (argparse's status for a missing argument; scripts never run it bare).
        build_parser().print_help()
        return EXIT_ERROR
    if arguments[0] not in names and arguments[0] not in ("-h", "--help", "--version"):
        arguments.insert(0, "run")
    _quiet_native_logs()
    try:
        args = build_parser([arguments[0]] if arguments[0] in names else None).parse_args(arguments)
        args.process_entry = argv is None  # this process's own command, not a call from Python
        status = args.handler(args)
        sys.stdout.flush()  # a closed stdout pipe surfaces here, inside this try, not at exit
        return status
    except StoppedBySignal as stopped:
        print(f"{PROG}: {stopped}", file=sys.stderr)
        return stopped.status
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
