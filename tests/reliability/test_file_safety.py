"""Nothing the user has is ever damaged (issue #17): one test per case of the fault hunt.

Every refused case checks the exit status, one ``oralstream: error:`` line without a
traceback, and that every file in the test's folder (the inputs and any previous output)
is byte-identical afterwards (sha256), with no file added or removed.  The cases that must
run (a BOM in the TOML, a bad image inside a folder, a video that stops decoding) check
what they produce instead.  Signals and concurrent runs use real processes.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import signal
import struct
import subprocess
import time
import zlib
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest

from stream.cli import EXIT_ERROR, main
from stream.mcap_schema import TOPIC_IMAGE
from stream.mcap_tools import inspect_mcap
from stream.sources.images import MAX_IMAGE_PIXELS, header_size
from tests.conftest import endoscope_frame
from tests.reliability.helpers import (
    FFMPEG_LOG,
    LIBPNG_LOG,
    REPO,
    Child,
    assert_one_error_line,
    child_env,
    command,
    run_cli,
    topic_counts,
)

RUN = ("--headless", "--pace", "asap", "--quiet")
LONG_NAME = "n" * 300
IGNORE = re.compile(f"{FFMPEG_LOG.pattern}|{LIBPNG_LOG.pattern}")

# Each case builds its files in the folder given (which holds clip.avi) and returns
# (arguments, texts the error line must quote).
Case = Callable[[Path], tuple[list[str], list[str]]]


def _same_prefix(stderr: str) -> str:
    # `oralstream depth` names itself in its errors (stream.depth_cli.PROG).
    return stderr.replace("oralstream depth: error: ", "oralstream: error: ")


def snapshot(folder: Path) -> dict[str, str]:
    """sha256 of every file under ``folder`` (a symlink by its target), by relative path."""
    digests = {}
    for path in sorted(folder.rglob("*")):
        key = str(path.relative_to(folder))
        if path.is_symlink():
            digests[key] = "-> " + os.readlink(path)
        elif path.is_file():
            digests[key] = hashlib.sha256(path.read_bytes()).hexdigest()
    return digests


def _png_header_only(path: Path, width: int, height: int) -> Path:
    """A 74-byte PNG: a valid signature and IHDR claiming ``width`` x ``height``, then garbage."""
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    chunk = struct.pack(">I", len(ihdr)) + b"IHDR" + ihdr + struct.pack(">I", zlib.crc32(b"IHDR" + ihdr))
    data = b"\x89PNG\r\n\x1a\n" + chunk
    path.write_bytes(data + b"\x00" * (74 - len(data)))
    return path


def _big_valid_png(path: Path, side: int) -> Path:
    """A valid, all-black, 8-bit gray PNG of ``side`` x ``side`` (never whole in memory)."""
    def chunk(kind: bytes, body: bytes) -> bytes:
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))

    # The rows are all alike: deflate a block of them once, ending in a full flush (which resets the
    # compressor, so the same block compresses to the same bytes again), and repeat it; the zlib
    # stream is its header, the blocks, an empty final block and the Adler-32 of all the rows.
    row = bytes(side + 1)  # filter byte 0, then the pixels
    rows_per_block = 1000
    blocks, rest = divmod(side, rows_per_block)

    def deflated(rows: int) -> bytes:
        compressor = zlib.compressobj(9, zlib.DEFLATED, -15)
        return compressor.compress(row * rows) + compressor.flush(zlib.Z_FULL_FLUSH)

    block, checksum = deflated(rows_per_block), 1
    for _ in range(blocks):
        checksum = zlib.adler32(row * rows_per_block, checksum)
    checksum = zlib.adler32(row * rest, checksum)
    ending = zlib.compressobj(9, zlib.DEFLATED, -15).flush(zlib.Z_FINISH)
    data = b"\x78\xda" + block * blocks + deflated(rest) + ending + struct.pack(">I", checksum)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", side, side, 8, 0, 0, 0, 0))
                     + chunk(b"IDAT", data) + chunk(b"IEND", b""))
    return path


def _image(folder: Path, name: str = "frame.png", size: tuple[int, int] = (160, 120)) -> Path:
    path = folder / name
    assert cv2.imwrite(str(path), endoscope_frame(0, size))
    return path


def _recording(folder: Path) -> Path:
    path = folder / "rec.mcap"
    assert main(["record", "--source", str(folder / "clip.avi"), "--out", str(path), "--max-frames", "4"]) == 0
    return path


def _toml(folder: Path, text: str) -> Path:
    path = folder / "settings.toml"
    path.write_text(text, encoding="utf-8")
    return path


#: How a previous output of each kind starts (stream.outputs.FORMATS): only a file of the
#: output's own format is replaced without --force.
PREVIOUS_HEAD = {".mcap": b"\x89MCAP0\r\n", ".rrd": b"RRF2", ".json": b'{"previous": '}


def _previous(folder: Path, name: str = "out.mcap") -> Path:
    """A previous output of ``name``'s kind (by suffix), which a refused run must leave as it was."""
    path = folder / name
    path.write_bytes(PREVIOUS_HEAD.get(path.suffix, b"") + b"a previous output that must survive " * 100)
    return path


def _foreign(folder: Path, name: str, content: bytes = b"the user's own notes, not an output\n") -> Path:
    path = folder / name
    path.write_bytes(content)
    return path


# D20: an output flag pointed at an existing file of another kind (a typo's victim).
def _mcap_onto_another_video(f: Path) -> tuple[list[str], list[str]]:
    other = f / "other.avi"
    other.write_bytes((f / "clip.avi").read_bytes())
    return ["--source", _clip(f), "--mcap", str(other)], ["--mcap", "other.avi", "not an MCAP file", "--force"]


def _rrd_onto_notes(f: Path) -> tuple[list[str], list[str]]:
    return ["--source", _clip(f), "--rrd", str(_foreign(f, "notes.txt"))], ["--rrd", "not a Rerun .rrd file"]


