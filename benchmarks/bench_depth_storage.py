"""Bytes and CPU of ``/sfs/depth`` encodings, side by side, on the frames of ``bench_perf``'s ratio clip.

The MCAP ratio goal of issue #14 is at most 3x the camera JPEG's bytes per frame with depth at
the working size or finer.  What ``/sfs/depth`` costs is the open question; this benchmark puts
the candidates side by side on the same depth maps, with what each costs in CPU and precision:

* ``16UC1 10-bit, zstd 3`` -- what the MCAP sink writes (:func:`stream.mcap_schema.encode_depth`:
  ``foxglove.RawImage``, chunks of one second compressed with zstd at the library's level 3);
* the same with 8 to 16 bits (12 is what the sink wrote before), and 12 bits at zstd 9;
* ``PNG 16-bit`` in a ``foxglove.CompressedImage`` (zlib level 1): PNG's row filters predict
  smooth depth, which a general-purpose compressor cannot, for more CPU.

Frames: the :data:`bench_perf.DISTINCT` renders of the ratio clip (640x480, each its own tip
position and noise seed), decoded from the MJPG clip as the pipeline reads it, through
:class:`sfs.depth.DepthEstimator` (default config, working size 240x180).  The camera JPEG column
is the clip's own MJPG packets, which the sinks store (``sinks.camera_jpeg = "source"``).
The last column is what the whole MCAP's bytes per frame over the camera JPEG's (as ``bench_perf``
reports it) would be with each encoding: an MCAP of the same clip written by the CLI, less the
sink's own depth bytes (the first row), plus the row's.

Precision: the Pearson r (best scale and offset) of the stored depth against the renderer's
z-depth at the working size, mean over frames, against the float depth's own r: a coarser step
that changes r in the fourth decimal costs nothing a user can see.

    .venv/bin/python benchmarks/bench_depth_storage.py
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import zstandard
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.bench_perf import CACHE, DISTINCT, FPS, HIGHLIGHTS, RATIO_SIZE, distinct_clip
from benchmarks.common import REPO_ROOT, format_table, pearson_affine, read_video
from sfs.config import SFSConfig
from sfs.depth import DepthEstimator
from sfs.render import ElbowScene, EndoscopeCamera, TipPose, render_elbow
from stream.mcap_schema import DEPTH_LEVELS, MAX_DEPTH_LEVELS, decode_depth, encode_depth


def clip_frames(path: Path) -> tuple[list[np.ndarray], list[bytes]]:
    """Decoded frames and the raw MJPG packets of ``path``."""
    decoded, packets = read_video(path), []
    raw = cv2.VideoCapture(str(path))
    raw.set(cv2.CAP_PROP_FORMAT, -1)
    while True:
        ok, packet = raw.read()
        if not ok:
            break
        packets.append(packet.tobytes())
    raw.release()
    return decoded, packets


def truth_depths(count: int) -> list[np.ndarray]:
    """The renderer's z-depth of the ratio clip's :data:`DISTINCT` renders (cached)."""
    width, height = RATIO_SIZE
    path = CACHE / f"distinct_{width}x{height}_h{HIGHLIGHTS}_{DISTINCT}_truth.npz"
    if not path.exists():
        camera = EndoscopeCamera(width=width, height=height)
        depths = [render_elbow(ElbowScene(), camera, TipPose(s_mm=6.0 + 12.0 * k / DISTINCT), highlights=HIGHLIGHTS,
                               seed=100 + k).depth for k in range(DISTINCT)]
        np.savez(path, depths=np.stack(depths))
    with np.load(path) as cached:
        return list(cached["depths"][:count])


def bits_levels(bits: int) -> int:
    """Levels of a ``bits``-bit store: 0 and ``levels + 1`` codes fit (:data:`DEPTH_LEVELS` is 10 bits')."""
    return min((1 << bits) - 1, MAX_DEPTH_LEVELS)


def levels(depth: np.ndarray, bits: int) -> np.ndarray:
    """``depth`` as :func:`encode_depth` stores it in ``bits`` bits (0 = none)."""
    message = encode_depth(depth, timestamp_ns=0, levels=bits_levels(bits))
    return np.frombuffer(message.data, dtype="<u2").reshape(depth.shape)


def decoded(pixels: np.ndarray, bits: int) -> np.ndarray:
    message = RawImage(width=pixels.shape[1], height=pixels.shape[0], encoding="16UC1", step=2 * pixels.shape[1],
                       data=pixels.tobytes())
    return decode_depth(message, levels=bits_levels(bits))


def zstd_bytes(payloads: list[bytes], level: int) -> tuple[float, float]:
    """Bytes per frame and CPU ms per frame of one-second chunks compressed at ``level``."""
    per_chunk = max(1, round(FPS))
    start = time.process_time()
    total = sum(len(zstandard.ZstdCompressor(level=level).compress(b"".join(payloads[i:i + per_chunk])))
                for i in range(0, len(payloads), per_chunk))
    return total / len(payloads), (time.process_time() - start) * 1e3 / len(payloads)


def png_bytes(images: list[np.ndarray], level: int) -> tuple[float, float]:
    start = time.process_time()
    total = sum(len(cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, level])[1]) for image in images)
    return total / len(images), (time.process_time() - start) * 1e3 / len(images)


