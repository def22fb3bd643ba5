"""Soak: a long asap playback through the real ``oralstream`` command, with both sinks, memory sampled.

Writes a long synthetic endoscope clip (MJPG ``.avi`` at 30 fps; views of the paper's oral
elbow rendered by :mod:`sfs.render`, swept sideways and stepped along the tube so the depth
and the steering command keep changing), then runs::

    python -m stream --source clip.avi --pace asap --headless --mcap soak.mcap --rrd soak.rrd
                     --stats-json soak.json

in a child process and samples the resident set size of its process tree (``VmRSS`` of
``/proc/<pid>/status`` summed over the command and its descendants: the Rerun sink logs
from a process of its own) each time it prints a progress line (every 5 s when stderr is a
pipe; the line carries the frame count, so every sample is ``(frames, RSS)``).  The peak is
the largest sample.  Printed:

* RSS at the first progress line (start), after the warm-up (``--warmup`` of the frames:
  caches, the Rerun and MCAP writers' first buffers), at the peak and at the last line;
* the slope of RSS against frames after the warm-up (least squares, KiB per 1000 frames)
  and the growth after warm-up (last sample minus the first one after the warm-up);
* the verdict against ``--bound``: the slope after the warm-up must stay below it, in KiB
  per 1000 frames (the default, 1311, is 64 MiB over 50,000 frames, 1.3 KiB a frame; a leak
  of one depth map per frame at 160x120 would be 75 KiB a frame).  A slope, not the growth,
  so that a short run is judged by the same rate as the full soak;
* what reached the outputs: frames per MCAP topic (read back front to back with
  :func:`stream.mcap_tools.inspect_mcap`), the .rrd segments (``soak.rrd``, ``soak.001.rrd``, ...: one
  per ``sinks.rrd_segment_minutes`` of media) and their size, and ``rerun rrd verify`` (footers
  checked) of each segment, drops reported by the sinks.

Run from the repository root (the default is the full soak, ~30 min of media time)::

    nice -n 10 python benchmarks/soak.py                      # 50,000 frames at 160x120
    python benchmarks/soak.py --frames 3000 --json out.json   # the slow test's short version

The clip and the outputs go to a temporary folder that is removed at the end (``--keep`` keeps
it).  Exit status: 0 when the run ended normally, every output is complete and the growth is
within the bound; 1 otherwise.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from sfs.render import ElbowScene, EndoscopeCamera, TipPose, render_elbow  # noqa: E402
from stream.mcap_tools import inspect_mcap  # noqa: E402

FPS = 30.0
#: Positions of the tip along the tube (mm); the clip steps through them, one per sweep.
TIP_POSITIONS_MM = (6.0, 10.0, 14.0, 18.0)
#: ``--sinks`` choices: which outputs the run writes (the soak proper uses both).
SINKS = {"both": ("mcap", "rrd"), "mcap": ("mcap",), "rrd": ("rrd",), "none": ()}
_PROGRESS = re.compile(r"oralstream: (\d+) frames +[\d.]+ fps")


@dataclass(frozen=True)
class Sample:
    """One memory sample of the child: frames processed so far, seconds since start, RSS in KiB."""

    frames: int
    elapsed_s: float
    rss_kib: int


def write_clip(path: Path, *, frames: int, size: tuple[int, int]) -> None:
    """Write ``frames`` endoscope-like frames of ``size = (W, H)`` as MJPG at :data:`FPS`."""
    width, height = size
    camera = EndoscopeCamera(width=width, height=height)
    views = [render_elbow(ElbowScene(), camera, TipPose(s_mm=s), seed=0).image for s in TIP_POSITIONS_MM]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), FPS, size)
    if not writer.isOpened():
        raise SystemExit(f"soak: OpenCV cannot write MJPG to {path}")
    for index in range(frames):
        # One sweep across the image per view, then the next view along the tube.
        sweep, shift = divmod(index, width)
        writer.write(np.roll(views[sweep % len(views)], shift - width // 2, axis=1))
    writer.release()


def rss_kib(pid: int) -> int | None:
    """Resident set size of process ``pid`` in KiB, None once it has gone."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return None
    match = re.search(r"^VmRSS:\s+(\d+) kB", status, re.MULTILINE)
    return None if match is None else int(match.group(1))


