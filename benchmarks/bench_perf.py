"""Performance suite (issue 7): per stage, the whole pipeline, the paper's literal method, memory.

(r) **ratios that travel between machines** (issue 14), at 640x480: the pipeline (asap, both
    sinks) over the I/O floor of the same clip (decode every frame and JPEG-encode it at
    quality 90, one thread); the SFS stage (preprocessing included) against the straightforward
    float64 numpy reading of the paper's equations (:mod:`benchmarks.paper_straightforward`,
    which states what it contains), alternating frame by frame; the time from launch to the
    first navigation command (both sinks) over a bare ``python -c "import numpy, cv2"``; MCAP
    bytes per frame over the camera JPEG's; realtime at 60 % (and 150 %) of the median asap rate:
    p50/p99 latency against the frame period.  Numerator and denominator are measured in
    alternating rounds; each ratio is the median of the per-round ratios.

Everything is measured side by side in one run on the same rendered oral-elbow frames
(:func:`sfs.render.render_elbow`, rendered once per size and cached with the MJPG clips in
``$TMPDIR/oralstream-bench-perf``):

(a) **stages** at 320x240, 640x480 and 1280x720, median and inter-quartile range of the
    wall time per frame and of the CPU time of the process (all threads), which a loaded
    machine inflates less: decode (the MJPG clip through the project's video source),
    preprocessing, gradients (eq. 2-5), integration (eq. 9, the configured integrator),
    near-light refinement (when the model is registered), these at the input size; the
    whole SFS stage at the default ``auto`` working size (at most ``WORK_WIDTH`` px wide,
    resized back) and at full size; navigation, and the MCAP and Rerun sinks (the work of
    their writer threads: a batch of frames written through the sink and closed, per frame);
(b) **reference**: the SFS stage (auto and full size) against a literal numpy reading of
    the paper's method (:func:`paper_literal`, written here as a yardstick, not project
    code), timed alternately on the same frames; the speed ratio is the median of the
    per-pair ratios;
(c) **pipeline**: the real command, ``python -m stream --source CLIP --headless --mcap ...
    --rrd ... --stats-json ...`` in a child process: ``--pace asap`` (fps) with the defaults
    at each size and with ``--work-size full`` at 640x480, and ``--pace realtime`` at 30 fps
    (drops, p50/p99 capture-to-command latency) at 640x480 and 1280x720; each child's peak
    RSS is its ``VmHWM`` (polled) and its CPU time comes from ``os.wait4``; frames the sinks
    dropped or lost are read from their close report;
(d) **accuracy** of the working size: Pearson r of the depth against the render's truth
    at full size, at the ``auto`` working size and at an explicit ``--work-size``.

Figures are printed and saved as JSON (``benchmarks/results/perf-<time>.json`` unless
``--json``); ``--compare OLD.json`` prints an earlier run's figures next to this run's (a run
from before the ``auto`` default is matched to this run's full-size figures).

Run::

    cd /work/main && /work/venv/bin/python benchmarks/bench_perf.py   # everything, ~2-3 min with the clips cached
    /work/venv/bin/python benchmarks/bench_perf.py --only ratios      # the issue-14 ratios alone, ~2 min
    /work/venv/bin/python benchmarks/bench_perf.py --only stages,reference --repeats 15
    /work/venv/bin/python benchmarks/bench_perf.py --compare benchmarks/results/perf-OLD.json

A machine shared with other work makes every figure noisy; compare runs by their ratios,
medians and CPU times, and look at ``load_avg`` in the JSON.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import platform
import re
import resource
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from datetime import datetime
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import scipy.ndimage

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.common import REPO_ROOT, format_table, pearson_affine
from benchmarks.paper_straightforward import paper_straightforward
from sfs.config import WORK_WIDTH, SFSConfig
from sfs.depth import MODELS, DepthEstimator, ModelContext
from sfs.integrate import INTEGRATORS
from sfs.paper import surface_gradients
from sfs.preprocess import preprocess
from sfs.render import ElbowScene, EndoscopeCamera, TipPose, render_elbow
from stream.config import AppConfig, SourceConfig
from stream.frame import Frame
from stream.nav_stage import NavStage
from stream.sfs_stage import SFSStage
from stream.sinks import RerunTargets
from stream.sinks.mcap_sink import McapSink
from stream.sinks.rerun_sink import RerunSink
from stream.sources import open_source

SIZES = ((320, 240), (640, 480), (1280, 720))
FPS = 30.0
#: Tip positions along the tube (mm) of the rendered views; each view is swept sideways in the clip.
TIP_POSITIONS_MM = (6.0, 12.0, 18.0)
#: Saliva highlights per rendered view, so the highlight filter has work to do.
HIGHLIGHTS = 20
CACHE = Path(tempfile.gettempdir()) / "oralstream-bench-perf"
RESULTS = Path(__file__).resolve().parent / "results"
#: How often a running child's peak RSS is read.
_RSS_POLL_S = 0.1
_SINK_REPORT = re.compile(r"(\d+) frames written, (\d+) dropped \(queue full\), (\d+) lost to errors")


# ----------------------------------------------------------------------------- inputs

def renderings(size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Rendered views of the oral elbow at ``size = (W, H)`` and their truth, cached.

    Returns
    -------
    images : ndarray, shape (V, H, W, 3), uint8 BGR
    depths : ndarray, shape (V, H, W), float32
        z-depth in mm, NaN where there is none.
    """
    width, height = size
    path = CACHE / f"elbow_{width}x{height}_h{HIGHLIGHTS}.npz"
    if not path.exists():
        CACHE.mkdir(parents=True, exist_ok=True)
        camera = EndoscopeCamera(width=width, height=height)
        views = [render_elbow(ElbowScene(), camera, TipPose(s_mm=s), highlights=HIGHLIGHTS, seed=k)
                 for k, s in enumerate(TIP_POSITIONS_MM)]
        np.savez(path, images=np.stack([v.image for v in views]), depths=np.stack([v.depth for v in views]))
    with np.load(path) as cached:
        return cached["images"], cached["depths"]


def views(size: tuple[int, int]) -> np.ndarray:
    """The rendered images of :func:`renderings`, shape (V, H, W, 3) uint8."""
    return renderings(size)[0]