def mcap_per_frame(clip: Path, frames: int) -> float:
    """Bytes per frame of the MCAP the CLI writes for ``clip`` (both sinks' defaults, MCAP only)."""
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder) / "run.mcap"
        subprocess.run([sys.executable, "-m", "stream", "--source", str(clip), "--mcap", str(out), "--pace", "asap",
                        "--max-frames", str(frames)], check=True, cwd=REPO_ROOT, capture_output=True)
        return out.stat().st_size / frames


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=120, help="frames of the ratio clip (a multiple of 30)")
    args = parser.parse_args(argv)
    clip = distinct_clip(RATIO_SIZE, args.frames)
    images, packets = clip_frames(clip)
    estimator = DepthEstimator(SFSConfig())
    depths = [estimator(image).work_depth for image in images]
    truths = [cv2.resize(t, d.shape[::-1], interpolation=cv2.INTER_AREA) for t, d in
              zip(truth_depths(len(images)) * (len(images) // DISTINCT + 1), depths, strict=False)]
    camera = sum(map(len, packets)) / len(packets)
    whole = mcap_per_frame(clip, len(images))

    def accuracy(stored: list[np.ndarray]) -> float:
        return float(np.mean([pearson_affine(s, t) for s, t in zip(stored, truths, strict=True)]))

    rows = []
    float_r = accuracy(depths)
    def zstd3(px: list[np.ndarray]) -> tuple[float, float]:
        return zstd_bytes([p.tobytes() for p in px], 3)

    cases: list[tuple[str, int, Callable[[list[np.ndarray]], tuple[float, float]]]] = [
        ("16UC1 10-bit, zstd 3 (the sink's)", 10, zstd3),
        ("16UC1 16-bit, zstd 3", 16, zstd3),
        ("16UC1 12-bit, zstd 3 (the sink's before)", 12, zstd3),
        ("16UC1 12-bit, zstd 9", 12, lambda px: zstd_bytes([p.tobytes() for p in px], 9)),
        ("16UC1 11-bit, zstd 3", 11, zstd3),
        ("16UC1 9-bit, zstd 3", 9, zstd3),
        ("16UC1 8-bit, zstd 3", 8, zstd3),
        ("PNG 16-bit of 12-bit values, zlib 1", 12, lambda px: png_bytes(px, 1)),
        ("PNG 16-bit of 10-bit values, zlib 1", 10, lambda px: png_bytes(px, 1)),
    ]
    sink_size = None
    for name, bits, measure in cases:
        pixels = [levels(d, bits) for d in depths]
        size, cpu = measure(pixels)
        sink_size = size if sink_size is None else sink_size  # the first row is the sink's
        r = accuracy([decoded(p, bits) for p in pixels])
        rows.append([name, f"{size / 1024:.1f}", f"{cpu:.2f}", f"{r:.4f} ({r - float_r:+.4f})",
                     f"{(whole - sink_size + size) / camera:.2f}"])
    height, width = depths[0].shape
    print(f"/sfs/depth at {width}x{height} (working size) of {len(images)} frames of {clip.name}; camera JPEG "
          f"{camera / 1024:.1f} KiB/frame; the CLI's MCAP {whole / 1024:.1f} KiB/frame ({whole / camera:.2f}x); "
          f"float depth r = {float_r:.4f}")
    print(format_table(["encoding", "KiB/frame", "encode CPU ms/frame", "r vs truth (vs float)",
                        "MCAP / camera JPEG"], rows))
    # Round trip: the sink's encoding reads back to within half a level.
    check = decode_depth(encode_depth(depths[0], timestamp_ns=0), levels=DEPTH_LEVELS)
    error = np.nanmax(np.abs(check - depths[0]))
    print(f"sink round trip max error {error:.2e} (half a level is {0.5 / DEPTH_LEVELS:.2e})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