def _stats_onto_csv(f: Path) -> tuple[list[str], list[str]]:
    return (["--source", _clip(f), "--stats-json", str(_foreign(f, "table.csv", b"a,b\n1,2\n"))],
            ["--stats-json", "not a JSON object"])


def _mcap_symlink_to_notes(f: Path) -> tuple[list[str], list[str]]:
    (f / "link.mcap").symlink_to(_foreign(f, "notes.txt"))
    return ["--source", _clip(f), "--mcap", str(f / "link.mcap")], ["link.mcap", "not an MCAP file"]


def _mcap_onto_rrd(f: Path) -> tuple[list[str], list[str]]:
    return ["--source", _clip(f), "--mcap", str(_previous(f, "run.rrd"))], ["run.rrd", "not an MCAP file"]


def _record_onto_an_image(f: Path) -> tuple[list[str], list[str]]:
    return ["record", "--source", _clip(f), "--out", str(_image(f))], ["--out", "frame.png", "not an MCAP file"]


def _depth_onto_an_image(f: Path) -> tuple[list[str], list[str]]:
    other = _image(f, "other.png")
    return ["depth", str(_image(f)), "--out", str(other)], ["--out", "other.png", "not a NumPy .npy file"]


def _depth_figure_onto_notes(f: Path) -> tuple[list[str], list[str]]:
    notes = _foreign(f, "fig.png")  # text saved under an image's name
    return (["depth", str(_image(f)), "--out", str(f / "d.npy"), "--figure", str(notes)],
            ["--figure", "fig.png", "not an image or figure", "--force"])


def _recover_onto_notes(f: Path) -> tuple[list[str], list[str]]:
    return ["recover", str(_recording(f)), "--out", str(_foreign(f, "notes.txt"))], ["--out", "not an MCAP file"]


#: A .rrd segment every 0.12 s of media: the 6-frame clip at 20 fps (0.3 s) writes run.rrd, run.001.rrd, run.002.rrd.
SEGMENTS = "[sinks]\nrrd_segment_minutes = 0.002\n"


# D21: a later .rrd segment's name (run.002.rrd) holds a file of another kind.
def _rrd_segment_onto_notes(f: Path) -> tuple[list[str], list[str]]:
    _foreign(f, "run.002.rrd")
    return (["--source", _clip(f), "--config", str(_toml(f, SEGMENTS)), "--rrd", str(f / "run.rrd")],
            ["--rrd segment", "run.002.rrd", "not a Rerun .rrd file", "--force"])


# D22: another output (or a link to one) takes a name the later .rrd segments may take.
def _mcap_named_like_a_segment(f: Path) -> tuple[list[str], list[str]]:
    return (["--source", _clip(f), "--rrd", str(f / "run.rrd"), "--mcap", str(f / "run.001.rrd")],
            ["--mcap", "run.001.rrd", "later .rrd segment 1 of --rrd"])


def _stats_linked_to_a_segment_name(f: Path) -> tuple[list[str], list[str]]:
    (f / "stats.json").symlink_to(f / "run.012.rrd")  # dangling: run.012.rrd does not exist yet
    return (["--source", _clip(f), "--rrd", str(f / "run.rrd"), "--stats-json", str(f / "stats.json")],
            ["--stats-json", "stats.json", "later .rrd segment 12"])


def _clip(folder: Path) -> str:
    return str(folder / "clip.avi")


# D1: an output flag pointed at an input.
def _mcap_is_source(f: Path) -> tuple[list[str], list[str]]:
    return ["--source", _clip(f), "--mcap", _clip(f)], ["--mcap", "same file as --source"]


def _rrd_is_source(f: Path) -> tuple[list[str], list[str]]:
    return ["--source", _clip(f), "--rrd", _clip(f)], ["--rrd", "same file as --source"]


def _stats_is_source(f: Path) -> tuple[list[str], list[str]]:
    return ["--source", _clip(f), "--stats-json", _clip(f)], ["--stats-json", "same file as --source"]


def _mcap_symlink_to_source(f: Path) -> tuple[list[str], list[str]]:
    (f / "link.mcap").symlink_to(f / "clip.avi")
    return ["--source", _clip(f), "--mcap", str(f / "link.mcap")], ["link.mcap", "same file as --source"]


def _mcap_hard_link_of_source(f: Path) -> tuple[list[str], list[str]]:
    os.link(f / "clip.avi", f / "hard.mcap")
    return ["--source", _clip(f), "--mcap", str(f / "hard.mcap")], ["hard.mcap", "same file as --source"]


def _replay_onto_itself(f: Path) -> tuple[list[str], list[str]]:
    rec = _recording(f)
    return ["--source", str(rec), "--mcap", str(rec)], ["--mcap", "same file as --source"]


def _stats_is_config(f: Path) -> tuple[list[str], list[str]]:
    config = _toml(f, "[pipeline]\nmax_frames = 2\n")
    return ["--source", _clip(f), "--config", str(config), "--stats-json", str(config)], ["same file as --config"]




# D2: two outputs on one file.
def _mcap_and_rrd_one_new_file(f: Path) -> tuple[list[str], list[str]]:
    return ["--source", _clip(f), "--mcap", str(f / "x"), "--rrd", str(f / "x")], ["--rrd", "same file as --mcap"]


def _mcap_and_stats_one_file(f: Path) -> tuple[list[str], list[str]]:
    out = _previous(f)
    return ["--source", _clip(f), "--mcap", str(out), "--stats-json", str(out)], ["--stats-json",
                                                                                   "same file as --mcap"]


def _rrd_hard_link_of_mcap(f: Path) -> tuple[list[str], list[str]]:
    out = _previous(f)
    os.link(out, f / "out.rrd")
    return ["--source", _clip(f), "--mcap", str(out), "--rrd", str(f / "out.rrd")], ["same file as --mcap"]


def _rrd_is_the_mcap_part(f: Path) -> tuple[list[str], list[str]]:
    return ["--source", _clip(f), "--mcap", str(f / "a.mcap"), "--rrd", str(f / "a.mcap.part")], ["same file"]