def tree_rss_kib(pid: int) -> int | None:
    """Resident set size of process ``pid`` and all its descendants in KiB, None once ``pid`` has gone."""
    total = rss_kib(pid)
    if total is None:
        return None
    try:
        tasks = list(Path(f"/proc/{pid}/task").iterdir())
    except (FileNotFoundError, ProcessLookupError):
        return total
    for task in tasks:
        try:
            children = (task / "children").read_text().split()
        except (FileNotFoundError, ProcessLookupError):
            continue
        for child in children:
            total += tree_rss_kib(int(child)) or 0
    return total


def run_soak(clip: Path, out: Path, *, sinks: str) -> tuple[list[Sample], int, int, str]:
    """Run the command on ``clip`` with outputs in ``out``; (samples, exit status, peak KiB, stderr tail)."""
    env = dict(os.environ, PYTHONPATH=str(REPO))
    outputs = {"mcap": ["--mcap", str(out / "soak.mcap")], "rrd": ["--rrd", str(out / "soak.rrd")]}
    command = [sys.executable, "-m", "stream", "--source", str(clip), "--pace", "asap", "--headless",
               "--stats-json", str(out / "soak.json")]
    for name in SINKS[sinks]:
        command += outputs[name]
    start = time.monotonic()
    samples: list[Sample] = []
    other_lines: list[str] = []
    child = subprocess.Popen(command, cwd=REPO, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                             stderr=subprocess.PIPE, text=True)
    assert child.stderr is not None
    for line in child.stderr:
        match = _PROGRESS.match(line)
        rss = tree_rss_kib(child.pid)
        if match is not None and rss is not None:
            samples.append(Sample(frames=int(match.group(1)), elapsed_s=time.monotonic() - start, rss_kib=rss))
        else:
            other_lines.append(line.rstrip())
    status = child.wait()
    peak_kib = max((sample.rss_kib for sample in samples), default=0)
    return samples, status, peak_kib, "\n".join(other_lines[-12:])


def slope_kib_per_kframe(samples: list[Sample]) -> float:
    """Least-squares slope of RSS against frames, KiB per 1000 frames (NaN with fewer than 2 samples)."""
    if len(samples) < 2:
        return float("nan")
    frames = np.array([s.frames for s in samples], float)
    rss = np.array([s.rss_kib for s in samples], float)
    return float(np.polyfit(frames, rss, 1)[0] * 1000.0)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=50_000, help="frames in the clip (default 50000)")
    parser.add_argument("--size", default="160x120", help="frame size WxH (default 160x120)")
    parser.add_argument("--warmup", type=float, default=0.1, help="fraction of frames before the baseline")
    parser.add_argument("--bound", type=float, default=64 * 1024 / 50, metavar="KIB",
                        help="allowed RSS slope after warm-up, KiB per 1000 frames (default: 64 MiB per 50k)")
    parser.add_argument("--sinks", choices=SINKS, default="both",
                        help="outputs to write (default both; the others locate a growth)")
    parser.add_argument("--json", type=Path, help="also write the figures and samples here")
    parser.add_argument("--keep", action="store_true", help="keep the clip and the outputs")
    args = parser.parse_args()
    width, height = (int(v) for v in args.size.lower().split("x"))

    folder = Path(tempfile.mkdtemp(prefix="oralstream-soak-"))
    try:
        clip = folder / "clip.avi"
        began = time.monotonic()
        write_clip(clip, frames=args.frames, size=(width, height))
        print(f"soak: clip {args.frames} frames {width}x{height} at {FPS:g} fps "
              f"({args.frames / FPS / 60:.1f} min of media, {clip.stat().st_size / 2**20:.0f} MiB) "
              f"written in {time.monotonic() - began:.0f} s")
        samples, status, peak_kib, stderr_tail = run_soak(clip, folder, sinks=args.sinks)
        figures = summarize(samples, status=status, peak_kib=peak_kib, folder=folder, frames=args.frames,
                            warmup=args.warmup, bound=args.bound, sinks=SINKS[args.sinks])
        print(stderr_tail)
        for line in figures["lines"]:
            print(line)
        if args.json is not None:
            args.json.write_text(json.dumps({**figures, "samples": [asdict(s) for s in samples]}, indent=2) + "\n")
        if args.keep:
            print(f"soak: kept {folder}")
        return 0 if figures["ok"] else 1
    finally:
        if not args.keep:
            shutil.rmtree(folder, ignore_errors=True)


