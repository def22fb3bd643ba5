"""``oralstream batch``: re-process an archive of recordings on a Dask cluster.

::

    oralstream batch INPUT... --out DIR [--workers N | --scheduler tcp://HOST:8786] [--config FILE] [--rrd]

Each input (a recording or video; a folder or glob of them) is one Dask task, which runs
it through :func:`stream.pipeline.run_pipeline` as ``oralstream --source X --pace asap
--headless --mcap DIR/<name>.mcap [--rrd DIR/<name>.rrd]`` does: the same source factory,
sinks and stages, so the outputs are what the command writes.  Dask is the optional
``cluster`` extra (``pip install -e ".[cluster]"``); by default a ``LocalCluster`` of
``--workers`` single-threaded worker processes, with OpenCV's and the BLAS/OpenMP thread
pools capped to one thread each so N workers use N cores.

Decisions:

* **Names.** A recording's outputs are named by its file stem; inputs sharing a stem
  (``a/x.avi``, ``b/x.avi``) are each named ``<stem>-<8 hex digits of the sha256 of its
  resolved path>``, so neither overwrites the other and each keeps its name from run to
  run.  The same file given twice runs once.  An input inside ``--out`` is refused (its
  output could replace it).
* **Idempotence.** The outputs go through the project's output guard
  (:mod:`stream.outputs`, as ``oralstream run``'s): written as ``DIR/<name>.mcap.part``
  (locked) and renamed into place when complete; the manifest ``DIR/<name>.done.json``
  (input sha256, configuration hash, code digest, outputs, summary row) is written last,
  the same way.  A recording whose manifest matches the input's content, the
  configuration and the code, with its outputs present at their recorded sizes, is
  ``skipped``; anything else re-runs it, after removing its old manifest; a killed batch's
  ``.part`` files are taken over (they are regenerated from inputs that are still there).
  So a killed batch leaves nothing that looks done but is not, and a rerun redoes only
  what was not finished.
* **Safety.** Before any work, every output (recordings, manifests, ``summary.csv``) is
  checked against every input as the same file, by path, symlink or hard link (exit 2),
  and ``DIR`` itself is locked (``fcntl.flock``) for the whole batch: a second batch on
  the same ``DIR`` exits 2 naming the first one's pid.
* **Failures** are isolated: an input that cannot be opened or read gets ``failed`` with
  the one-line reason the CLI would print, and no outputs; the others go on.  The exit
  status is 1 if any input failed, else 0 (130 / 143 after SIGINT / SIGTERM).
* **Summary.** ``DIR/summary.csv`` (:data:`COLUMNS`), rewritten as each recording
  finishes, and printed at the end.  Where the input has a truth file beside it
  (``<stem>.truth.jsonl``) the accuracy columns are filled (:mod:`stream.truth`);
  where its folder's ``accuracy.toml`` has floors for it, ``floors`` says whether the run
  keeps them; where it has a golden made from that very file (``<stem>.golden.jsonl``,
  :mod:`stream.regress`), ``golden`` says whether the run still matches it: the checks
  of ``oralstream regress``, over a batch.
* The code digest is the sha256 of the ``sfs``, ``nav`` and ``stream`` sources, so a new
  model or any code change re-runs everything.  Inputs and ``DIR`` must be on a file
  system every worker sees (on a cluster: a shared one).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import glob
import hashlib
import io
import json
import math
import os
import signal
import socket
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from stream.config import AppConfig, load_config
from stream.console import Console
from stream.errors import ConfigError, StreamError
from stream.frame import Frame
from stream.outputs import check_outputs, locked_folder, numbered_sibling, reserved_outputs, write_text_output

#: Format tag of the manifests; bump it when their meaning changes.
MANIFEST_FORMAT = "oralstream-batch/1"
MANIFEST_SUFFIX = ".done.json"
SUMMARY_NAME = "summary.csv"
#: Inputs a folder or glob contributes: recordings and videos.
RECORDING_SUFFIXES = (".mcap",)
#: Columns of summary.csv, in order.  The accuracy columns are those of :class:`stream.truth.Accuracy`.
COLUMNS = ("recording", "name", "frames", "status", "reason", "fps", "valid", "mean_confidence",
           "lumen_error_median_deg", "lumen_error_p90_deg", "valid_in_view", "hazard_valid", "blind_advance",
           "depth_r", "floors", "golden", "seconds")
#: Environment of each local worker process before it imports numpy or OpenCV: one thread per pool.
THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
#: Exit statuses.
EXIT_FAILED = 1
#: Seconds to wait for the scheduler named by ``--scheduler`` to answer.
SCHEDULER_TIMEOUT_S = 10.0

_PACKAGES = ("sfs", "nav", "stream")


# --- Output files: through the project's output guard (stream.outputs) -------------------------

def _flag(final: Path) -> str:
    """How an output is named in messages: ``--out x.mcap``."""
    return f"--out {final.name}"


def _output_format(final: Path) -> str:
    """The format an output of the batch writes (a key of :data:`stream.outputs.FORMATS`)."""
    if final.name == SUMMARY_NAME:
        return "summary"
    if final.name.endswith(MANIFEST_SUFFIX):
        return "json"
    return final.suffix[1:]  # "mcap" or "rrd"


def _check_clashes(out_dir: Path, paths: Sequence[Path], jobs: Sequence[Job], *, force: bool) -> None:
    """No output of the batch is one of its inputs (by path, symlink or hard link) or another output,
    and none is an existing file of another kind (a user's notes named like an output), unless ``force``."""
    finals = [out_dir / SUMMARY_NAME]
    for job in jobs:
        finals += [*_outputs(job).values(), out_dir / f"{job.name}{MANIFEST_SUFFIX}"]
    check_outputs(inputs={f"batch input {position + 1}": path for position, path in enumerate(paths)},
                  outputs={_flag(final): final for final in finals},
                  formats={_flag(final): _output_format(final) for final in finals}, force=force)
    if jobs and jobs[0].rrd and jobs[0].config.sinks.rrd_segment_minutes:
        # One job's later .rrd segments (clip.001.rrd) must not be another job's .rrd (input clip.001.avi).
        rrds = {str(final) for job in jobs for kind, final in _outputs(job).items() if kind == "rrd"}
        for final in finals:
            stem, dot, number = final.stem.rpartition(".")
            base = final.with_name(f"{stem}{final.suffix}")
            if dot and number.isdigit() and len(number) == 3 and str(base) in rrds \
                    and numbered_sibling(base, int(number)) == final:
                raise ConfigError(f"{_flag(final)} {str(final)!r} has the name of the later .rrd segment "
                                  f"{int(number)} of {_flag(base)}; rename one of the inputs, or set "
                                  f"[sinks] rrd_segment_minutes = 0 (one .rrd file each)")


# --- Inputs ---------------------------------------------------------------------------------------

def _recording_suffixes() -> frozenset[str]:
    from stream.sources import VIDEO_SUFFIXES

    return frozenset(VIDEO_SUFFIXES | set(RECORDING_SUFFIXES))


def expand_inputs(inputs: Sequence[str]) -> list[Path]:
    """The recordings named by ``inputs``: files, folders (their recordings and videos) and globs.

    Returns each file once, in the order given (a folder's and a glob's files sorted).

    Raises
    ------
    ConfigError
        An input that does not exist or matches nothing, or a folder without recordings.
    """
    suffixes = _recording_suffixes()
    found: list[Path] = []
    for text in inputs:
        if glob.has_magic(text):
            matches = sorted(Path(p) for p in glob.glob(text, recursive=True))
            files = [p for p in matches if p.is_file() and p.suffix.lower() in suffixes]
            if not files:
                raise ConfigError(f"batch input {text!r} matches no recording or video; pass files, folders or "
                                  f"globs of {', '.join(sorted(suffixes))} files")
        elif Path(text).is_dir():
            # Hidden files are left out, as globs leave them out (a killed batch's temporary files are hidden).
            files = sorted(p for p in Path(text).iterdir()
                           if p.is_file() and p.suffix.lower() in suffixes and not p.name.startswith("."))
            if not files:
                raise ConfigError(f"batch input folder {text!r} holds no recording or video "
                                  f"({', '.join(sorted(suffixes))}); pass a folder that does")
        elif Path(text).is_file():
            files = [Path(text)]
        elif os.path.lexists(text):
            raise ConfigError(f"batch input {text!r} is not a regular file (a pipe, socket, device or broken link); "
                              f"pass recordings or videos, or folders or globs of them")
        else:
            raise ConfigError(f"batch input {text!r} does not exist; pass an existing file, folder or glob")
        found.extend(files)
    unique: dict[Path, Path] = {}
    for path in found:
        unique.setdefault(path.resolve(), path)
    return list(unique.values())


def output_names(paths: Sequence[Path]) -> list[str]:
    """The output name of each input: its stem, or ``<stem>-<hash of its resolved path>`` when stems clash."""
    stems = [p.stem for p in paths]
    return [stem if stems.count(stem) == 1 else
            f"{stem}-{hashlib.sha256(str(p.resolve()).encode()).hexdigest()[:8]}" for stem, p in zip(stems, paths,
                                                                                                   strict=True)]


def _check_out(out: Path, inputs: Sequence[Path]) -> None:
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {str(out)!r} is not a folder; pass a folder for the outputs (it is created)")
    resolved = out.resolve()
    for path in inputs:
        if path.resolve().is_relative_to(resolved):
            raise ConfigError(f"batch input {str(path)!r} is inside --out {str(out)!r}, where outputs could "
                              "replace it; pass an output folder apart from the inputs")


# --- Fingerprints ---------------------------------------------------------------------------------

def file_sha256(path: str | Path) -> str:
    """sha256 of a file's content (read in 1 MiB blocks)."""
    digest = hashlib.sha256()
    with Path(path).open("rb") as f:
        while block := f.read(1 << 20):
            digest.update(block)
    return digest.hexdigest()


def config_hash(config: AppConfig, *, rrd: bool) -> str:
    """sha256 of the settings the outputs depend on: every section, the sinks' paths left out."""
    sinks = {"jpeg_quality": config.sinks.jpeg_quality, "rrd": rrd}
    data = {**{name: dataclasses.asdict(getattr(config, name)) for name in ("source", "sfs", "nav")},
            "max_frames": config.pipeline.max_frames, "sinks": sinks}
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()


def code_digest() -> str:
    """sha256 over the Python sources of ``sfs``, ``nav`` and ``stream`` (names and contents)."""
    digest = hashlib.sha256()
    root = Path(__file__).resolve().parents[1]
    for package in _PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            digest.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()


# --- One recording (runs on a worker) ------------------------------------------------------------

@dataclass(frozen=True, slots=True)
class Job:
    """One recording to process.

    Attributes
    ----------
    source : str
        The input file.
    name : str
        Its output name (``DIR/<name>.mcap``).
    out : str
        The output folder.
    config : AppConfig
        The run's configuration (its sinks are set per recording).
    rrd : bool
        Also write ``DIR/<name>.rrd``.
    config_hash, code : str
        :func:`config_hash` and :func:`code_digest`, computed once on the client.
    """

    source: str
    name: str
    out: str
    config: AppConfig
    rrd: bool
    config_hash: str
    code: str


@dataclass(frozen=True, slots=True)
class Outcome:
    """What a task returns: the summary row and the warnings of the run."""

    row: dict[str, Any]
    warnings: tuple[str, ...] = ()


class _CommandCollector:
    """A sink keeping what the summary needs of each frame: the golden figures when they are needed, else
    ``valid`` and ``confidence`` alone (a long recording's figures would not fit in memory)."""

    name = "batch-summary"

    def __init__(self, *, figures: bool) -> None:
        self.figures = figures
        self.frames: list[dict[str, Any]] = []

    def write(self, frame: Frame) -> None:
        if self.figures:
            from stream.regress import frame_figures

            self.frames.append(frame_figures(frame))
        elif frame.nav is not None:
            self.frames.append({"valid": frame.nav.valid, "confidence": frame.nav.confidence})

    def close(self) -> None:
        """Nothing to flush."""


def _cap_threads() -> None:
    import cv2

    cv2.setNumThreads(1)


def _outputs(job: Job) -> dict[str, Path]:
    out = Path(job.out)
    names = {"mcap": out / f"{job.name}.mcap"}
    if job.rrd:
        names["rrd"] = out / f"{job.name}.rrd"
    return names


def _skip_row(job: Job, manifest_path: Path, input_sha: str) -> dict[str, Any] | None:
    """The row of a finished, still valid run of ``job``, or None when it must run."""
    try:
        manifest = json.loads(manifest_path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    expected = {"format": MANIFEST_FORMAT, "input_sha256": input_sha, "config_hash": job.config_hash,
                "code": job.code}
    if any(manifest.get(key) != value for key, value in expected.items()):
        return None
    outputs = manifest.get("outputs", {})
    wanted = {kind: path.name for kind, path in _outputs(job).items()}
    if {kind: entry.get("file") for kind, entry in outputs.items()} != wanted:
        return None
    for entry in outputs.values():
        path = Path(job.out) / entry["file"]
        if not path.is_file() or path.stat().st_size != entry["bytes"]:
            return None
    return {**manifest["row"], "status": "skipped"}


def _golden_column(source: Path, figures: list[dict[str, Any]], config: AppConfig) -> str:
    from stream.regress import compare_figures, config_changes, golden_path, read_golden

    path = golden_path(source)
    if not path.is_file():
        return ""
    header, expected = read_golden(path)
    if header.get("recording") != source.name:
        return ""  # a golden of another file of the clip (the .mcap of an .avi): not comparable
    comparison = compare_figures(expected, figures, recording=source.name)
    if comparison.ok:
        return "match"
    first = comparison.mismatches[0].describe() if comparison.mismatches else \
        f"{comparison.frames_got} frames, golden {comparison.frames_expected}"
    changes = config_changes(header.get("config", {}), config)
    return f"MISMATCH: {first}" + (f"; settings changed since the golden: {'; '.join(changes)}" if changes else "")


def _mean(values: list[float]) -> float:
    finite = [v for v in values if math.isfinite(v)]
    return sum(finite) / len(finite) if finite else math.nan


def _summary_row(job: Job, collector: _CommandCollector, stats: dict[str, Any], warn: Callable[[str], None]
                 ) -> dict[str, Any]:
    """The row of a finished run.  A truth, floors or golden file that does not fit the run is warned about
    and its columns left empty: the outputs are good."""
    from stream.regress import GoldenError
    from stream.truth import TruthError

    frames = collector.frames
    row: dict[str, Any] = {"frames": stats["frames"], "fps": stats["fps"],
                           "valid": _mean([float(f["valid"]) for f in frames if f["valid"] is not None]),
                           "mean_confidence": _mean([f["confidence"] if f["confidence"] is not None else math.nan
                                                     for f in frames])}
    if collector.figures:
        try:
            row.update(_truth_and_golden(Path(job.source), frames, job.config))
        except (TruthError, GoldenError) as error:
            warn(f"not scored against its truth or golden: {error}")
    return row


def _truth_and_golden(source: Path, figures: list[dict[str, Any]], config: AppConfig) -> dict[str, Any]:
    """The accuracy, floors and golden columns of a run of ``source`` (``oralstream regress``'s checks)."""
    from stream.truth import floors_path, has_truth, read_floors, read_truth, score, shortfalls, truth_path

    columns: dict[str, Any] = {}
    truth = truth_path(source)
    if has_truth(source):
        accuracy = score(figures, read_truth(truth))
        columns.update(accuracy.as_dict())
        floors = read_floors(floors_path(source.parent))
        if source.name in floors.recordings:
            below = shortfalls(accuracy, floors.recordings[source.name], floors.tolerances)
            columns["floors"] = "BELOW: " + "; ".join(s.describe() for s in below) if below else "kept"
    columns["golden"] = _golden_column(source, figures, config)
    return columns


def _needs_figures(source: Path) -> bool:
    from stream.regress import golden_path
    from stream.truth import has_truth

    return has_truth(source) or golden_path(source).is_file()


def run_job(job: Job) -> Outcome:
    """Process one recording (the Dask task): skip it if done, else run it and publish its outputs.

    Errors of the input, the configuration or the outputs (one being written by another run
    too) become a ``failed`` row with the CLI's one-line message; the temporary files are
    removed.  Anything else propagates (a bug), and the client reports it as a failure of
    this recording.
    """
    from nav.errors import NavError
    from sfs.errors import SFSError
    from stream.pipeline import run_pipeline
    from stream.sinks import open_sinks
    from stream.sources import open_source

    _cap_threads()
    started = time.monotonic()
    base = {"recording": job.source, "name": job.name}
    manifest_path = Path(job.out) / f"{job.name}{MANIFEST_SUFFIX}"
    warnings: list[str] = []
    try:
        input_sha = file_sha256(job.source)
    except OSError as error:
        return Outcome({**base, "frames": 0, "status": "failed",
                        "reason": f"batch input {job.source!r} cannot be read ({error.strerror}); check it"})
    done = _skip_row(job, manifest_path, input_sha)
    if done is not None:
        return Outcome({**done, **base, "reason": ""})
    manifest_path.unlink(missing_ok=True)
    finals = _outputs(job)
    collector = _CommandCollector(figures=_needs_figures(Path(job.source)))
    try:
        planned = check_outputs(inputs={"batch input": job.source},
                                outputs={_flag(final): final for final in finals.values()},
                                formats={_flag(final): _output_format(final) for final in finals.values()},
                                force=job.config.sinks.force)
        # Any error leaves the previous outputs as they were and removes the temporary files (nothing is kept).
        with reserved_outputs(planned, take_over_leftovers=True) as reserved:
            parts = {kind: reserved.part(_flag(final)) for kind, final in finals.items()}
            config = dataclasses.replace(
                job.config, pipeline=dataclasses.replace(job.config.pipeline, pace="asap"),
                sinks=dataclasses.replace(job.config.sinks, mcap=str(parts["mcap"]),
                                          rrd=str(parts["rrd"]) if "rrd" in parts else None,
                                          connect=None, serve=False, headless=True))
            # What `oralstream --source X` does inside run_pipeline (the source factory, then the
            # sinks of config.sinks), done here so that the summary's collector rides along.
            with ExitStack() as owned:
                source = open_source(job.source, config.source, log=warnings.append)
                owned.callback(source.close)
                sinks = open_sinks(config, log=warnings.append, live=source.live)
                for sink in sinks:
                    owned.callback(sink.close)  # closing is idempotent: the pipeline closes them first
                result = run_pipeline(config, source=source, sinks=[*sinks, collector], log=warnings.append)
            if result.sink_failures:
                failure = result.sink_failures[0]
                raise _OutputLost(f"{failure.sink} output failed: {failure.reason}")
            row = {**base, **_summary_row(job, collector, result.stats, warnings.append), "status": "ok",
                   "reason": ""}
    except (StreamError, SFSError, NavError, _OutputLost) as error:
        return Outcome({**base, "frames": 0, "status": "failed", "reason": str(error)}, tuple(warnings))
    row["seconds"] = time.monotonic() - started
    outputs = {kind: {"file": final.name, "bytes": final.stat().st_size} for kind, final in finals.items()}
    manifest = {"format": MANIFEST_FORMAT, "input": str(Path(job.source).resolve()), "input_sha256": input_sha,
                "config_hash": job.config_hash, "code": job.code, "outputs": outputs, "row": _jsonable(row)}
    write_text_output(manifest_path, json.dumps(manifest, indent=1, allow_nan=False) + "\n",
                      flag=_flag(manifest_path), take_over_leftover=True)
    return Outcome(row, tuple(warnings))


class _OutputLost(Exception):
    """A sink lost its output during the run (the recording counts as failed)."""


def _jsonable(row: dict[str, Any]) -> dict[str, Any]:
    return {k: None if isinstance(v, float) and not math.isfinite(v) else v for k, v in row.items()}


# --- The batch (client side) ---------------------------------------------------------------------

def _format(value: Any) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return ""
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def summary_csv(rows: Sequence[dict[str, Any]]) -> str:
    """The rows as CSV text with :data:`COLUMNS` (empty cells: not measured)."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(COLUMNS)
    for row in rows:
        writer.writerow([_format(row.get(column)) for column in COLUMNS])
    return buffer.getvalue()


def summary_table(rows: Sequence[dict[str, Any]]) -> str:
    """The summary as an aligned text table (the ``reason``, ``floors`` and ``golden`` cells last: they are long)."""
    long = ("reason", "floors", "golden")
    columns = [c for c in COLUMNS if c not in ("recording", *long)]
    cells = [[_format(row.get(c)) for c in columns] for row in rows]
    widths = [max([len(c), *(len(r[i]) for r in cells)]) for i, c in enumerate(columns)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(columns, widths, strict=True)).rstrip()]
    for row, cell in zip(rows, cells, strict=True):
        line = "  ".join(v.ljust(w) for v, w in zip(cell, widths, strict=True)).rstrip()
        extra = "; ".join(f"{key}: {row[key]}" for key in long if row.get(key))
        lines.append(f"{line}  {extra}".rstrip())
    return "\n".join(lines)


@contextmanager
def _stop_on_signals(stop: threading.Event, reason: list[str]) -> Iterator[None]:
    """SIGINT, SIGTERM or another stop signal (:func:`stream.pipeline.stop_signals`) stops the batch: no
    new recordings, the running ones are cancelled; a second one interrupts at once (the CLI exits 130
    without waiting for the cluster to stop its workers)."""
    from stream.pipeline import stop_signals

    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, _frame: object) -> None:
        if stop.is_set():
            raise KeyboardInterrupt
        reason.append(signal.Signals(signum).name)
        stop.set()

    previous = {signum: signal.signal(signum, handler) for signum in stop_signals()}
    try:
        yield
    finally:
        for signum, old in previous.items():
            signal.signal(signum, old)


def _import_dask() -> Any:
    try:
        import distributed
    except ImportError:
        raise ConfigError("oralstream batch needs Dask distributed, which is not installed; install the extra: "
                          "pip install -e \".[cluster]\"") from None
    return distributed


def _default_workers() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


#: ``--workers`` may ask for at most this many local worker processes per core this process may run on:
#: each is single-threaded (one core's work), so more only share the cores, and each holds its own
#: interpreter, OpenCV and the cores' arrays (a few hundred MiB); a huge count (``--workers 1000000``)
#: would start that many processes.  4x leaves room for workers waiting on their disk.
MAX_WORKERS_PER_CORE = 4


#: The Dask transports ``--scheduler`` may name (a bare HOST:PORT is ``tcp``).
SCHEDULER_SCHEMES = ("tcp", "tls", "ws", "wss", "ucx")


def _check_scheduler(scheduler: str) -> None:
    """Fail in one line on a ``--scheduler`` that is malformed or whose host does not resolve.

    Checked before any work: Dask's own parser raised a ``ValueError`` traceback for a
    malformed address, and a port or host that cannot be reached cost its 10 s timeout.
    """
    from distributed.comm.addressing import parse_address, parse_host_port

    example = "pass the scheduler's address, e.g. --scheduler tcp://127.0.0.1:8786 (IPv6: tcp://[::1]:8786)"
    scheme, location = parse_address(scheduler, strict=False)
    if scheme not in SCHEDULER_SCHEMES:
        raise ConfigError(f"--scheduler {scheduler!r}: {scheme!r} is not a Dask transport "
                          f"({', '.join(SCHEDULER_SCHEMES)}); {example}")
    try:
        host, port = parse_host_port(location)
    except ValueError as error:
        raise ConfigError(f"--scheduler {scheduler!r} is not HOST:PORT ({error}); {example}") from None
    if not (isinstance(port, int) and 1 <= port <= 65535):
        raise ConfigError(f"--scheduler {scheduler!r}: port {port} is not in 1..65535; {example}")
    try:
        socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except (OSError, UnicodeError) as error:
        raise ConfigError(f"--scheduler {scheduler!r}: host {host!r} does not resolve "
                          f"({getattr(error, 'strerror', None) or error}); pass an IP address or a resolvable host "
                          "name") from None


@contextmanager
def _client(*, workers: int | None, scheduler: str | None) -> Iterator[Any]:
    """A Dask client: of the cluster at ``scheduler``, or of a LocalCluster of ``workers`` processes."""
    distributed = _import_dask()
    if scheduler is not None:
        try:
            client = distributed.Client(scheduler, timeout=f"{SCHEDULER_TIMEOUT_S}s")
        except (OSError, TimeoutError) as error:
            raise ConfigError(f"--scheduler {scheduler!r}: no Dask scheduler answered ({error}); start one "
                              "(dask scheduler) or pass its tcp://HOST:8786 address") from None
        with client:
            yield client
        return
    import dask

    # Each worker process gets one thread for tasks and single-threaded numerical pools, set
    # before it imports numpy (the nanny's environment), so N workers keep to N cores.  The
    # scheduler, the workers and the (bare) dashboard listen on loopback only: a Dask scheduler
    # runs whatever it is sent, so it is never exposed to the network here.
    with dask.config.set({"distributed.nanny.pre-spawn-environ": THREAD_ENV}):
        with _workers_ignore_sigint():
            cluster = distributed.LocalCluster(n_workers=workers or _default_workers(), threads_per_worker=1,
                                               processes=True, dashboard_address="127.0.0.1:0", silence_logs=40)
        with cluster, distributed.Client(cluster) as client:
            yield client


@contextmanager
def _workers_ignore_sigint() -> Iterator[None]:
    """Start worker processes with SIGINT ignored, then restore this process's handler.

    Ctrl-C reaches every process of the terminal's group: the batch stops its cluster itself,
    and workers that took the signal would die mid-write with tracebacks.  An ignored signal
    stays ignored across exec, and Python keeps it so (it installs its KeyboardInterrupt
    handler only over the default).
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


@dataclass(frozen=True, slots=True)
class BatchResult:
    """The rows of a batch, in input order, and why it stopped (``"end"``, ``"SIGINT"``, ``"SIGTERM"``)."""

    rows: tuple[dict[str, Any], ...]
    stop_reason: str = "end"

    @property
    def exit_code(self) -> int:
        """128 + the signal's number after a signal (130 SIGINT, 143 SIGTERM), 1 if any recording failed, else 0."""
        if self.stop_reason.startswith("SIG"):
            return 128 + int(signal.Signals[self.stop_reason])
        return EXIT_FAILED if any(row["status"] == "failed" for row in self.rows) else 0


class _Progress:
    """The batch's progress line in the style of the run's (stream.console): counts and frames per second."""

    def __init__(self, console: Console, total: int) -> None:
        self._console = console
        self._total = total
        self._started = time.monotonic()
        self.counts = {"ok": 0, "failed": 0, "skipped": 0}
        self.frames = 0

    def add(self, row: dict[str, Any]) -> None:
        self.counts[row["status"]] += 1
        if row["status"] == "ok":
            self.frames += int(row["frames"])
        self.show(force=sum(self.counts.values()) == self._total)

    def show(self, *, force: bool = False) -> None:
        elapsed = time.monotonic() - self._started
        done = sum(self.counts.values())
        self._console.status(f"oralstream batch: {done}/{self._total} recordings  {self.counts['ok']} ok  "
                             f"{self.counts['failed']} failed  {self.counts['skipped']} skipped  "
                             f"{self.frames / elapsed if elapsed > 0 else 0.0:5.1f} fps", force=force)


def run_batch(inputs: Sequence[str], *, out: str | Path, config: AppConfig, rrd: bool = False,
              workers: int | None = None, scheduler: str | None = None,
              console: Console | None = None) -> BatchResult:
    """Process every input on Dask; write the outputs, the manifests and ``summary.csv`` into ``out``.

    Parameters
    ----------
    inputs : sequence of str
        Files, folders and globs (:func:`expand_inputs`).
    out : str or Path
        Output folder (created).
    config : AppConfig
        Configuration of every run; pacing is always ``asap``, the sinks are set per recording.
    rrd : bool
        Also write each recording's .rrd.
    workers : int or None
        Size of the local cluster (default: the cores this process may use); not with ``scheduler``.
    scheduler : str or None
        Address of an existing Dask scheduler to use instead.
    console : Console or None
        Progress line and warnings (none when None).

    Raises
    ------
    ConfigError
        Bad inputs, ``--out``, ``--workers``, a missing Dask, an unreachable scheduler, an
        output that is an input (by path, symlink or hard link), or an existing file in ``out``
        named like an output but of another kind (unless ``config.sinks.force``); before any work.
    SinkError
        Another batch is writing into ``out`` (naming its pid); before any work.
    """
    if workers is not None and scheduler is not None:
        raise ConfigError("--workers sizes a local cluster and --scheduler uses an existing one; drop one of them")
    if workers is not None and workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}; pass the number of worker processes")
    if workers is not None and workers > MAX_WORKERS_PER_CORE * _default_workers():
        raise ConfigError(f"--workers {workers} is over {MAX_WORKERS_PER_CORE} single-threaded processes per core "
                          f"of the {_default_workers()} this machine gives the batch; pass at most "
                          f"{MAX_WORKERS_PER_CORE * _default_workers()} (or none: one per core), or --scheduler for "
                          "a larger cluster")
    paths = expand_inputs(inputs)
    out_dir = Path(out)
    _check_out(out_dir, paths)
    _import_dask()
    if scheduler is not None:
        _check_scheduler(scheduler)
    out_dir.mkdir(parents=True, exist_ok=True)
    with locked_folder(out_dir, flag="--out"):
        digest, settings = code_digest(), config_hash(config, rrd=rrd)
        jobs = [Job(source=str(path), name=name, out=str(out_dir), config=config, rrd=rrd, config_hash=settings,
                    code=digest) for path, name in zip(paths, output_names(paths), strict=True)]
        _check_clashes(out_dir, paths, jobs, force=config.sinks.force)
        return _run_jobs(jobs, out_dir, workers=workers, scheduler=scheduler, console=console)


def _run_jobs(jobs: Sequence[Job], out_dir: Path, *, workers: int | None, scheduler: str | None,
              console: Console | None) -> BatchResult:
    """Submit every job, collect the rows as they finish (rewriting ``summary.csv``), stop on a signal."""
    rows: list[dict[str, Any] | None] = [None] * len(jobs)
    stop, reason = threading.Event(), []
    progress = _Progress(console, len(jobs)) if console is not None else None
    with _stop_on_signals(stop, reason), _client(workers=workers, scheduler=scheduler) as client:
        from distributed import as_completed

        # One task per recording, never retried elsewhere on an error (a bad input fails once), and
        # not held as a "pure" result by Dask: a rerun must look at the files again.
        futures = {client.submit(run_job, job, key=f"oralstream-batch-{job.name}-{uuid.uuid4().hex[:8]}",
                                 retries=0, pure=False): position for position, job in enumerate(jobs)}
        pending = as_completed(futures, with_results=False)
        if progress is not None:
            progress.show(force=True)
        while not stop.is_set() and not pending.is_empty():
            batch = pending.next_batch(block=False)
            if not batch:
                stop.wait(0.1)
                continue
            for future in batch:
                position = futures[future]
                rows[position] = _row_of(future, jobs[position], console)
                if progress is not None:
                    progress.add(rows[position])
                write_text_output(out_dir / SUMMARY_NAME, summary_csv([r for r in rows if r is not None]),
                                  flag=_flag(out_dir / SUMMARY_NAME), take_over_leftover=True)
        if stop.is_set():
            client.cancel(list(futures))
    if console is not None:
        console.end_line()
    finished = tuple(row for row in rows if row is not None)
    return BatchResult(rows=finished, stop_reason=reason[0] if reason else "end")


def _row_of(future: Any, job: Job, console: Console | None) -> dict[str, Any]:
    """A finished task's row; a task that raised (a bug, a worker that died) is a failed row saying so."""
    try:
        outcome: Outcome = future.result()
    except Exception as error:
        first = str(error).splitlines()[0] if str(error) else ""
        return {"recording": job.source, "name": job.name, "frames": 0, "status": "failed",
                "reason": f"{type(error).__name__}: {first}"}
    if console is not None:
        for warning in outcome.warnings:
            console.warn(f"{job.name}: {warning}")
    return outcome.row


# --- Command line ---------------------------------------------------------------------------------

def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``oralstream batch``."""
    parser = subparsers.add_parser(
        "batch", help="re-process many recordings on a Dask cluster (needs the 'cluster' extra)",
        description="Run every input through the pipeline as `oralstream --source X --pace asap` does, one Dask "
                    "task each, writing DIR/<name>.mcap (and .rrd), a manifest per recording and DIR/summary.csv. "
                    "Finished recordings whose input, configuration and code are unchanged are skipped. Exit 1 if "
                    "any input failed.")
    parser.add_argument("inputs", nargs="+", metavar="INPUT", help="recordings or videos, or folders and globs of "
                                                                   "them")
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder (created)")
    cluster = parser.add_mutually_exclusive_group()
    cluster.add_argument("--workers", type=int, metavar="N", help="worker processes of the local cluster "
                                                                  "(default: the cores)")
    cluster.add_argument("--scheduler", metavar="ADDRESS", help="use the Dask cluster at this scheduler, e.g. "
                                                                "tcp://HOST:8786")
    parser.add_argument("--config", metavar="FILE.toml", help="settings file of every run")
    parser.add_argument("--rrd", action="store_true", help="also write DIR/<name>.rrd")
    parser.add_argument("--quiet", action="store_true", help="no progress line and no table")
    parser.add_argument("--force", action="store_true", default=None,
                        help="replace files in DIR named like an output even if they are not of its kind "
                             "(default: refuse, leaving them untouched; settings file: [sinks] force)")
    return parser


def run(args: argparse.Namespace) -> int:
    """Run ``oralstream batch``; print the summary table; return the exit status."""
    config = load_config(args.config)
    if args.force:
        config = dataclasses.replace(config, sinks=dataclasses.replace(config.sinks, force=True))
    console = Console(sys.stderr, quiet=args.quiet)
    result = run_batch(args.inputs, out=args.out, config=config, rrd=args.rrd, workers=args.workers,
                       scheduler=args.scheduler, console=console)
    if not args.quiet:
        print(summary_table(result.rows))
        if result.stop_reason != "end":
            print(f"oralstream batch: stopped by {result.stop_reason}; {len(result.rows)} recordings finished, "
                  "run the same command again to resume")
    return result.exit_code


__all__ = ["COLUMNS", "BatchResult", "Job", "Outcome", "code_digest", "config_hash", "expand_inputs",
           "file_sha256", "output_names", "run_batch", "run_job", "summary_csv", "summary_table"]