# D3: depth onto its image.
def _depth_out_is_image(f: Path) -> tuple[list[str], list[str]]:
    image = _image(f)
    return ["depth", str(image), "--out", str(image)], ["--out", "same file as IMAGE"]


def _depth_figure_is_image(f: Path) -> tuple[list[str], list[str]]:
    image = _image(f)
    return ["depth", str(image), "--out", str(f / "d.npy"), "--figure", str(image)], ["--figure", "same file"]


def _depth_out_is_figure(f: Path) -> tuple[list[str], list[str]]:
    image = _image(f)
    return ["depth", str(image), "--out", str(f / "d.png"), "--figure", str(f / "d.png")], ["--figure", "same file"]


# D4: recover onto a hard link of its input.
def _recover_onto_hard_link(f: Path) -> tuple[list[str], list[str]]:
    rec = _recording(f)
    cut = f / "cut.mcap"
    cut.write_bytes(rec.read_bytes()[:3000])
    rec.unlink()
    os.link(cut, f / "fixed.mcap")
    return ["recover", str(cut), "--out", str(f / "fixed.mcap")], ["same file as RECORDING"]


def _record_onto_its_source(f: Path) -> tuple[list[str], list[str]]:
    return ["record", "--source", _clip(f), "--out", _clip(f)], ["same file as --source"]


# D19: a failed start keeps the previous output.
def _tiny_image_keeps_previous(f: Path) -> tuple[list[str], list[str]]:
    image = f / "tiny.png"
    assert cv2.imwrite(str(image), np.full((4, 4, 3), 128, np.uint8))
    return ["--source", str(image), "--mcap", str(_previous(f))], ["8"]


def _bad_connect_port(f: Path) -> tuple[list[str], list[str]]:
    return (["--source", _clip(f), "--mcap", str(_previous(f)), "--connect", "rerun+http://127.0.0.1:99999/proxy"],
            ["--connect", "Port out of range"])


def _fifo_source(f: Path) -> tuple[list[str], list[str]]:
    os.mkfifo(f / "pipe.avi")
    return ["--source", str(f / "pipe.avi"), "--mcap", str(_previous(f))], ["pipe", "not supported"]


def _source_missing_keeps_previous(f: Path) -> tuple[list[str], list[str]]:
    return ["--source", str(f / "gone.avi"), "--mcap", str(_previous(f)), "--rrd", str(_previous(f, "out.rrd")),
            "--stats-json", str(_previous(f, "s.json"))], ["does not exist"]


def _empty_mcap_path(f: Path) -> tuple[list[str], list[str]]:
    return ["--source", _clip(f), "--mcap", ""], ["--mcap is empty"]


def _stale_part(f: Path) -> tuple[list[str], list[str]]:
    (f / "out.mcap.part").write_bytes(b"frames of a killed run")
    return ["--source", _clip(f), "--mcap", str(_previous(f))], ["out.mcap.part", "interrupted run"]


# D5: names and paths over the file system's limits.
def _long(flag: str) -> Case:
    def case(f: Path) -> tuple[list[str], list[str]]:
        path = str(f / (LONG_NAME + ".mcap"))
        args = {"--source": ["--source", path], "--mcap": ["--source", _clip(f), "--mcap", path],
                "--rrd": ["--source", _clip(f), "--rrd", path],
                "--stats-json": ["--source", _clip(f), "--stats-json", path],
                "--config": ["--source", _clip(f), "--config", path],
                "depth": ["depth", path, "--out", str(f / "d.npy")],
                "depth --out": ["depth", str(_image(f)), "--out", path],
                "inspect": ["inspect", path], "record": ["record", "--source", path, "--out", str(f / "r.mcap")],
                "record --out": ["record", "--source", _clip(f), "--out", path],
                "recover --out": ["recover", str(_recording(f)), "--out", path]}[flag]
        return args, ["305 bytes", "255-byte limit"]
    return case


def _long_path(f: Path) -> tuple[list[str], list[str]]:
    path = "/".join([str(f), *(["d" * 200] * 25), "x.mcap"])
    return ["--source", _clip(f), "--mcap", path], ["4095-byte path limit"]


# D6: a path whose bytes are not UTF-8 (OpenCV would get it mangled).
def _non_utf8_source(f: Path) -> tuple[list[str], list[str]]:
    name = os.fsdecode(bytes(f) + b"/clip\xff.avi")
    os.link(f / "clip.avi", name)
    return ["--source", name], ["not a valid UTF-8 path"]


# D7 / D8: images whose size is over the cap.
def _header_claims_huge(command_name: str) -> Case:
    def case(f: Path) -> tuple[list[str], list[str]]:
        image = _png_header_only(f / "bomb.png", 100_000, 100_000)
        args = {"run": ["--source", str(image)], "record": ["record", "--source", str(image), "--out",
                                                             str(f / "r.mcap")],
                "depth": ["depth", str(image), "--out", str(f / "d.npy")]}[command_name]
        return args, ["100000 x 100000", "64 MP"]
    return case


def _valid_30000_png(f: Path) -> tuple[list[str], list[str]]:
    image = _big_valid_png(f / "huge.png", 30_000)
    return ["--source", str(image), "--mcap", str(_previous(f))], ["30000 x 30000", "64 MP"]


# D9 - D13: numbers out of bounds.
def _work_size(text: str) -> Case:
    def case(f: Path) -> tuple[list[str], list[str]]:
        return ["--source", _clip(f), "--work-size", text], ["work_size", "cap"]
    return case


def _config_case(text: str, *quoted: str) -> Case:
    def case(f: Path) -> tuple[list[str], list[str]]:
        return ["--source", _clip(f), "--config", str(_toml(f, text)), "--mcap", str(_previous(f))], list(quoted)
    return case


def _regress_nested(f: Path) -> tuple[list[str], list[str]]:
    config = _toml(f, "x = " + "[" * 100_000 + "]" * 100_000 + "\n")
    return ["regress", "--recordings", str(f), "--config", str(config)], ["nests", "deep"]