def summarize(samples: list[Sample], *, status: int, peak_kib: int, folder: Path, frames: int, warmup: float,
              bound: float, sinks: tuple[str, ...]) -> dict:
    """The figures printed and saved: memory, outputs and the verdict."""
    stats = json.loads((folder / "soak.json").read_text()) if (folder / "soak.json").exists() else {}
    info = inspect_mcap(folder / "soak.mcap") if (folder / "soak.mcap").exists() else None
    after = [s for s in samples if s.frames >= warmup * frames]
    start, base, end = (samples[0] if samples else None), (after[0] if after else None), \
        (samples[-1] if samples else None)
    growth_mib = (end.rss_kib - base.rss_kib) / 1024 if base and end else float("nan")
    slope = slope_kib_per_kframe(after)
    topic_counts = {t.topic: t.message_count for t in info.topics} if info else {}
    complete = bool(info and info.complete) or "mcap" not in sinks
    processed = stats.get("frames", 0)
    segments = sorted(folder.glob("soak*.rrd"))
    unverified = [segment.name for segment in segments if subprocess.run(
        [str(Path(sys.executable).parent / "rerun"), "rrd", "verify", str(segment)], capture_output=True,
        check=False).returncode != 0]
    ok = status == 0 and processed == frames and complete and slope <= bound and not unverified
    mib = 1024.0
    lines = [
        f"soak: exit status {status}; {processed} frames processed, {stats.get('dropped', 'n/a')} dropped by the "
        f"pipeline, {stats.get('fps', float('nan')):.1f} fps",
        f"soak: RSS start {start.rss_kib / mib:.1f} MiB (frame {start.frames}), after warm-up "
        f"{base.rss_kib / mib:.1f} MiB (frame {base.frames}), peak {peak_kib / mib:.1f} MiB, end "
        f"{end.rss_kib / mib:.1f} MiB (frame {end.frames}); {len(samples)} samples"
        if start and base and end else f"soak: only {len(samples)} memory samples",
        f"soak: after warm-up: growth {growth_mib:+.1f} MiB, slope {slope:+.1f} KiB per 1000 frames "
        f"(bound: slope <= {bound:.0f} KiB per 1000 frames)",
        f"soak: mcap {'complete' if complete else 'INCOMPLETE'}, messages per topic {topic_counts}",
        f"soak: rrd {len(segments)} segments, {sum(s.stat().st_size for s in segments) / 2**20:.0f} MiB, "
        f"`rerun rrd verify`: {'all pass' if not unverified else 'FAIL ' + ', '.join(unverified)}"
        if segments else "soak: no rrd written",
        f"soak: {'PASS' if ok else 'FAIL'}",
    ]
    return {"ok": ok, "status": status, "frames": processed, "peak_kib": peak_kib, "growth_mib": growth_mib,
            "slope_kib_per_kframe": slope, "mcap_complete": complete, "topic_counts": topic_counts,
            "rrd_segments": len(segments), "rrd_unverified": unverified,
            "stats": stats, "lines": lines}


if __name__ == "__main__":
    sys.exit(main())