def frame_images(size: tuple[int, int], count: int) -> list[np.ndarray]:
    """``count`` distinct frames: the views swept sideways, as in the clips."""
    stack = views(size)
    step = max(1, size[0] // 40)
    return [np.roll(stack[k % len(stack)], (k // len(stack)) * step, axis=1) for k in range(count)]


def clip(size: tuple[int, int], frames: int, *, fps: float = FPS) -> Path:
    """An MJPG ``.avi`` of ``frames`` frames at ``fps`` (cached)."""
    width, height = size
    rate = "" if fps == FPS else f"_{fps:g}fps"
    path = CACHE / f"clip_{width}x{height}_h{HIGHLIGHTS}_{frames}{rate}.avi"
    if path.exists():
        return path
    stack = views(size)
    partial = path.with_suffix(".partial.avi")
    writer = cv2.VideoWriter(str(partial), cv2.VideoWriter_fourcc(*"MJPG"), fps, size)
    if not writer.isOpened():
        raise SystemExit(f"bench_perf: OpenCV cannot write MJPG to {partial}")
    sweep = width  # frames per view: one full sideways sweep, then the next view
    for index in range(frames):
        view, shift = divmod(index, sweep)
        writer.write(np.roll(stack[view % len(stack)], shift, axis=1))
    writer.release()
    partial.rename(path)
    return path


#: Distinct rendered frames of the ratio section's clip: a chunk of the MCAP (one second at
#: :data:`FPS`) holds no frame twice, so its compression sees what a real video gives it.
DISTINCT = 30


def distinct_clip(size: tuple[int, int], frames: int, *, fps: float = FPS) -> Path:
    """An MJPG clip of ``frames`` frames cycling through :data:`DISTINCT` renders along the tube (cached).

    Each render has its own tip position and noise seed, unlike :func:`clip`'s shifted copies of
    three views, whose near-duplicate rows a general-purpose compressor would find.
    """
    width, height = size
    rate = "" if fps == FPS else f"_{fps:g}fps"
    path = CACHE / f"distinct_{width}x{height}_h{HIGHLIGHTS}_{DISTINCT}_{frames}{rate}.avi"
    if path.exists():
        return path
    renders = CACHE / f"distinct_{width}x{height}_h{HIGHLIGHTS}_{DISTINCT}.npz"
    if not renders.exists():
        CACHE.mkdir(parents=True, exist_ok=True)
        camera = EndoscopeCamera(width=width, height=height)
        images = [render_elbow(ElbowScene(), camera, TipPose(s_mm=6.0 + 12.0 * k / DISTINCT), highlights=HIGHLIGHTS,
                               seed=100 + k).image for k in range(DISTINCT)]
        np.savez(renders, images=np.stack(images))
    with np.load(renders) as cached:
        images = cached["images"]
    partial = path.with_suffix(".partial.avi")
    writer = cv2.VideoWriter(str(partial), cv2.VideoWriter_fourcc(*"MJPG"), fps, size)
    if not writer.isOpened():
        raise SystemExit(f"bench_perf: OpenCV cannot write MJPG to {partial}")
    for index in range(frames):
        writer.write(images[index % len(images)])
    writer.release()
    partial.rename(path)
    return path


# ----------------------------------------------------------------------------- the paper, literally

def paper_literal(image: np.ndarray) -> np.ndarray:
    """The paper's method read literally, in float64 numpy: a speed yardstick, not project code.

    Grayscale; the saliva outliers of Sec. IV-B by ``scipy.ndimage.median_filter`` (15x15
    median, MAD as the median of the absolute deviations, three scaled MADs) replaced by
    their nearest non-outlier (``distance_transform_edt``); eq. 2 forward differences;
    eq. 3; eq. 5 as printed, dividing by ``Lx`` and ``Ly``, with zeros nudged to a tiny
    value only so that it runs; eq. 9 by Frankot-Chellappa with ``numpy.fft`` and the
    frequency grids rebuilt for every frame.  Its depth is not meant to be accurate (eq. 5
    as printed is singular); only its cost is used.
    """
    tiny = 1e-9
    b, g, r = (image[:, :, k].astype(np.float64) / 255.0 for k in range(3))
    gray = 0.299 * r + 0.587 * g + 0.114 * b
    median = scipy.ndimage.median_filter(gray, size=15)
    deviation = np.abs(gray - median)
    mad = 1.4826 * scipy.ndimage.median_filter(deviation, size=15)
    outlier = deviation > 3.0 * mad
    _, (rows, cols) = scipy.ndimage.distance_transform_edt(outlier, return_indices=True)
    brightness = gray[rows, cols]
    # Eq. 2.
    e_x = np.zeros_like(brightness)
    e_y = np.zeros_like(brightness)
    e_x[:, :-1] = brightness[:, 1:] - brightness[:, :-1]
    e_y[:-1, :] = brightness[1:, :] - brightness[:-1, :]
    # Eq. 3 and eq. 5 as printed.
    e_max = brightness.max()
    slant_term = brightness / np.sqrt(np.maximum(e_max ** 2 - brightness ** 2, tiny))
    magnitude = np.sqrt(e_x ** 2 + e_y ** 2)
    p = slant_term * magnitude / np.where(e_x == 0.0, tiny, e_x)
    q = slant_term * magnitude / np.where(e_y == 0.0, tiny, e_y)
    # Eq. 9, Frankot-Chellappa.
    height, width = p.shape
    wx, wy = np.meshgrid(np.fft.fftfreq(width) * 2.0 * np.pi, np.fft.fftfreq(height) * 2.0 * np.pi)
    denominator = wx ** 2 + wy ** 2
    denominator[0, 0] = 1.0
    z_hat = (-1j * wx * np.fft.fft2(p) - 1j * wy * np.fft.fft2(q)) / denominator
    z_hat[0, 0] = 0.0
    return np.real(np.fft.ifft2(z_hat))


# ----------------------------------------------------------------------------- timing

def _stats(samples: Sequence[float]) -> dict[str, float]:
    q1, median, q3 = np.percentile(np.asarray(samples, float), [25, 50, 75])
    return {"median": float(median), "iqr": float(q3 - q1), "n": len(samples)}


def time_frames(call: Callable[[int], object], *, repeats: int, warmup: int = 2) -> dict[str, Any]:
    """Wall and process-CPU milliseconds of ``call(k)`` for k = 0..repeats-1 after ``warmup`` calls."""
    for k in range(warmup):
        call(k)
    wall, cpu = [], []
    for k in range(repeats):
        w0, c0 = time.perf_counter_ns(), time.process_time_ns()
        call(k)
        wall.append((time.perf_counter_ns() - w0) / 1e6)
        cpu.append((time.process_time_ns() - c0) / 1e6)
    return {"wall_ms": _stats(wall), "cpu_ms": _stats(cpu)}


def _cpu_ns() -> int:
    """CPU time of this process (all threads) and of its children waited for, in ns."""
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time_ns() + round((children.ru_utime + children.ru_stime) * 1e9)


def time_sink(make: Callable[[Path], Any], frames: Sequence[Frame], *, batches: int) -> dict[str, Any]:
    """Per-frame cost of a sink: ``batches`` times, a fresh sink takes every frame and is closed.

    ``write`` blocks while the writer queue is full (a file source), so the time from the
    first write to the end of ``close`` is the writer thread's work on the whole batch.  The
    CPU time counts child processes too (the Rerun sink logs from one, waited for at
    close); the fixed cost of opening and closing a sink (the Rerun child's imports, ~1 s,
    paid once per run) is measured on empty sinks and taken off, so the figure is per frame.
    """
    wall, cpu = [], []
    with tempfile.TemporaryDirectory(prefix="bench-sink-") as folder:
        fixed_wall, fixed_cpu = [], []
        for batch in range(3):
            w0, c0 = time.perf_counter_ns(), _cpu_ns()
            make(Path(folder) / f"empty{batch}").close()
            if batch:  # the first one pays the imports
                fixed_wall.append(time.perf_counter_ns() - w0)
                fixed_cpu.append(_cpu_ns() - c0)
        fixed_w, fixed_c = float(np.median(fixed_wall)), float(np.median(fixed_cpu))
        for batch in range(batches + 1):
            w0, c0 = time.perf_counter_ns(), _cpu_ns()
            sink = make(Path(folder) / f"out{batch}")
            for frame in frames:
                sink.write(frame)
            sink.close()
            if batch == 0:
                continue  # warm-up: first allocations
            wall.append((time.perf_counter_ns() - w0 - fixed_w) / 1e6 / len(frames))
            cpu.append((_cpu_ns() - c0 - fixed_c) / 1e6 / len(frames))
    return {"wall_ms": _stats(wall), "cpu_ms": _stats(cpu)}


def processed_frames(images: Sequence[np.ndarray], config: AppConfig, *, count: int) -> list[Frame]:
    """``count`` frames as the sinks get them (SFS and navigation results, timings, capture time).

    The distinct ``images`` are processed once and repeated under new indices and timestamps.
    """
    sfs_stage, nav_stage = SFSStage(config.sfs), NavStage(config.nav)
    distinct = []
    for index, image in enumerate(images):
        frame = Frame(index=index, timestamp_ns=round(index * 1e9 / FPS), image=image, source="bench",
                      capture_ns=time.monotonic_ns())
        for stage in (sfs_stage, nav_stage):
            began = time.perf_counter_ns()
            frame = stage.process(frame).with_timing(stage.name, time.perf_counter_ns() - began)
        distinct.append(frame)
    return [distinct[k % len(distinct)].with_(index=k, timestamp_ns=round(k * 1e9 / FPS)) for k in range(count)]


#: Distinct frames per size that the stage timings cycle through: enough to vary the
#: content, few enough that a 1280x720 run does not hold gigabytes of intermediate results.
POOL = 6


def bench_stages(size: tuple[int, int], *, repeats: int, sink_frames: int, sink_batches: int) -> dict[str, Any]:
    """Section (a) at one size."""
    config = AppConfig()
    sfs_config = config.sfs
    images = frame_images(size, POOL)
    results: dict[str, Any] = {}

    source = open_source(str(clip(size, repeats + 3)), SourceConfig(), log=lambda line: None)
    try:
        results["decode"] = time_frames(lambda k: source.read(), repeats=repeats)
    finally:
        source.close()

    pres = [preprocess(image, sfs_config.preprocess, sfs_config.camera) for image in images]
    results["preprocessing"] = time_frames(
        lambda k: preprocess(images[k % POOL], sfs_config.preprocess, sfs_config.camera), repeats=repeats)
    results["gradients"] = time_frames(
        lambda k: surface_gradients(pres[k % POOL].brightness, pres[k % POOL].valid_mask,
                                    max_slant_deg=sfs_config.max_slant_deg), repeats=repeats)
    gradients = [surface_gradients(pre.brightness, pre.valid_mask, max_slant_deg=sfs_config.max_slant_deg)
                 for pre in pres]
    integrate = INTEGRATORS[sfs_config.integrator]
    results["integration"] = time_frames(lambda k: integrate(*gradients[k % POOL]), repeats=repeats)
    if "near-light" in MODELS:
        results["near-light"] = _time_near_light(size, pres, repeats=repeats)

    frames = [Frame(index=k, timestamp_ns=round(k * 1e9 / FPS), image=image, source="bench")
              for k, image in enumerate(images)]
    stage = SFSStage(sfs_config)
    for label, stage_config in sfs_stage_configs(sfs_config).items():
        timed = SFSStage(stage_config)
        results[label] = time_frames(lambda k, timed=timed: timed.process(frames[k % POOL]), repeats=repeats)
    with_depth = [stage.process(frame) for frame in frames]
    nav = NavStage(config.nav)
    # Navigation filters over time: each call gets the next timestamp.
    results["navigation"] = time_frames(
        lambda k: nav.process(with_depth[k % POOL].with_(index=k, timestamp_ns=round(k * 1e9 / FPS))),
        repeats=repeats, warmup=0)

    sink_input = processed_frames(images, config, count=sink_frames)
    quality = config.sinks.jpeg_quality
    results["mcap sink"] = time_sink(lambda path: McapSink(path.with_suffix(".mcap"), log=lambda line: None,
                                                           jpeg_quality=quality),
                                     sink_input, batches=sink_batches)
    results["rerun sink"] = time_sink(lambda path: RerunSink(RerunTargets(rrd=str(path.with_suffix(".rrd"))),
                                                             config=config, log=lambda line: None),
                                      sink_input, batches=sink_batches)
    return results


def sfs_stage_configs(config: SFSConfig) -> dict[str, SFSConfig]:
    """The SFS stage as configured (the ``"auto"`` working size by default) and at full size, by label."""
    return {f"sfs stage ({_work_label(config.work_size)})": config,
            "sfs stage (full size)": replace(config, work_size="full")}


def _work_label(work_size: tuple[int, int] | str) -> str:
    if work_size == "full":
        return "full size"
    if work_size == "auto":
        return "auto work size"
    return f"work {work_size[0]}x{work_size[1]}"


def _time_near_light(size: tuple[int, int], pres: Sequence[Any], *,
                     repeats: int) -> dict[str, Any]:
    """The near-light model alone, on the preprocessed frames."""
    config = SFSConfig(model="near-light")
    height, width = size[1], size[0]
    fx, fy, cx, cy = config.camera.pinhole(height, width)
    from sfs.cues import ray_cosine  # only this section needs the ray grid

    rays = ray_cosine((height, width), fx=fx, fy=fy, cx=cx, cy=cy)
    model = MODELS["near-light"]
    return time_frames(lambda k: model(pres[k % POOL], config,
                                       ModelContext(fx, fy, cx, cy, ray_cosine=rays)),
                       repeats=repeats)


def bench_reference(size: tuple[int, int], *, repeats: int) -> dict[str, Any]:
    """Section (b): the SFS stage (default model, auto and full size; the paper model at full size) and the
    literal method, alternately."""
    images = frame_images(size, repeats)
    frames = [Frame(index=k, timestamp_ns=round(k * 1e9 / FPS), image=image, source="bench")
              for k, image in enumerate(images)]
    configs = {**sfs_stage_configs(SFSConfig()),
               "sfs stage, paper model (full size)": SFSConfig(model="paper", work_size="full")}
    stages = {name: SFSStage(config) for name, config in configs.items()}
    for stage in stages.values():
        stage.process(frames[0])
    paper_literal(images[0])
    times: dict[str, list[float]] = {name: [] for name in (*stages, "paper literal")}
    ratios: dict[str, list[float]] = {name: [] for name in stages}
    for k in range(repeats):
        for name, stage in stages.items():
            began = time.perf_counter_ns()
            stage.process(frames[k])
            times[name].append((time.perf_counter_ns() - began) / 1e6)
        began = time.perf_counter_ns()
        paper_literal(images[k])
        times["paper literal"].append((time.perf_counter_ns() - began) / 1e6)
        for name in stages:
            ratios[name].append(times["paper literal"][-1] / times[name][-1])
    return {"size": f"{size[0]}x{size[1]}", "model": SFSConfig().model,
            "ms": {name: _stats(values) for name, values in times.items()},
            "speed_ratio": {name: _stats(values) for name, values in ratios.items()}}


def bench_work_size_accuracy(pairs: Sequence[tuple[tuple[int, int], tuple[int, int]]]) -> dict[str, Any]:
    """Section (d): what the working size costs in accuracy, Pearson r of the depth against the render's truth.

    Per input size: full size, ``"auto"`` (the default) and the explicit working size of ``pairs``.
    """
    results = {}
    for size, work in pairs:
        images, depths = renderings(size)
        scores = {}
        for label, work_size in (("full", "full"), ("auto", "auto"), (f"work {work[0]}x{work[1]}", work)):
            estimator = DepthEstimator(SFSConfig(work_size=work_size))
            scores[label] = float(np.mean([pearson_affine(estimator(image).depth, truth)
                                           for image, truth in zip(images, depths, strict=True)]))
        results[f"{size[0]}x{size[1]}"] = scores
    return results


# ----------------------------------------------------------------------------- whole pipeline

def _peak_rss_kib(pid: int) -> int:
    """``VmHWM`` of a live process in KiB (0 once it has gone)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return 0
    match = re.search(r"^VmHWM:\s+(\d+) kB", status, re.MULTILINE)
    return int(match.group(1)) if match else 0


def run_cli(source: Path, *, pace: str, extra: Sequence[str] = (),
            env: Mapping[str, str] | None = None, root: Path = REPO_ROOT) -> dict[str, Any]:
    """Run the command once with both sinks; its stats, peak RSS and what the sinks lost.

    ``env`` adds to (or overrides) this process's environment in the child's, e.g. a
    thread-pool size such as ``OPENCV_FOR_THREADS_NUM``; ``root`` is the tree whose ``stream``
    runs (another revision's, :func:`unpack_revision`).
    """
    with tempfile.TemporaryDirectory(prefix="bench-cli-") as folder:
        out = Path(folder)
        command = [sys.executable, "-m", "stream", "--source", str(source), "--pace", pace, "--headless",
                   "--mcap", str(out / "run.mcap"), "--rrd", str(out / "run.rrd"),
                   "--stats-json", str(out / "stats.json"), "--quiet", *extra]
        child_env = dict(os.environ, PYTHONPATH=str(root), **(env or {}))
        with open(out / "stderr.txt", "w+") as stderr:
            child = subprocess.Popen(command, cwd=root, env=child_env, stdin=subprocess.DEVNULL,
                                     stdout=subprocess.DEVNULL, stderr=stderr)
            # The child's own peak (VmHWM), polled: the ru_maxrss of wait4 would also count
            # this (forked) benchmark's memory, which Linux carries across exec.
            peak_kib = 0
            while True:
                pid, status, usage = os.wait4(child.pid, os.WNOHANG)
                if pid:
                    break
                peak_kib = max(peak_kib, _peak_rss_kib(child.pid))
                time.sleep(_RSS_POLL_S)
            child.returncode = os.waitstatus_to_exitcode(status)
            stderr.seek(0)
            log = stderr.read()
        if child.returncode != 0:
            raise SystemExit(f"bench_perf: {' '.join(command)} exited {child.returncode}:\n{log}")
        stats = json.loads((out / "stats.json").read_text())
        sink_lost = sum(int(m.group(2)) + int(m.group(3)) for m in _SINK_REPORT.finditer(log))
        return {
            "command": " ".join(["python -m stream", *command[3:]]),
            "frames": stats["frames"], "fps": stats["fps"], "dropped": stats["dropped"], "sink_lost": sink_lost,
            "latency_ms": stats["latency_ms"], "stages_ms": stats["stages_ms"],
            "peak_rss_mib": peak_kib / 1024.0,
            # All threads, start-up included: the cost a loaded machine inflates least.
            "cpu_ms_per_frame": (usage.ru_utime + usage.ru_stime) * 1e3 / max(stats["frames"], 1),
            "mcap_mib": (out / "run.mcap").stat().st_size / 2**20, "rrd_mib": (out / "run.rrd").stat().st_size / 2**20,
            "mcap_bytes": (out / "run.mcap").stat().st_size, "topic_bytes": mcap_topic_bytes(out / "run.mcap"),
        }


def mcap_topic_bytes(path: Path) -> dict[str, int]:
    """Bytes of message payload per topic of an MCAP file (before chunk compression)."""
    from mcap.reader import make_reader  # only the pipeline sections read an MCAP

    totals: dict[str, int] = {}
    with open(path, "rb") as stream:
        for _, channel, message in make_reader(stream).iter_messages():
            totals[channel.topic] = totals.get(channel.topic, 0) + len(message.data)
    return totals


#: The command-line runs of section (c): (input size, pace, extra flags).  The defaults (the
#: ``auto`` working size) at each size, and full-size SFS at 640x480 for what it saves.
RUNS: tuple[tuple[tuple[int, int], str, tuple[str, ...]], ...] = (
    ((320, 240), "asap", ()),
    ((640, 480), "asap", ()),
    ((640, 480), "asap", ("--work-size", "full")),
    ((1280, 720), "asap", ()),
    ((640, 480), "realtime", ()),
    ((1280, 720), "realtime", ()),
)


def bench_pipeline(*, frames: int, realtime_frames: int) -> dict[str, Any]:
    """Section (c): every run of :data:`RUNS`."""
    runs = {}
    for size, pace, extra in RUNS:
        count = frames if pace == "asap" else realtime_frames
        name = " ".join([pace, f"{size[0]}x{size[1]}", *extra])
        runs[name] = run_cli(clip(size, count), pace=pace, extra=extra)
    return runs


# ----------------------------------------------------------------------------- ratios that travel (issue 14)

#: Input size of the ratio section.
RATIO_SIZE = (640, 480)
#: Launches the command as ``python -m stream`` does (its ``entry``, which starts the Rerun child before the
#: command's imports, stream.sinks.rerun_start), and prints the monotonic time (ns, the
#: clock is system-wide) at which the first frame leaves the navigation stage.
_FIRST_FRAME_PROBE = """
import sys, time
import stream.frame
_with = stream.frame.Frame.with_
def _first(self, **changes):
    if "nav" in changes and not getattr(_first, "seen", False):
        _first.seen = True
        print("FIRST", time.monotonic_ns(), flush=True)
    return _with(self, **changes)
stream.frame.Frame.with_ = _first
from stream.__main__ import entry
sys.argv = ["oralstream", *sys.argv[1:]]
sys.exit(entry())
"""


def io_floor_fps(source: Path) -> tuple[float, float]:
    """The I/O floor of a clip: frames per second to decode every frame and JPEG-encode it at quality 90, one thread.

    Also returns the mean bytes of those quality-90 JPEGs: what the sinks stored per frame before they kept a
    camera's own JPEG, a denominator for the MCAP's bytes that does not depend on the clip's own encoding.
    """
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        began = time.perf_counter_ns()
        capture = cv2.VideoCapture(str(source), cv2.CAP_FFMPEG, [cv2.CAP_PROP_N_THREADS, 1])
        count = encoded_bytes = 0
        while True:
            ok, image = capture.read()
            if not ok:
                break
            encoded_bytes += cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 90])[1].size
            count += 1
        capture.release()
        elapsed_s = (time.perf_counter_ns() - began) / 1e9
    finally:
        cv2.setNumThreads(threads)
    return count / elapsed_s, encoded_bytes / max(count, 1)


def _child_env() -> dict[str, str]:
    return dict(os.environ, PYTHONPATH=str(REPO_ROOT))


def bare_import_s() -> float:
    """Wall seconds of ``python -c "import numpy, cv2"``."""
    began = time.monotonic_ns()
    subprocess.run([sys.executable, "-c", "import numpy, cv2"], check=True, env=_child_env())
    return (time.monotonic_ns() - began) / 1e9


def first_frame_s(source: Path) -> float:
    """Wall seconds from launching the command (both sinks, asap) to its first navigation command."""
    with tempfile.TemporaryDirectory(prefix="bench-first-") as folder:
        command = [sys.executable, "-c", _FIRST_FRAME_PROBE, "--source", str(source), "--pace", "asap",
                   "--headless", "--mcap", f"{folder}/run.mcap", "--rrd", f"{folder}/run.rrd", "--quiet",
                   "--max-frames", "3"]
        began = time.monotonic_ns()
        done = subprocess.run(command, cwd=REPO_ROOT, env=_child_env(), capture_output=True, text=True)
    first = re.search(r"^FIRST (\d+)$", done.stdout, re.MULTILINE)
    if done.returncode != 0 or first is None:
        raise SystemExit(f"bench_perf: the first-frame probe exited {done.returncode}:\n{done.stderr}")
    return (int(first.group(1)) - began) / 1e9


def bench_straightforward(size: tuple[int, int], *, repeats: int) -> dict[str, Any]:
    """The default SFS stage (preprocessing included) against :func:`paper_straightforward`, alternately."""
    images = frame_images(size, repeats)
    frames = [Frame(index=k, timestamp_ns=round(k * 1e9 / FPS), image=image, source="bench")
              for k, image in enumerate(images)]
    stage = SFSStage(SFSConfig())
    stage.process(frames[0])
    paper_straightforward(images[0])
    stage_ms, baseline_ms = [], []
    for frame, image in zip(frames, images, strict=True):
        began = time.perf_counter_ns()
        stage.process(frame)
        stage_ms.append((time.perf_counter_ns() - began) / 1e6)
        began = time.perf_counter_ns()
        paper_straightforward(image)
        baseline_ms.append((time.perf_counter_ns() - began) / 1e6)
    return {"stage_ms": _stats(stage_ms), "straightforward_ms": _stats(baseline_ms),
            "ratio": _stats([b / a for a, b in zip(stage_ms, baseline_ms, strict=True)])}


def unpack_revision(revision: str, folder: Path) -> Path:
    """The packages of git ``revision`` (``stream``, ``sfs``, ``nav``) unpacked into ``folder``."""
    archive = subprocess.run(["git", "-C", str(REPO_ROOT), "archive", revision, "stream", "sfs", "nav"],
                             check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(folder)], input=archive, check=True)
    return folder


def bench_ratios(*, rounds: int, frames: int, sfs_repeats: int, realtime_s: float,
                 baseline: str | None = None, flags: Sequence[str] = (), realtime_rounds: int = 1) -> dict[str, Any]:
    """The ratios of issue 14, each numerator and denominator measured alternately in one run.

    ``rounds`` times in turn: the I/O floor of the clip, the pipeline on it (asap, both sinks),
    a bare ``import numpy, cv2`` and the first-frame probe; then the SFS stage against the
    straightforward reading frame by frame; then realtime runs of a clip whose frame rate is
    60 % and 150 % of the median asap rate.  Ratios of the per-round pairs, medians.

    With ``baseline`` (a git revision) each round also runs that revision's pipeline on the clip,
    after this tree's in even rounds and before it in odd ones, and its ratio to the same round's
    floor is reported beside.  ``flags`` go to this tree's asap runs only (e.g. ``--sfs-worker asap``).
    Each realtime row is the median of ``realtime_rounds`` runs; with ``baseline``, that revision's
    runs alternate with this tree's at the same clip rate (this tree's asap median) and are
    reported beside.
    """
    source = distinct_clip(RATIO_SIZE, frames)
    floors, runs, imports, firsts, baseline_runs = [], [], [], [], []
    q90_bytes = 0.0
    with tempfile.TemporaryDirectory(prefix="bench-baseline-") as folder:
        baseline_root = unpack_revision(baseline, Path(folder)) if baseline else None
        for round_ in range(rounds):
            floor_fps, q90_bytes = io_floor_fps(source)
            floors.append(floor_fps)
            if baseline_root is not None and round_ % 2:
                baseline_runs.append(run_cli(source, pace="asap", root=baseline_root))
            runs.append(run_cli(source, pace="asap", extra=flags))
            if baseline_root is not None and not round_ % 2:
                baseline_runs.append(run_cli(source, pace="asap", root=baseline_root))
            imports.append(bare_import_s())
            firsts.append(first_frame_s(source))
        asap_fps = [run["fps"] for run in runs]
        camera_per_frame = [run["topic_bytes"].get("/camera/image", 0) / run["frames"] for run in runs]
        mcap_per_frame = [run["mcap_bytes"] / run["frames"] for run in runs]
        results: dict[str, Any] = {
            "size": f"{RATIO_SIZE[0]}x{RATIO_SIZE[1]}", "frames": frames,
            "io_floor_fps": _stats(floors), "pipeline_fps": _stats(asap_fps),
            "pipeline_over_floor": _stats([a / b for a, b in zip(asap_fps, floors, strict=True)]),
            "bare_import_s": _stats(imports), "first_frame_s": _stats(firsts),
            "first_frame_over_import": _stats([a / b for a, b in zip(firsts, imports, strict=True)]),
            "mcap_bytes_per_frame": _stats(mcap_per_frame), "camera_jpeg_bytes_per_frame": _stats(camera_per_frame),
            "mcap_over_jpeg": _stats([a / b for a, b in zip(mcap_per_frame, camera_per_frame, strict=True)]),
            "q90_jpeg_bytes_per_frame": q90_bytes,
            "mcap_over_q90_jpeg": _stats([a / q90_bytes for a in mcap_per_frame]),
            "topic_bytes_per_frame": {topic: size / runs[-1]["frames"]
                                      for topic, size in runs[-1]["topic_bytes"].items()},
            "sfs": bench_straightforward(RATIO_SIZE, repeats=sfs_repeats),
            "realtime": {}, "realtime_baseline": {}, "flags": list(flags),
        }
        if baseline_runs:
            fps = [run["fps"] for run in baseline_runs]
            results["baseline"] = {
                "revision": baseline, "pipeline_fps": _stats(fps),
                "pipeline_over_floor": _stats([a / b for a, b in zip(fps, floors, strict=True)]),
                "cpu_ms_per_frame": _stats([run["cpu_ms_per_frame"] for run in baseline_runs]),
                "this_tree_cpu_ms_per_frame": _stats([run["cpu_ms_per_frame"] for run in runs]),
                "this_over_baseline_fps": _stats([a / b for a, b in zip(asap_fps, fps, strict=True)])}
        asap = float(np.median(asap_fps))
        for share in (0.6, 1.5):
            clip_fps = max(1, round(share * asap))
            realtime_clip = distinct_clip(RATIO_SIZE, max(round(realtime_s * clip_fps), 10), fps=clip_fps)
            ours, theirs = [], []
            for round_ in range(realtime_rounds):
                if baseline_root is not None and round_ % 2:
                    theirs.append(run_cli(realtime_clip, pace="realtime", root=baseline_root))
                ours.append(run_cli(realtime_clip, pace="realtime"))
                if baseline_root is not None and not round_ % 2:
                    theirs.append(run_cli(realtime_clip, pace="realtime", root=baseline_root))
            results["realtime"][f"{share:.0%} of asap"] = _realtime_row(ours, clip_fps)
            if theirs:
                results["realtime_baseline"][f"{share:.0%} of asap"] = _realtime_row(theirs, clip_fps)
    return results


def _realtime_row(runs: Sequence[dict[str, Any]], fps: int) -> dict[str, Any]:
    """One realtime row: the medians over ``runs`` of one tree at a clip rate of ``fps``."""
    period_ms = 1e3 / fps
    latency = {key: float(np.median([run["latency_ms"][key] for run in runs])) for key in runs[0]["latency_ms"]}
    return {"fps_clip": fps, "period_ms": period_ms, "runs": len(runs),
            "frames": float(np.median([run["frames"] for run in runs])),
            "dropped": float(np.median([run["dropped"] for run in runs])),
            "fps": float(np.median([run["fps"] for run in runs])), "latency_ms": latency,
            "p99_over_period": float(np.median([run["latency_ms"]["p99"] / period_ms for run in runs])),
            "p99_over_p50": float(np.median([run["latency_ms"]["p99"] / run["latency_ms"]["p50"] for run in runs])),
            "per_run_p99_ms": [run["latency_ms"]["p99"] for run in runs]}


def _distinct_frames(size: tuple[int, int], count: int) -> list[Frame]:
    """``count`` frames of :func:`distinct_clip`'s renders through SFS and navigation, at :data:`FPS`."""
    distinct_clip(size, 1)  # renders and caches the images
    width, height = size
    with np.load(CACHE / f"distinct_{width}x{height}_h{HIGHLIGHTS}_{DISTINCT}.npz") as cached:
        images = list(cached["images"])
    config = AppConfig()
    sfs_stage, nav_stage = SFSStage(config.sfs), NavStage(config.nav)
    frames = []
    for index in range(count):
        frame = Frame(index=index, timestamp_ns=round(index * 1e9 / FPS), image=images[index % len(images)],
                      source="bench", capture_ns=time.monotonic_ns())
        frames.append(nav_stage.process(sfs_stage.process(frame)))
    return frames


def bench_writer(*, frames: int, rounds: int) -> dict[str, Any]:
    """Issue 15: CPU per 640x480 frame of the project's ``FrameWriter`` and of ``mcap.writer.Writer``.

    Both write the same encoded messages (JPEG encoded once beforehand; protobuf and JSON
    serialization included in both) with zstd chunks closed every second of media time (the
    library's ``flush()``), into memory, alternately ``rounds`` times; medians of the
    per-round CPU times per frame.
    """
    from mcap.writer import CompressionType, Writer

    from stream.mcap_schema import encode_json
    from stream.sinks.jpeg import JpegCache
    from stream.sinks.mcap_sink import CHUNK_SPAN_NS, FrameWriter, _topic_schema, frame_messages

    sample = _distinct_frames(RATIO_SIZE, frames)
    jpeg = JpegCache(quality=AppConfig().sinks.jpeg_quality)
    for frame in sample:
        jpeg.jpeg(frame)

    def ours() -> int:
        out = io.BytesIO()
        writer = FrameWriter(out, compression=CompressionType.ZSTD)
        for frame in sample:
            writer.write_messages(frame.timestamp_ns, frame_messages(frame, arrival_ns=0, jpeg=jpeg),
                                  sequence=frame.index)
        writer.finish()
        return len(out.getvalue())

    def library() -> int:
        out = io.BytesIO()
        writer = Writer(out, chunk_size=2**40, compression=CompressionType.ZSTD)
        writer.start(profile="", library="oralstream")
        channels: dict[str, int] = {}
        chunk_start = sample[0].timestamp_ns
        for frame in sample:
            if frame.timestamp_ns - chunk_start >= CHUNK_SPAN_NS:
                writer.flush()
                chunk_start = frame.timestamp_ns
            for topic, message in frame_messages(frame, arrival_ns=0, jpeg=jpeg).items():
                if topic not in channels:
                    schema, encoding = _topic_schema(topic)
                    channels[topic] = writer.register_channel(
                        topic, encoding, writer.register_schema(schema.name, schema.encoding, schema.data))
                data = encode_json(message) if isinstance(message, dict) else message.SerializeToString()
                writer.add_message(channels[topic], log_time=frame.timestamp_ns, publish_time=frame.timestamp_ns,
                                   data=data, sequence=frame.index)
        writer.finish()
        return len(out.getvalue())

    cpu: dict[str, list[float]] = {"FrameWriter": [], "mcap.writer.Writer": []}
    size: dict[str, int] = {}
    for _ in range(rounds + 1):
        for name, write in (("FrameWriter", ours), ("mcap.writer.Writer", library)):
            began = time.process_time_ns()
            size[name] = write()
            cpu[name].append((time.process_time_ns() - began) / 1e6 / len(sample))
    ratios = [b / a for a, b in zip(cpu["FrameWriter"][1:], cpu["mcap.writer.Writer"][1:], strict=True)]
    return {"frames": len(sample), "cpu_ms": {name: _stats(values[1:]) for name, values in cpu.items()},
            "bytes_per_frame": {name: n / len(sample) for name, n in size.items()},
            "library_over_ours": _stats(ratios)}


def print_writer(writer: dict[str, Any]) -> None:
    ratio = writer["library_over_ours"]["median"]
    verdict = "within 15 %: use the library" if ratio <= 1.15 else "more than 15 % above: keep FrameWriter"
    print(f"(w) MCAP writer CPU per 640x480 frame, {writer['frames']} frames (SFS + nav of {DISTINCT} renders), "
          f"zstd, a chunk per media second, {writer['cpu_ms']['FrameWriter']['n']} alternating rounds; JPEG "
          "encoded beforehand")
    for name, entry in writer["cpu_ms"].items():
        print(f"    {name}: {_cell(entry)} ms, {writer['bytes_per_frame'][name] / 1024:.1f} KiB a frame")
    print(f"    library / FrameWriter: {ratio:.2f} (IQR {writer['library_over_ours']['iqr']:.2f}): {verdict}")


#: Issue 14's goals: (figure, comparison, bound).
RATIO_GOALS = {"pipeline_over_floor": (">=", 0.25), "sfs": (">=", 10.0), "first_frame_over_import": ("<=", 3.0),
               "mcap_over_jpeg": ("<=", 3.0)}


def _verdict(value: float, goal: tuple[str, float]) -> str:
    comparison, bound = goal
    met = value >= bound if comparison == ">=" else value <= bound
    return f"{comparison} {bound:g}: {'met' if met else 'NOT met'}"


def print_ratios(ratios: dict[str, Any]) -> None:
    def cell(entry: dict[str, float], unit: str = "", digits: int = 2) -> str:
        return f"{entry['median']:.{digits}f}{unit} (IQR {entry['iqr']:.{digits}f})"

    sfs = ratios["sfs"]
    rows = [
        ["pipeline (both sinks, asap) / I/O floor (decode + JPEG q90, 1 thread)",
         f"{cell(ratios['pipeline_fps'], ' fps', 1)} / {cell(ratios['io_floor_fps'], ' fps', 1)}",
         cell(ratios["pipeline_over_floor"]), _verdict(ratios["pipeline_over_floor"]["median"],
                                                       RATIO_GOALS["pipeline_over_floor"])],
        ["straightforward paper reading / SFS stage (preprocessing included)",
         f"{cell(sfs['straightforward_ms'], ' ms', 1)} / {cell(sfs['stage_ms'], ' ms', 1)}",
         cell(sfs["ratio"], "x", 1), _verdict(sfs["ratio"]["median"], RATIO_GOALS["sfs"])],
        ["first frame (both sinks) / bare `python -c \"import numpy, cv2\"`",
         f"{cell(ratios['first_frame_s'], ' s')} / {cell(ratios['bare_import_s'], ' s')}",
         cell(ratios["first_frame_over_import"]), _verdict(ratios["first_frame_over_import"]["median"],
                                                           RATIO_GOALS["first_frame_over_import"])],
        ["MCAP bytes / camera JPEG bytes, per frame",
         f"{ratios['mcap_bytes_per_frame']['median'] / 1024:.1f} KiB / "
         f"{ratios['camera_jpeg_bytes_per_frame']['median'] / 1024:.1f} KiB",
         cell(ratios["mcap_over_jpeg"]), _verdict(ratios["mcap_over_jpeg"]["median"], RATIO_GOALS["mcap_over_jpeg"])],
    ]
    if "mcap_over_q90_jpeg" in ratios:
        # The sinks store an MJPG source's own JPEG: the ratio above then depends on the clip's encoding.
        rows.append(["MCAP bytes / the same frames as JPEG q90 (what the sinks stored before), per frame",
                     f"{ratios['mcap_bytes_per_frame']['median'] / 1024:.1f} KiB / "
                     f"{ratios['q90_jpeg_bytes_per_frame'] / 1024:.1f} KiB",
                     cell(ratios["mcap_over_q90_jpeg"]), "(for comparison)"])
    if "baseline" in ratios:
        base = ratios["baseline"]
        rows.insert(1, [f"  baseline {base['revision']}: pipeline / I/O floor",
                        f"{cell(base['pipeline_fps'], ' fps', 1)} / {cell(ratios['io_floor_fps'], ' fps', 1)}",
                        cell(base["pipeline_over_floor"]),
                        f"this tree / baseline fps {base['this_over_baseline_fps']['median']:.2f}; CPU "
                        f"{base['this_tree_cpu_ms_per_frame']['median']:.1f} / {base['cpu_ms_per_frame']['median']:.1f}"
                        " ms a frame"])
    if ratios.get("flags"):
        print(f"(r) this tree's asap runs with {' '.join(ratios['flags'])}")
    n = ratios["pipeline_fps"]["n"]
    print(f"(r) ratios that travel, {ratios['size']}, {ratios['frames']}-frame clip of {DISTINCT} distinct renders, "
          f"{n} alternating rounds "
          f"(SFS: n={sfs['ratio']['n']} alternating frames); medians")
    print(format_table(["ratio", "numerator / denominator", "ratio", "goal"], rows))
    print("    MCAP payload per frame by topic (before chunk compression): " + ", ".join(
        f"{topic} {size / 1024:.1f} KiB" for topic, size in ratios["topic_bytes_per_frame"].items()))
    rows = []
    baseline_rows = ratios.get("realtime_baseline", {})
    for name, run in ratios["realtime"].items():
        tree_runs = [("this tree", run)]
        if name in baseline_rows:
            tree_runs.append((f"baseline {ratios['baseline']['revision']}", baseline_rows[name]))
        for tree, row in tree_runs:
            latency = row["latency_ms"]
            rows.append([name, tree, f"{row['fps_clip']} fps ({row['period_ms']:.1f} ms)", row.get("runs", 1),
                         f"{row['frames']:.0f}", f"{row['dropped']:.0f}", f"{latency['p50']:.1f}",
                         f"{latency['p99']:.1f}", f"{latency['max']:.1f}", f"{row['p99_over_period']:.2f}",
                         f"{row['p99_over_p50']:.2f}"])
    print("    realtime (both sinks): a clip at a share of the median asap rate; goal at 60 %: p99 <= period "
          "and <= 2.5 p50; medians of the runs (a baseline's alternate with this tree's at the same rate)")
    print(format_table(["clip rate", "tree", "fps (period)", "runs", "frames", "dropped", "lat p50", "lat p99",
                        "lat max", "p99/period", "p99/p50"], rows))


# ----------------------------------------------------------------------------- report

def _cell(entry: dict[str, float]) -> str:
    return f"{entry['median']:.2f} ±{entry['iqr'] / 2:.2f}"


def print_stages(stages: dict[str, dict[str, Any]]) -> None:
    sizes = list(stages)
    names = list(dict.fromkeys(name for size in sizes for name in stages[size]))
    header = ["stage (ms per frame)", *(f"{s} wall" for s in sizes), *(f"{s} cpu" for s in sizes)]
    rows = []
    for name in names:
        walls = [_cell(stages[s][name]["wall_ms"]) if name in stages[s] else "-" for s in sizes]
        cpus = [_cell(stages[s][name]["cpu_ms"]) if name in stages[s] else "-" for s in sizes]
        rows.append([name, *walls, *cpus])
    config = SFSConfig()
    work = ", ".join(f"{s} -> {'x'.join(map(str, config.working_size(*_size(s)[::-1])))}" for s in sizes)
    print("(a) stages: median ±half-IQR; cpu = process CPU time, all threads (sinks: per frame of a batch)")
    print(f"    preprocessing to near-light run at the input size; the SFS stage's auto work size "
          f"(at most {WORK_WIDTH} px wide): {work}")
    print(format_table(header, rows))


def _size(text: str) -> tuple[int, int]:
    """``"WxH"`` as ``(W, H)``."""
    width, height = (int(v) for v in text.split("x"))
    return width, height


def print_reference(reference: dict[str, Any]) -> None:
    n = reference["ms"]["paper literal"]["n"]
    print(f"(b) SFS stage vs the paper read literally ({reference['size']}, alternating, n={n}; "
          f"default model {reference['model']!r}):")
    print("    " + "   ".join(f"{name} {_cell(entry)} ms" for name, entry in reference["ms"].items()))
    for name, ratio in reference["speed_ratio"].items():
        print(f"    speed ratio, paper literal / {name}: median {ratio['median']:.1f}x (IQR {ratio['iqr']:.1f})")


def print_accuracy(accuracy: dict[str, dict[str, float]]) -> None:
    print(f"(d) --work-size and accuracy: Pearson r of the default model's ({SFSConfig().model!r}) depth vs the "
          f"render's z-depth (mean of {len(TIP_POSITIONS_MM)} views)")
    for size, scores in accuracy.items():
        print(f"    {size}: " + "   ".join(f"{_accuracy_label(label, size)} r = {value:.3f}"
                                         for label, value in scores.items()))


def _accuracy_label(label: str, size: str) -> str:
    """``auto`` with the working size it picks at ``size`` ("WxH")."""
    if label != "auto":
        return label
    width, height = _size(size)
    work_width, work_height = SFSConfig().working_size(height, width)
    return f"auto {work_width}x{work_height}"


def print_pipeline(runs: dict[str, Any]) -> None:
    header = ["run (both sinks)", "frames", "fps", "dropped", "sink lost", "lat p50", "lat p99", "lat max",
              "sfs p50", "cpu/frame", "peak RSS MiB"]
    rows = []
    for name, run in runs.items():
        latency = run["latency_ms"]
        rows.append([name, run["frames"], f"{run['fps']:.1f}", run["dropped"], run["sink_lost"],
                     f"{latency['p50']:.1f}", f"{latency['p99']:.1f}", f"{latency['max']:.1f}",
                     f"{run['stages_ms']['sfs']['p50']:.1f}", f"{run['cpu_ms_per_frame']:.1f}",
                     f"{run['peak_rss_mib']:.0f}"])
    print("(c) pipeline: python -m stream --source CLIP --headless --mcap --rrd, the defaults (auto work size) unless"
          " flagged (ms; latency: capture to command; cpu/frame: the child's CPU time, all threads, start-up included,"
          " per frame)")
    print(format_table(header, rows))


def _flatten(tree: Any, prefix: str = "") -> dict[str, float]:
    if isinstance(tree, dict):
        flat: dict[str, float] = {}
        for key, value in tree.items():
            flat.update(_flatten(value, f"{prefix}/{key}" if prefix else str(key)))
        return flat
    return {prefix: float(tree)} if isinstance(tree, int | float) and not isinstance(tree, bool) else {}


def _full_size_names(key: str) -> str:
    """A figure's name in a run from before the ``auto`` default, when SFS ran at full size unless flagged."""
    parts = key.split("/")
    for index, part in enumerate(parts):
        if part.startswith("sfs stage") and "(" not in part:
            parts[index] = f"{part} (full size)"
        elif part.startswith(("asap ", "realtime ")) and "--work-size" not in part:
            parts[index] = f"{part} --work-size full"
    return "/".join(parts)


def print_comparison(old: dict[str, Any], new: dict[str, Any]) -> None:
    """Every figure present in both runs: old, new, new / old.

    A run from before the ``auto`` default (no ``work_size_default`` in its metadata) ran SFS at
    full size; its figures are matched to this run's full-size ones.
    """
    flat_old, flat_new = _flatten(old["figures"]), _flatten(new["figures"])
    if "work_size_default" not in old["meta"]:
        flat_old = {_full_size_names(key): value for key, value in flat_old.items()}
    keys = [key for key in flat_new if key in flat_old and not key.endswith(("/n", "/iqr", "frames"))]
    rows = [[key, f"{flat_old[key]:.3g}", f"{flat_new[key]:.3g}",
             f"{flat_new[key] / flat_old[key]:.2f}" if flat_old[key] else "-"] for key in keys]
    print(f"comparison with {old['meta']['time']} (git {old['meta']['git']}):")
    print(format_table(["figure", "old", "new", "new/old"], rows))


def metadata() -> dict[str, Any]:
    git = subprocess.run(["git", "describe", "--always", "--dirty"], cwd=REPO_ROOT, capture_output=True, text=True)
    return {"time": datetime.now().isoformat(timespec="seconds"), "git": git.stdout.strip(),
            "host": platform.node(), "cpus": os.cpu_count(), "load_avg": os.getloadavg(),
            "python": platform.python_version(), "numpy": np.__version__, "opencv": cv2.__version__,
            "opencv_threads": cv2.getNumThreads(), "work_size_default": SFSConfig().work_size, "argv": sys.argv[1:]}


SECTIONS = ("ratios", "writer", "stages", "reference", "accuracy", "pipeline")


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", default=",".join(SECTIONS), help=f"comma-separated sections of {SECTIONS}")
    parser.add_argument("--sizes", default=",".join(f"{w}x{h}" for w, h in SIZES), help="stage sizes, WxH,...")
    parser.add_argument("--repeats", type=int, default=30, help="timed frames per stage and size")
    parser.add_argument("--sink-frames", type=int, default=30, help="frames per sink batch")
    parser.add_argument("--sink-batches", type=int, default=5, help="timed sink batches")
    parser.add_argument("--reference-repeats", type=int, default=9, help="alternating stage/literal pairs")
    parser.add_argument("--frames", type=int, default=600, help="frames of the asap runs")
    parser.add_argument("--realtime-frames", type=int, default=300, help="frames of the realtime runs (30 fps)")
    parser.add_argument("--work-sizes", default="640x480:320x240,1280x720:640x360",
                        help="input:work size pairs of the accuracy section")
    parser.add_argument("--ratio-rounds", type=int, default=3, help="alternating rounds of the ratio section")
    parser.add_argument("--baseline", help="git revision whose pipeline the ratio section also runs, alternately")
    parser.add_argument("--flags", default="", help="flags of this tree's asap runs in the ratio section, e.g. "
                        "'--sfs-worker asap' (not the baseline's)")
    parser.add_argument("--ratio-frames", type=int, default=300, help="frames of the ratio section's asap clip")
    parser.add_argument("--writer-frames", type=int, default=90, help="frames of the MCAP writer section")
    parser.add_argument("--realtime-rounds", type=int, default=1,
                        help="runs of each realtime row (alternating with --baseline's at the same clip rate)")
    parser.add_argument("--realtime-seconds", type=float, default=10.0,
                        help="media seconds of the ratio section's realtime runs")
    parser.add_argument("--json", type=Path, help="where to save the figures (default benchmarks/results/)")
    parser.add_argument("--compare", type=Path, help="an earlier run's JSON to print side by side")
    args = parser.parse_args(argv)
    sections = set(args.only.split(","))
    if not sections <= set(SECTIONS):
        parser.error(f"--only takes sections of {SECTIONS}, got {args.only!r}")
    sizes = [_size(text) for text in args.sizes.split(",")]
    work_sizes = dict(pair.split(":") for pair in args.work_sizes.split(","))

    meta = metadata()
    print(f"bench_perf {meta['time']}  git {meta['git']}  {meta['cpus']} cpus  load {meta['load_avg']}")
    figures: dict[str, Any] = {}
    if "ratios" in sections:
        figures["ratios"] = bench_ratios(rounds=args.ratio_rounds, frames=args.ratio_frames, baseline=args.baseline,
                                         flags=args.flags.split(), realtime_rounds=args.realtime_rounds,
                                         sfs_repeats=args.reference_repeats * 2, realtime_s=args.realtime_seconds)
        print_ratios(figures["ratios"])
    if "writer" in sections:
        figures["writer"] = bench_writer(frames=args.writer_frames, rounds=args.ratio_rounds)
        print_writer(figures["writer"])
    if "stages" in sections:
        figures["stages"] = {f"{w}x{h}": bench_stages((w, h), repeats=args.repeats, sink_frames=args.sink_frames,
                                                      sink_batches=args.sink_batches) for w, h in sizes}
        print_stages(figures["stages"])
    if "reference" in sections:
        figures["reference"] = bench_reference((640, 480), repeats=args.reference_repeats)
        print_reference(figures["reference"])
    if "accuracy" in sections:
        figures["accuracy"] = bench_work_size_accuracy(
            [(_size(size), _size(work)) for size, work in work_sizes.items()])
        print_accuracy(figures["accuracy"])
    if "pipeline" in sections:
        figures["pipeline"] = bench_pipeline(frames=args.frames, realtime_frames=args.realtime_frames)
        print_pipeline(figures["pipeline"])
    own_peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    figures["bench_peak_rss_mib"] = own_peak
    print(f"peak RSS of this process (stages, sinks, reference): {own_peak:.0f} MiB")
    meta["load_avg_end"] = os.getloadavg()
    report = {"meta": meta, "figures": figures}
    path = args.json or RESULTS / f"perf-{datetime.now():%Y%m%d-%H%M%S}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(report, indent=1) + "\n")
    print(f"saved {path}")
    if args.compare is not None:
        print_comparison(json.loads(args.compare.read_text()), report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