def _bind_not_an_address(f: Path) -> tuple[list[str], list[str]]:
    return ["--source", _clip(f), "--serve", "--bind", "999.1.1.1"], ["--bind '999.1.1.1' is not an IP address"]


def _negative_work_size(f: Path) -> tuple[list[str], list[str]]:
    return ["--source", _clip(f), "--work-size", "-320x240"], ["work_size", "(-320, 240)"]


def _hfov_tiny(f: Path) -> tuple[list[str], list[str]]:
    return ["--source", _clip(f), "--hfov", "1e-300"], ["hfov_deg must be in [1, 179)"]


def _recover_into_a_pipe_in_process(f: Path) -> tuple[list[str], list[str]]:
    os.mkfifo(f / "out.pipe")
    return ["recover", str(_recording(f)), "--out", str(f / "out.pipe")], ["not a regular file"]


def _figure_unknown_format(f: Path) -> tuple[list[str], list[str]]:
    image = _image(f)
    return ["depth", str(image), "--out", str(f / "d.npy"), "--figure", str(f / "fig.xyz")], ["--figure", ".png"]


CASES: dict[str, Case] = {
    "D1 --mcap is the source": _mcap_is_source,
    "D1 --rrd is the source": _rrd_is_source,
    "D1 --stats-json is the source": _stats_is_source,
    "D1 --mcap is a symlink to the source": _mcap_symlink_to_source,
    "D1 --mcap is a hard link of the source": _mcap_hard_link_of_source,
    "D1 replay rec.mcap with --mcap rec.mcap": _replay_onto_itself,
    "D1 --stats-json is the --config file": _stats_is_config,
    "D2 --mcap X --rrd X": _mcap_and_rrd_one_new_file,
    "D2 --mcap X --stats-json X": _mcap_and_stats_one_file,
    "D2 --rrd is a hard link of --mcap": _rrd_hard_link_of_mcap,
    "D2 --rrd is the X.part of --mcap X": _rrd_is_the_mcap_part,
    "D3 depth IMG --out IMG": _depth_out_is_image,
    "D3 depth IMG --figure IMG": _depth_figure_is_image,
    "D3 depth --out X --figure X": _depth_out_is_figure,
    "D4 recover onto a hard link of the input": _recover_onto_hard_link,
    "D1 record --out is the source": _record_onto_its_source,
    "D19 image too small keeps the previous output": _tiny_image_keeps_previous,
    "D19 bad --connect port keeps the previous output": _bad_connect_port,
    "D19 FIFO source keeps the previous output": _fifo_source,
    "D19 missing source keeps all three previous outputs": _source_missing_keeps_previous,
    "D20 --mcap onto another video": _mcap_onto_another_video,
    "D20 --rrd onto a text file": _rrd_onto_notes,
    "D20 --stats-json onto a CSV": _stats_onto_csv,
    "D20 --mcap a symlink to a text file": _mcap_symlink_to_notes,
    "D20 --mcap onto an .rrd": _mcap_onto_rrd,
    "D20 record --out onto an image": _record_onto_an_image,
    "D20 recover --out onto a text file": _recover_onto_notes,
    "D20 depth --out onto an image": _depth_onto_an_image,
    "D20 depth --figure onto a text file": _depth_figure_onto_notes,
    "D21 a later .rrd segment onto a text file": _rrd_segment_onto_notes,
    "D22 --mcap named like a later .rrd segment": _mcap_named_like_a_segment,
    "D22 --stats-json a link to a later .rrd segment's name": _stats_linked_to_a_segment_name,
    "--mcap ''": _empty_mcap_path,
    "leftover X.part of a killed run": _stale_part,
    **{f"D5 {flag} name over 255 bytes": _long(flag) for flag in (
        "--source", "--mcap", "--rrd", "--stats-json", "--config", "depth", "depth --out", "inspect", "record",
        "record --out", "recover --out")},
    "D5 path over 4096 bytes": _long_path,
    "D6 --source not UTF-8": _non_utf8_source,
    "D7 header claims 100000x100000 (run)": _header_claims_huge("run"),
    "D7 header claims 100000x100000 (record)": _header_claims_huge("record"),
    "D7 header claims 100000x100000 (depth)": _header_claims_huge("depth"),
    "D8 valid 30000x30000 PNG": _valid_30000_png,
    "D9 --work-size 100000x100000": _work_size("100000x100000"),
    "D9 --work-size 20000x20000": _work_size("20000x20000"),
    "D10 nested arrays": _config_case("x = " + "[" * 100_000 + "]" * 100_000 + "\n", "nests", "deep"),
    "D10 nested inline tables": _config_case("x = " + "{a = " * 100_000 + "1" + "}" * 100_000 + "\n", "nests"),
    "D10 nested TOML in regress": _regress_nested,
    # The window is a fraction of the focal length now (highlight_window_f, at most 1): a pixel count is
    # an unknown key, and a huge fraction is out of range.
    "D11 huge highlight_window_f": _config_case("[sfs.preprocess]\nhighlight_window_f = 9223372036854775807\n",
                                                "highlight_window_f", "(0, 1]"),
    "D11 huge work_size": _config_case("[sfs]\nwork_size = [9223372036854775807, 240]\n", "work_size", "cap"),
    "D12 highlight_window = 100001 (the old pixel key)": _config_case(
        "[sfs.preprocess]\nhighlight_window = 100001\n", "highlight_window"),
    "D12 highlight_window_f = inf": _config_case("[sfs.preprocess]\nhighlight_window_f = inf\n",
                                                 "highlight_window_f"),
    "D13 process_noise = inf": _config_case("[nav]\nprocess_noise = inf\n", "process_noise", "finite"),
    "D13 measurement_noise = inf": _config_case("[nav]\nmeasurement_noise = inf\n", "measurement_noise", "finite"),
    "D13 gate_chi2 = -inf": _config_case("[nav]\ngate_chi2 = -inf\n", "gate_chi2"),
    "--bind 999.1.1.1": _bind_not_an_address,
    "--work-size -320x240": _negative_work_size,
    "--hfov 1e-300": _hfov_tiny,
    "D18 recover --out a pipe": _recover_into_a_pipe_in_process,
    "depth --figure fig.xyz": _figure_unknown_format,
}
#: Also run as a real process: the segfault, the traceback and the pipe cases in particular.
IN_A_PROCESS = ("D6 --source not UTF-8", "D1 --mcap is the source", "D20 --mcap onto another video",
                "D7 header claims 100000x100000 (run)",
                "D10 nested arrays", "D5 --source name over 255 bytes", "D19 image too small keeps the previous output")


