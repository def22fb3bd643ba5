"""Command-link benchmark: capture-to-receipt latency at 30 fps realtime, and what the link costs at asap.

Both measured side by side in one run, on the real command in child processes
(``python -m stream ...``), with a receiver in this process on loopback:

(a) **latency**: ``recordings/oral_elbow_pass.avi`` (320x240, 30 fps, 40 frames) played at
    ``--pace realtime`` with ``--command-out``, alone and with ``--mcap`` and ``--rrd``;
    capture-to-receipt of each frame command = its ``age_ms`` (release of the frame to the
    send) + receipt wall clock - ``sent_unix_ns``; p50 / p99 over every frame of
    ``--repeats`` runs, heartbeats per run alongside;
(b) **throughput**: the same clip repeated ``--loops`` times, ``--pace asap`` with both file
    sinks, with and without ``--command-out`` (runs alternated), median of the
    ``--stats-json`` fps and the ratio with / without;
(c) **cost per frame**, in this process: ``CommandSink.write`` of the clip's real commands
    (JSON encoding and the non-blocking send), median and IQR of the wall time per call,
    against the median SFS + nav time per frame of the same clip.

Run::

    nice -n 10 .venv/bin/python benchmarks/bench_command.py [--repeats 5] [--loops 5]
"""

from __future__ import annotations

import argparse
import json
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from benchmarks.common import read_video  # noqa: E402

CLIP = REPO / "recordings" / "oral_elbow_pass.avi"


class Receiver:
    """Collects every datagram on an ephemeral loopback port with its receipt wall clock."""

    def __init__(self) -> None:
        self._socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._socket.bind(("127.0.0.1", 0))
        self._socket.settimeout(0.05)
        self.url = f"udp://127.0.0.1:{self._socket.getsockname()[1]}"
        self.received: list[tuple[int, dict]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                payload = self._socket.recv(65536)
            except TimeoutError:
                continue
            self.received.append((time.time_ns(), json.loads(payload)))

    def take(self) -> list[tuple[int, dict]]:
        """Everything received since the last call (waits briefly for stragglers)."""
        time.sleep(0.2)
        taken, self.received = self.received, []
        return taken

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        self._socket.close()


def looped_clip(loops: int, folder: Path) -> Path:
    """``CLIP`` repeated ``loops`` times as one MJPG file at its frame rate."""
    capture = cv2.VideoCapture(str(CLIP))
    fps = capture.get(cv2.CAP_PROP_FPS)
    capture.release()
    frames = read_video(CLIP)
    path = folder / f"pass-x{loops}.avi"
    height, width = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (width, height))
    for _ in range(loops):
        for image in frames:
            writer.write(image)
    writer.release()
    return path


def run(source: Path, *flags: str) -> dict:
    """Run the command with ``flags``; returns its ``--stats-json`` report."""
    with tempfile.TemporaryDirectory() as folder:
        stats = Path(folder) / "stats.json"
        outputs = []
        if "--files" in flags:
            outputs = ["--mcap", str(Path(folder) / "run.mcap"), "--rrd", str(Path(folder) / "run.rrd")]
        flags = tuple(flag for flag in flags if flag != "--files")
        command = [sys.executable, "-m", "stream", "--source", str(source), "--headless", "--quiet",
                   "--stats-json", str(stats), *outputs, *flags]
        subprocess.run(command, cwd=REPO, check=True, stdin=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        return json.loads(stats.read_text())


def percentiles(values: list[float]) -> str:
    p50, p99 = np.percentile(values, [50, 99])
    return f"p50 {p50:6.2f} ms  p99 {p99:6.2f} ms  (n={len(values)})"


def cost_per_frame(receiver: Receiver) -> None:
    """Section (c): the link's own work per frame against the stages' work per frame."""
    sys.path.insert(0, str(REPO))
    from stream.config import AppConfig, PipelineConfig, SinkConfig
    from stream.pipeline import run_pipeline
    from stream.sinks.command_sink import CommandSink

    class Keep:
        name = "keep"

        def __init__(self) -> None:
            self.frames: list = []

        def write(self, frame: object) -> None:
            self.frames.append(frame)

        def close(self) -> None:
            pass

    keep = Keep()
    config = AppConfig(pipeline=PipelineConfig(pace="asap"), sinks=SinkConfig(headless=True))
    stats = run_pipeline(config, source=str(CLIP), sinks=[keep]).stats
    stages_ms = sum(stage["p50"] for stage in stats["stages_ms"].values())
    link = CommandSink(receiver.url, log=lambda line: None)
    times = []
    for _ in range(25):
        for frame in keep.frames:
            began = time.perf_counter_ns()
            link.write(frame)
            times.append((time.perf_counter_ns() - began) / 1e3)
    link.close()
    receiver.take()
    q1, median, q3 = np.percentile(times, [25, 50, 75])
    print(f"(c) CommandSink.write per frame: median {median:.1f} us (IQR {q1:.1f}-{q3:.1f} us, n={len(times)}); "
          f"SFS + nav per frame: median {stages_ms:.2f} ms; link / stages = {median / 1e3 / stages_ms:.4f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--loops", type=int, default=5)
    parser.add_argument("--only-cost", action="store_true", help="run section (c) only")
    args = parser.parse_args()
    receiver = Receiver()
    if args.only_cost:
        try:
            cost_per_frame(receiver)
        finally:
            receiver.close()
        return
    try:
        print(f"(a) capture-to-receipt latency, {CLIP.name} at --pace realtime (30 fps), {args.repeats} runs each")
        for label, extra in (("link only", ()), ("link + --mcap + --rrd", ("--files",))):
            latency, beats, drops = [], [], []
            for _ in range(args.repeats):
                stats = run(CLIP, "--command-out", receiver.url, *extra)
                received = receiver.take()
                commands = [(at, d) for at, d in received if not d["heartbeat"] and not d["final"]]
                latency += [d["age_ms"] + (at - d["sent_unix_ns"]) / 1e6 for at, d in commands]
                beats.append(sum(d["heartbeat"] for _, d in received))
                drops.append(stats["dropped"])
                assert received[-1][1]["final"], "the run did not end with a final stop"
            print(f"  {label:<24} {percentiles(latency)}  heartbeats/run {statistics.median(beats):.0f}  "
                  f"dropped/run {statistics.median(drops):.0f}")
        with tempfile.TemporaryDirectory() as folder:
            source = looped_clip(args.loops, Path(folder))
            print(f"(b) pipeline fps, --pace asap --mcap --rrd, {40 * args.loops} frames, {args.repeats} alternated "
                  "runs each")
            fps: dict[str, list[float]] = {"without": [], "with": []}
            for _ in range(args.repeats):
                fps["without"].append(run(source, "--pace", "asap", "--files")["fps"])
                fps["with"].append(run(source, "--pace", "asap", "--files", "--command-out", receiver.url)["fps"])
                receiver.take()
            for name, values in fps.items():
                print(f"  {name:<8} the link: median {statistics.median(values):6.1f} fps  "
                      f"(runs: {', '.join(f'{v:.1f}' for v in values)})")
            ratio = statistics.median(w / wo for w, wo in zip(fps["with"], fps["without"], strict=True))
            print(f"  with / without (median of the paired ratios): {ratio:.3f}")
        cost_per_frame(receiver)
    finally:
        receiver.close()


if __name__ == "__main__":
    main()
