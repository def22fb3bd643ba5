"""Regenerate recordings/ from scratch: short rendered clips, their truth, and their goldens.

Run from the repository root::

    python scripts/make_recordings.py            # render, write, re-bless goldens
    python scripts/make_recordings.py --out DIR  # somewhere else (e.g. to compare)
    python scripts/make_recordings.py --truth-only  # rewrite only the .truth.jsonl files

Each clip is rendered by the project's physical renderer (:mod:`sfs.render`: the
paper's oral elbow seen from a scope tip with a point light) and written as

* ``<clip>.mcap``: the input frames, lossless (PNG on ``/camera/image``, through the
  ``oralstream record`` sink), which is what ``oralstream regress`` replays;
* ``<clip>.avi``: the same frames as MJPG, for ``oralstream --source <clip>.avi``;
* ``<clip>.truth.jsonl``: per-frame ground truth from the renderer (tip pose, true
  lumen position, true depth statistics in mm and the 12x16 block means of the true depth
  on the golden's grid, blank and highlight flags), which ``oralstream regress`` scores
  the pipeline against;
* ``<clip>.golden.jsonl``: the pipeline's figures on the ``.mcap`` with the default
  configuration (:mod:`stream.regress`), i.e. this script re-blesses the goldens.

Everything is seeded: the same code and library versions give the same files.

The files go through the command's own output guard (:mod:`stream.outputs`): each is written
under ``X.part`` and renamed when complete, so an interrupted run leaves the previous file in
place; a file at one of those names that is not of its kind (``--out`` pointed at a folder of
one's own files) is refused in one line unless ``--force``; an output that is a symlink keeps
its link.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import shutil
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

# The project need not be installed: import it from the repository this script lives in.
REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from sfs.render import ElbowScene, EndoscopeCamera, Rendering, TipPose, elbow_path, render_elbow  # noqa: E402
from stream.errors import StreamError  # noqa: E402
from stream.frame import Frame  # noqa: E402
from stream.outputs import check_outputs, reserved_outputs  # noqa: E402
from stream.record import RawRecordingSink  # noqa: E402
from stream.regress import bless, depth_grid, regress_config  # noqa: E402

TRUTH_FORMAT = "oralstream-truth/1"
FPS = 30.0
WIDTH, HEIGHT = 320, 240
#: The scope's light is covered (lens against the tongue): a tiny fraction of the exposure.
BLANK_LIGHT_FRACTION = 1e-4


@dataclass(frozen=True, slots=True)
class Clip:
    """One recording: a tip path through a scene, and what the renderer adds on top.

    Attributes
    ----------
    name : str
        File stem in recordings/.
    frames : int
        Number of frames (at :data:`FPS`).
    start_mm, end_mm : float
        Arc length of the tip along the centreline at the first and last frame.
    sway_mm, swing_deg : float
        Lateral sway and tip swing of the path (see ``sfs.render.elbow_path``).
    highlights, teeth : int
        Saliva spots per frame and teeth patches.
    saturate : bool
        Saliva spots saturate the sensor.
    blank : tuple of 2 ints
        Frames ``[first, last)`` rendered with the light covered.
    color : bool
        BGR frames (else gray: a third of the PNG size).
    seed : int
        Seed of the path, the noise and the spots.
    """

    name: str
    frames: int
    start_mm: float
    end_mm: float
    sway_mm: float = 0.0
    swing_deg: float = 0.0
    highlights: int = 0
    teeth: int = 0
    saturate: bool = False
    blank: tuple[int, int] = (0, 0)
    color: bool = False
    seed: int = 0


SCENE = ElbowScene(albedo_variation=0.15, albedo_seed=3)
CLIPS = (
    # Through the mouth toward the bend, teeth in view at first.
    Clip("oral_elbow_approach", frames=40, start_mm=2.0, end_mm=30.0, sway_mm=0.8, swing_deg=4.0, teeth=6,
         color=True, seed=1),
    # Through the bend: the lumen swings down and away.
    Clip("oral_elbow_pass", frames=40, start_mm=30.0, end_mm=85.0, sway_mm=1.5, swing_deg=8.0, seed=2),
    # Wet mucosa with saturated saliva spots, and the light covered for 10 frames.
    Clip("oral_elbow_saliva_blank", frames=40, start_mm=15.0, end_mm=45.0, sway_mm=1.0, swing_deg=5.0,
         highlights=5, saturate=True, blank=(15, 25), seed=3),
)


def _timestamp_ns(index: int) -> int:
    return round(index * 1e9 / FPS)


def _rounded(value: float | None, digits: int = 6) -> float | None:
    if value is None or not math.isfinite(value):
        return None
    return float(f"{value:.{digits}g}")


def _truth(index: int, pose: TipPose, rendering: Rendering, *, blank: bool) -> dict:
    depth = rendering.depth[np.isfinite(rendering.depth)].astype(np.float64)
    stats = {"nan_fraction": 1.0 - depth.size / rendering.depth.size}
    if depth.size:
        p05, p50, p95 = np.percentile(depth, (5, 50, 95))
        stats.update(min=depth.min(), p05=p05, p50=p50, p95=p95, max=depth.max(), mean=depth.mean())
    lumen = rendering.lumen_xy
    return {
        "index": index,
        "timestamp_ns": _timestamp_ns(index),
        "pose": {"s_mm": _rounded(pose.s_mm), "offset_mm": [_rounded(v) for v in pose.offset_mm],
                 "yaw_deg": _rounded(pose.yaw_deg), "pitch_deg": _rounded(pose.pitch_deg)},
        "blank": blank,
        # Renderer round-off leaves ~1e-17 where the lumen is exactly centred: write 0.
        "lumen_x": None if lumen is None else _rounded(round(lumen[0], 9)),
        "lumen_y": None if lumen is None else _rounded(round(lumen[1], 9)),
        "depth_mm": {key: _rounded(float(value)) for key, value in stats.items()},
        "highlight_fraction": _rounded(float(rendering.highlight_mask.mean())),
        # On the golden's grid (stream.regress.depth_grid), so regress can correlate the two.
        "depth_grid_mm": [[_rounded(float(v), 5) for v in row] for row in depth_grid(rendering.depth)],
    }


def make_clip(clip: Clip, out: Path, *, truth_only: bool = False, force: bool = False) -> None:
    """Render ``clip`` and write its .mcap, .avi and truth into ``out`` (only the truth with ``truth_only``).

    All of them are checked first (:func:`stream.outputs.check_outputs`: a file of another kind at
    one of the names is refused unless ``force``) and written under temporary names, renamed only
    once the clip is complete.
    """
    names = {"truth": out / f"{clip.name}.truth.jsonl"}
    formats = {"truth": "truth"}
    if not truth_only:
        names |= {"mcap": out / f"{clip.name}.mcap", "avi": out / f"{clip.name}.avi"}
        formats |= {"mcap": "mcap", "avi": "avi"}
    flags = {key: f"{clip.name}'s {path.suffix}" for key, path in names.items()}
    planned = check_outputs(inputs={}, outputs={flags[k]: p for k, p in names.items()},
                            formats={flags[k]: f for k, f in formats.items()}, force=force)
    camera = EndoscopeCamera(width=WIDTH, height=HEIGHT, color=clip.color)
    blank_camera = dataclasses.replace(camera, light_power=camera.light_power * BLANK_LIGHT_FRACTION)
    poses = elbow_path(SCENE, clip.frames, start_mm=clip.start_mm, end_mm=clip.end_mm, sway_mm=clip.sway_mm,
                       swing_deg=clip.swing_deg, seed=clip.seed)
    header = {"format": TRUTH_FORMAT, "clip": clip.name, "fps": FPS, "frames": clip.frames,
              "scene": dataclasses.asdict(SCENE), "camera": dataclasses.asdict(camera),
              "clip_settings": dataclasses.asdict(clip),
              "notes": "depth_mm is the renderer's z-depth in mm; lumen_x/y are normalized image coordinates "
                       "(x right, y down, -1..1), null when the lumen is out of view"}
    lines = [json.dumps(header, sort_keys=True)]
    with reserved_outputs(planned) as reserved, tempfile.TemporaryDirectory(dir=out, prefix=".render-") as scratch:
        # OpenCV picks the container by the name's ending, so the video is rendered as scratch/X.avi
        # and copied into its reserved temporary name (the locked file itself) once complete.
        video_path = Path(scratch) / f"{clip.name}.avi"
        recording = None if truth_only else RawRecordingSink(reserved.part(flags["mcap"]))
        video = None if truth_only else cv2.VideoWriter(str(video_path), cv2.VideoWriter_fourcc(*"MJPG"), FPS,
                                                        (WIDTH, HEIGHT), clip.color)
        try:
            for index, pose in enumerate(poses):
                blank = clip.blank[0] <= index < clip.blank[1]
                rendering = render_elbow(SCENE, blank_camera if blank else camera, pose, highlights=clip.highlights,
                                         teeth=clip.teeth, saturate=clip.saturate, seed=clip.seed * 1000 + index)
                if recording is not None and video is not None:
                    recording.write(Frame(index=index, timestamp_ns=_timestamp_ns(index), image=rendering.image,
                                          source=clip.name))
                    video.write(rendering.image)
                lines.append(json.dumps(_truth(index, pose, rendering, blank=blank)))
                print(f"\r{clip.name}: frame {index + 1}/{clip.frames}", end="", file=sys.stderr, flush=True)
        finally:
            if recording is not None and video is not None:
                recording.close()
                video.release()
        print(file=sys.stderr)
        if video is not None:
            shutil.copyfile(video_path, reserved.part(flags["avi"]))
        reserved.part(flags["truth"]).write_text("\n".join(lines) + "\n", encoding="utf-8")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=REPO / "recordings", help="folder to write (default: recordings/)")
    parser.add_argument("--clips", nargs="*", default=None, help="only these clip names (default: all)")
    parser.add_argument("--truth-only", action="store_true",
                        help="rewrite only the .truth.jsonl files (the renderer is seeded: same truth, new fields)")
    parser.add_argument("--force", action="store_true",
                        help="replace files at the clips' names even when they are not recordings, videos or truth")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    chosen = [c for c in CLIPS if args.clips is None or c.name in args.clips]
    unknown = sorted(set(args.clips or ()) - {c.name for c in CLIPS})
    if unknown:
        parser.error(f"unknown clip {unknown[0]!r}; known: {', '.join(c.name for c in CLIPS)}")
    config = regress_config()
    try:
        for clip in chosen:
            make_clip(clip, args.out, truth_only=args.truth_only, force=args.force)
            if args.truth_only:
                print(f"{clip.name}: wrote .truth.jsonl")
                continue
            golden = bless(args.out / f"{clip.name}.mcap", config)
            print(f"{clip.name}: wrote .mcap, .avi, .truth.jsonl; blessed {golden.name}")
    except StreamError as error:
        print(f"make_recordings: error: {error}", file=sys.stderr)
        return 2
    total = sum(p.stat().st_size for p in args.out.iterdir() if p.is_file())
    print(f"{args.out}: {total / 2**20:.2f} MiB in total")
    return 0


if __name__ == "__main__":
    sys.exit(main())