@pytest.fixture
def folder(make_clip, tmp_path: Path) -> Path:
    make_clip(frames=6, size=(160, 120), fps=20.0)  # tmp_path / clip.avi
    return tmp_path


@pytest.mark.parametrize("case", CASES)
def test_refused_in_one_line_with_every_file_unchanged(case: str, folder: Path, capfd: pytest.CaptureFixture[str],
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(folder)  # a default .rrd, if one were chosen, would land here (and show in the snapshot)
    args, quoted = CASES[case](folder)
    before = snapshot(folder)
    capfd.readouterr()
    status = main([*args, *RUN] if args[0].startswith("--") else args)
    out, err = capfd.readouterr()
    assert status == EXIT_ERROR, err
    assert out == ""
    assert_one_error_line(_same_prefix(err), *quoted, ignore=IGNORE)
    assert snapshot(folder) == before


@pytest.mark.parametrize("case", IN_A_PROCESS)
def test_refused_in_a_real_process(case: str, folder: Path) -> None:
    args, quoted = CASES[case](folder)
    before = snapshot(folder)
    result = run_cli(*args, *RUN, env={"LC_ALL": "C", "PYTHONUTF8": "0", "PYTHONCOERCECLOCALE": "0"})
    assert result.returncode == EXIT_ERROR, result.stderr
    assert_one_error_line(_same_prefix(result.stderr), *quoted)
    assert snapshot(folder) == before


def test_cwd_proc_without_a_display_names_the_folder_and_the_fix(folder: Path) -> None:
    # D19: the .rrd chosen for want of a display, in an unwritable cwd, used to say "free disk space".
    before = snapshot(folder)
    result = subprocess.run(command("--source", _clip(folder), "--mcap", str(_previous(folder)), "--pace", "asap"),
                            cwd="/proc", env=child_env(), capture_output=True, text=True, timeout=60)
    assert result.returncode == EXIT_ERROR
    assert_one_error_line(result.stderr, "'/proc', which is not writable", "--rrd PATH", "--headless")
    before["out.mcap"] = hashlib.sha256(_previous(folder).read_bytes()).hexdigest()
    assert snapshot(folder) == before


def test_non_ascii_path_runs_under_the_c_locale(folder: Path) -> None:
    # D6: under LC_ALL=C the name arrives as undecodable bytes; decoded as UTF-8 it is the file on disk.
    name = folder / "clip-é.avi"
    os.link(folder / "clip.avi", name)
    result = run_cli("--source", str(name), "--mcap", str(folder / "é.mcap"), *RUN,
                     env={"LC_ALL": "C", "PYTHONUTF8": "0", "PYTHONCOERCECLOCALE": "0"})
    assert result.returncode == 0, result.stderr
    assert topic_counts(folder / "é.mcap")[TOPIC_IMAGE] == 6


def test_recover_into_a_pipe_is_one_line(folder: Path) -> None:
    # D18: `oralstream recover X --out /dev/stdout | ...`: the library writer seeks, a pipe cannot.
    rec = _recording(folder)
    before = snapshot(folder)
    process = subprocess.run(command("recover", str(rec), "--out", "/dev/stdout"), cwd=REPO, env=child_env(),
                             capture_output=True, text=True, timeout=60)
    assert process.returncode == EXIT_ERROR
    assert_one_error_line(process.stderr, "/dev/stdout", "not a regular file")
    assert snapshot(folder) == before


def test_header_sizes_match_the_encoded_images(tmp_path: Path) -> None:
    image = endoscope_frame(0, (64, 48))
    for suffix in (".png", ".jpg", ".bmp", ".tif"):
        path = tmp_path / f"frame{suffix}"
        assert cv2.imwrite(str(path), image)
        assert header_size(path.read_bytes()) == (64, 48), suffix
    assert header_size(_png_header_only(tmp_path / "bomb.png", 100_000, 7).read_bytes()) == (100_000, 7)
    assert header_size(b"not an image") is None
    assert 8000 * 8000 <= MAX_IMAGE_PIXELS < 8001 * 8001  # "64 MP", as the messages say


def test_a_bad_image_inside_a_folder_is_skipped_with_its_name(folder: Path, capfd: pytest.CaptureFixture[str]) -> None:
    frames = folder / "frames"
    frames.mkdir()
    for index in range(4):
        assert cv2.imwrite(str(frames / f"f{index}.png"), endoscope_frame(index, (160, 120)))
    _png_header_only(frames / "f2.png", 100_000, 100_000)
    out = folder / "run.mcap"
    assert main(["--source", str(frames), "--mcap", str(out), "--headless", "--pace", "asap"]) == 0
    err = capfd.readouterr().err
    assert re.search(r"skipping '.*f2\.png': its header says 100000 x 100000 pixels", err), err
    assert topic_counts(out)[TOPIC_IMAGE] == 3


def test_a_video_that_stops_decoding_says_at_which_frame(make_clip, tmp_path: Path,
                                                         capfd: pytest.CaptureFixture[str]) -> None:
    whole = make_clip(frames=40, size=(160, 120), fps=20.0).read_bytes()
    cut = tmp_path / "cut.avi"
    cut.write_bytes(whole[: len(whole) // 2])
    assert main(["--source", str(cut), "--headless", "--pace", "asap", "--mcap", str(tmp_path / "r.mcap")]) == 0
    err = capfd.readouterr().err
    match = re.search(r"stopped decoding at frame (\d+) of the 40 its container lists", err)
    assert match, err
    assert int(match.group(1)) == topic_counts(tmp_path / "r.mcap")[TOPIC_IMAGE]


def test_a_utf8_bom_and_upper_case_full_are_accepted(folder: Path) -> None:
    config = folder / "bom.toml"
    config.write_bytes(b"\xef\xbb\xbf[pipeline]\nmax_frames = 2\n")
    out = folder / "run.mcap"
    assert main(["--source", _clip(folder), "--config", str(config), "--work-size", "FULL", "--mcap", str(out),
                 *RUN]) == 0
    assert topic_counts(out)[TOPIC_IMAGE] == 2


def test_an_existing_output_is_replaced_only_by_a_complete_file(folder: Path) -> None:
    # The documented choice: no --force; the previous file is replaced at the end, whole.
    out = _previous(folder)
    assert main(["--source", _clip(folder), "--mcap", str(out), *RUN]) == 0
    assert inspect_mcap(out).complete and topic_counts(out)[TOPIC_IMAGE] == 6
    assert not list(folder.glob("*.part"))


def test_previous_outputs_of_their_own_format_and_empty_files_are_replaced_without_force(folder: Path) -> None:
    mcap, rrd, stats = _previous(folder), _previous(folder, "out.rrd"), _previous(folder, "s.json")
    empty = _foreign(folder, "empty.mcap", b"")
    assert main(["--source", _clip(folder), "--mcap", str(mcap), "--rrd", str(rrd), "--stats-json", str(stats),
                 *RUN]) == 0
    assert main(["--source", _clip(folder), "--mcap", str(empty), *RUN]) == 0
    assert inspect_mcap(mcap).complete and inspect_mcap(empty).complete
    assert rrd.read_bytes().startswith(b"RRF") and b"survive" not in rrd.read_bytes()
    assert json.loads(stats.read_text(encoding="utf-8"))["frames"] == 6


@pytest.mark.parametrize("how", ["run", "record", "recover"])
def test_force_replaces_a_file_of_another_kind(folder: Path, how: str) -> None:
    notes = _foreign(folder, "notes.txt")
    args = {"run": ["--source", _clip(folder), "--mcap", str(notes), *RUN],
            "record": ["record", "--source", _clip(folder), "--out", str(notes)],
            "recover": ["recover", str(_recording(folder)), "--out", str(notes)]}[how]
    assert main(args) == EXIT_ERROR
    assert notes.read_bytes() == b"the user's own notes, not an output\n"
    assert main([*args, "--force"]) == 0
    assert inspect_mcap(notes).complete and not list(folder.glob("*.part"))


def test_later_rrd_segments_replace_an_earlier_runs_and_remove_those_beyond(folder: Path,
                                                                            capfd: pytest.CaptureFixture[str]) -> None:
    # An earlier, longer run under the same name left five later segments; this run writes two.
    settings = _toml(folder, SEGMENTS)
    earlier = [_previous(folder, f"run.{k:03d}.rrd") for k in range(1, 6)]
    capfd.readouterr()
    assert main(["--source", _clip(folder), "--config", str(settings), "--rrd", str(folder / "run.rrd"),
                 "--headless", "--pace", "asap"]) == 0
    err = capfd.readouterr().err
    assert "5 later segment file(s) of an earlier run" in err, err
    segments = sorted(p.name for p in folder.glob("run*.rrd"))
    assert segments == ["run.001.rrd", "run.002.rrd", "run.rrd"], segments
    for name in segments:
        data = (folder / name).read_bytes()
        assert data.startswith(b"RRF") and b"survive" not in data  # this run's, not the earlier run's
    assert not earlier[2].exists() and not list(folder.glob("*.part"))


def test_force_replaces_a_later_rrd_segment_of_another_kind(folder: Path) -> None:
    args, _ = _rrd_segment_onto_notes(folder)
    assert main([*args, *RUN]) == EXIT_ERROR
    assert main([*args, *RUN, "--force"]) == 0
    assert (folder / "run.002.rrd").read_bytes().startswith(b"RRF")


def test_force_can_be_set_in_the_settings_file(folder: Path) -> None:
    notes = _foreign(folder, "notes.txt")
    settings = _toml(folder, "[sinks]\nforce = true\n")
    assert main(["--source", _clip(folder), "--config", str(settings), "--mcap", str(notes), *RUN]) == 0
    assert inspect_mcap(notes).complete


def test_a_symlinked_output_keeps_its_link_and_replaces_its_target(folder: Path) -> None:
    target = _previous(folder, "real.mcap")
    (folder / "link.mcap").symlink_to(target)
    assert main(["--source", _clip(folder), "--mcap", str(folder / "link.mcap"), *RUN]) == 0
    assert (folder / "link.mcap").is_symlink() and inspect_mcap(target).complete


def test_replaying_x_part_into_x_leaves_the_part_untouched(folder: Path) -> None:
    part = _recording(folder).rename(folder / "run.mcap.part")
    before = part.read_bytes()
    assert main(["--source", str(part), "--mcap", str(folder / "run.mcap"), *RUN]) == 0
    assert part.read_bytes() == before and topic_counts(folder / "run.mcap")[TOPIC_IMAGE] == 4


def test_null_device_outputs_are_written_directly(folder: Path) -> None:
    assert main(["--source", _clip(folder), "--mcap", os.devnull, "--stats-json", os.devnull, *RUN]) == 0


# ---- real processes: concurrent runs and signals -------------------------------------------

@pytest.fixture
def long_clip(make_clip) -> Path:
    return make_clip(frames=300, size=(160, 120), fps=20.0, name="long.avi")


def test_a_second_run_on_the_same_output_is_refused_naming_the_first(long_clip: Path, tmp_path: Path,
                                                                     capfd: pytest.CaptureFixture[str]) -> None:
    # D14: both used to "write"; one run's frames were lost.
    out, stats = tmp_path / "run.mcap", tmp_path / "stats.json"
    child = Child(["--source", str(long_clip), "--headless", "--mcap", str(out), "--stats-json", str(stats)])
    try:
        child.wait_for_frames(5)
        capfd.readouterr()
        assert main(["--source", str(long_clip), "--mcap", str(out), *RUN]) == EXIT_ERROR
        assert_one_error_line(capfd.readouterr().err, "being written by another run",
                              f"pid {child.process.pid}")
        child.signal(signal.SIGTERM)
        assert child.wait(timeout=30) == 143
    finally:
        child.kill()
    frames = int(re.search(r"oralstream: (\d+) frames from", child.stderr).group(1))
    assert inspect_mcap(out).complete and topic_counts(out)[TOPIC_IMAGE] == frames


@pytest.mark.parametrize(("signum", "status"), [(signal.SIGHUP, 129), (signal.SIGQUIT, 131)],
                         ids=["SIGHUP", "SIGQUIT"])
def test_sighup_and_sigquit_finalize_like_sigterm(signum: int, status: int, long_clip: Path,
                                                  tmp_path: Path) -> None:
    # D15: a closed terminal or SSH session used to kill the run unfinalized, with no stats.
    out, rrd, stats = tmp_path / "run.mcap", tmp_path / "run.rrd", tmp_path / "stats.json"
    child = Child(["--source", str(long_clip), "--headless", "--mcap", str(out), "--rrd", str(rrd),
                   "--stats-json", str(stats)])
    try:
        child.wait_for_frames(10)
        child.signal(signum)
        assert child.wait(timeout=30) == status
    finally:
        child.kill()
    assert "Traceback" not in child.stderr
    frames = int(re.search(r"oralstream: (\d+) frames from", child.stderr).group(1))
    assert inspect_mcap(out).complete and topic_counts(out)[TOPIC_IMAGE] == frames
    assert stats.exists() and rrd.stat().st_size > 0
    assert not list(tmp_path.glob("*.part"))


def test_a_double_sigterm_mid_run_exits_143_with_the_summary_and_the_stats(long_clip: Path, tmp_path: Path) -> None:
    # D16: the second SIGTERM used to cut the stop short: exit 130, no summary, no stats.
    out, stats = tmp_path / "run.mcap", tmp_path / "stats.json"
    child = Child(["--source", str(long_clip), "--headless", "--mcap", str(out), "--stats-json", str(stats)])
    try:
        child.wait_for_frames(10)
        child.signal(signal.SIGTERM)
        time.sleep(0.05)
        child.signal(signal.SIGTERM)
        assert child.wait(timeout=30) == 143
    finally:
        child.kill()
    assert "frames from" in child.stderr and "(SIGTERM)" in child.stderr
    assert stats.exists() and inspect_mcap(out).complete


def test_two_sigterms_during_start_up_leave_valid_files(long_clip: Path, tmp_path: Path) -> None:
    # D16: between opening the outputs and the first frame they used to leave a 0-byte MCAP.
    out = _previous(tmp_path)
    previous = out.read_bytes()
    child = Child(["--source", str(long_clip), "--headless", "--mcap", str(out)])
    try:
        part = tmp_path / "run.mcap.part"
        deadline = time.monotonic() + 30
        while not (tmp_path / "out.mcap.part").exists() and time.monotonic() < deadline:
            time.sleep(0.005)
        child.signal(signal.SIGTERM)
        time.sleep(0.05)
        child.signal(signal.SIGTERM)
        assert child.wait(timeout=30) == 143
    finally:
        child.kill()
    assert "Traceback" not in child.stderr
    # Either the run stopped before its first frame (the previous file untouched) or it
    # finalized what it had: never an empty or cut file.
    assert out.read_bytes() == previous or inspect_mcap(out).complete
    assert not part.exists() and not (tmp_path / "out.mcap.part").exists()


def _wait_for_numpy(process: subprocess.Popen[str], timeout_s: float = 30.0) -> None:
    """Wait until ``process`` has mapped NumPy's core library: it is past CPython's own start-up."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and process.poll() is None:
        try:
            if "_multiarray_umath" in Path(f"/proc/{process.pid}/maps").read_text():
                return
        except OSError:
            pass
        time.sleep(0.002)
    raise AssertionError("the run never loaded NumPy")


@pytest.mark.parametrize("delay_s", [0.0, 0.25])
def test_sigint_during_the_imports_is_one_line(tmp_path: Path, long_clip: Path, delay_s: float) -> None:
    # D17: a Ctrl-C in the first second (OpenCV and NumPy loading) used to print a traceback.
    # Where the signal lands depends on the machine's speed: during the imports it is the one
    # line "interrupted"; once the run has started it is the clean stop's summary.  Both exit 130
    # without a traceback.  The signal is sent once NumPy is loading (and 0.25 s later), not after a
    # fixed delay: on a loaded machine 0.15 s could still be in CPython's own start-up
    # ("init_import_site", the site packages), which no program can handle.
    process = subprocess.Popen(command("--source", str(long_clip), "--headless"), cwd=REPO, env=child_env(),
                               stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                               text=True)
    _wait_for_numpy(process)
    time.sleep(delay_s)
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=30)
    assert process.returncode == 130, err
    assert "Traceback" not in err
    assert err.strip() == "oralstream: interrupted" or "(SIGINT)" in err, err


def test_a_killed_run_keeps_the_previous_file_and_its_part_blocks_a_rerun(long_clip: Path, tmp_path: Path,
                                                                           capfd: pytest.CaptureFixture[str]) -> None:
    out = _previous(tmp_path)
    before = out.read_bytes()
    child = Child(["--source", str(long_clip), "--headless", "--mcap", str(out)])
    child.wait_for_frames(50)  # 2.5 s of media: two chunks on disk
    child.kill()
    assert out.read_bytes() == before
    part = tmp_path / "out.mcap.part"
    assert inspect_mcap(part).message_count > 0  # what the killed run wrote, for `oralstream recover`
    capfd.readouterr()
    assert main(["--source", str(long_clip), "--mcap", str(out), *RUN]) == EXIT_ERROR
    assert_one_error_line(capfd.readouterr().err, "interrupted run", "recover")
    assert out.read_bytes() == before
    # The rescue the message suggests, onto the name the run was for.
    kept = inspect_mcap(part).message_count
    assert main(["recover", str(part), "--out", str(out)]) == 0
    assert inspect_mcap(out).complete and 0 < inspect_mcap(out).message_count <= kept


def test_image_decode_never_sees_more_than_the_cap(tmp_path: Path) -> None:
    # The cap also holds for a real image just over it, without decoding it.
    side = int(np.sqrt(MAX_IMAGE_PIXELS)) + 1
    image = _png_header_only(tmp_path / "over.png", side, side)
    assert main(["depth", str(image), "--out", str(tmp_path / "d.npy")]) == EXIT_ERROR


@pytest.mark.parametrize("command_out", [False, True])
def test_a_closed_stderr_pipe_silences_the_console_and_the_run_finishes_its_files(
        long_clip: Path, tmp_path: Path, command_out: bool) -> None:
    # `oralstream ... 2>&1 | head -1`, or a `tee` that is closed: the reader of stderr goes away after
    # the first line.  Before, the next progress line's BrokenPipeError ended the run at frame 1 with
    # 141, its outputs left as X.part (which then blocked the next run) and the robot's link cut.
    out, rrd, stats = tmp_path / "run.mcap", tmp_path / "run.rrd", tmp_path / "stats.json"
    args = ["--source", str(long_clip), "--headless", "--pace", "asap", "--mcap", str(out), "--rrd", str(rrd),
            "--stats-json", str(stats)]
    receiver, frames, listening = None, [], None
    if command_out:
        import socket
        import threading

        receiver = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        receiver.bind(("127.0.0.1", 0))
        receiver.settimeout(0.5)
        args += ["--command-out", f"udp://127.0.0.1:{receiver.getsockname()[1]}"]

        def listen() -> None:  # as the robot's controller does, while the run goes on
            while True:
                try:
                    message = json.loads(receiver.recv(65536))
                except OSError:
                    if process.poll() is not None:
                        return
                    continue
                if message.get("frame") is not None:
                    frames.append(message["frame"])
                if message.get("final"):
                    return

        listening = threading.Thread(target=listen, daemon=True)
    process = subprocess.Popen(command(*args), cwd=REPO, env=child_env(), stdin=subprocess.DEVNULL,
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    if listening is not None:
        listening.start()
    try:
        assert process.stderr is not None
        first = process.stderr.readline()
        assert first.startswith(b"oralstream: "), first
        process.stderr.close()  # the reader goes away
        status = process.wait(timeout=120)
    finally:
        if process.poll() is None:
            process.kill()
    if listening is not None:
        listening.join(10.0)
        receiver.close()
    assert status == 0
    assert not list(tmp_path.glob("*.part"))
    assert inspect_mcap(out).complete and topic_counts(out)[TOPIC_IMAGE] == 300
    assert rrd.read_bytes().startswith(b"RRF")
    assert json.loads(stats.read_text(encoding="utf-8"))["frames"] == 300
    if receiver is not None:
        assert frames == list(range(300))  # the robot kept getting every frame's command


@pytest.mark.parametrize("closed", [(1,), (2,), (0, 1, 2)], ids=["stdout", "stderr", "all three"])
def test_a_run_started_without_standard_descriptors_writes_complete_files(closed: tuple[int, ...], tmp_path: Path,
                                                                          make_clip) -> None:
    # `oralstream ... >&- 2>&-` (a careless daemon or cron line).  Before: with stderr closed the
    # Rerun child died at start (the .rrd lost, exit 1); with stdout closed the SFS worker's shared
    # memory took descriptor 1 and the worker died, and the run ended in an AttributeError (exit 1).
    clip = make_clip(frames=12, size=(160, 120), fps=20.0)
    out, rrd, stats = tmp_path / "run.mcap", tmp_path / "run.rrd", tmp_path / "stats.json"
    log = tmp_path / "stderr.txt"

    def close_them() -> None:
        for fd in closed:
            os.close(fd)

    with log.open("wb") as err:
        status = subprocess.run(command("--source", str(clip), "--headless", "--pace", "asap", "--mcap", str(out),
                                        "--rrd", str(rrd), "--stats-json", str(stats)),
                                cwd=REPO, env=child_env(), stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                stderr=err, preexec_fn=close_them, timeout=120).returncode
    assert status == 0, log.read_bytes()
    report = json.loads(stats.read_text(encoding="utf-8"))
    assert report["frames"] == 12
    assert {name: sink["written"] for name, sink in report["sinks"].items()} == {"mcap": 12, "rerun": 12}
    assert inspect_mcap(out).complete and topic_counts(out)[TOPIC_IMAGE] == 12
    assert rrd.read_bytes().startswith(b"RRF") and not list(tmp_path.glob("*.part"))
    if 2 not in closed:
        assert "worker process ended" not in log.read_text(encoding="utf-8")


@pytest.mark.parametrize("previous", ["png", "pdf"])
def test_a_figure_replaces_a_previous_image_or_figure_without_force(folder: Path, previous: str) -> None:
    # Any figure matplotlib writes may be replaced by another (an earlier run's, a PDF renamed .png).
    figure = folder / "fig.png"
    first = folder / f"first.{previous}"
    assert main(["depth", str(_image(folder)), "--out", str(folder / "d.npy"), "--figure", str(first)]) == 0
    figure.write_bytes(first.read_bytes())
    assert main(["depth", str(_image(folder)), "--out", str(folder / "d.npy"), "--figure", str(figure)]) == 0
    assert figure.read_bytes().startswith(b"\x89PNG")
    notes = _foreign(folder, "notes.png")
    assert main(["depth", str(_image(folder)), "--out", str(folder / "d.npy"), "--figure", str(notes),
                 "--force"]) == 0
    assert notes.read_bytes().startswith(b"\x89PNG")
