"""What a video file's first bytes say it is, and whether its container says it is cut short.

FFmpeg, under ``cv2.VideoCapture``, probes a file's content whatever its name, and it takes some
random bytes for a raw elementary stream or an odd format: 4 KiB of noise named ``corrupt.avi`` was
opened as a raw H.263 stream (FFmpeg's ``h263`` demuxer, "detected only with low score of 25,
misdetection possible"), 352 x 288 at 25 fps, and decoded to one black frame; 64 bytes of noise
named ``.mp4`` as CD+G karaoke graphics (``cdg``, score 2), 300 x 216 at 300 fps.  A recording from
an endoscope is in a container, and every container opens with its own signature, so a video file
is read only when its first bytes name one (:func:`sniff`); anything else is refused before FFmpeg
sees it.

Some containers also say how long the file must be (a RIFF chunk's size, an MP4 box's size, ASF's
File Size), are built of fixed-size packets (MPEG-TS) or of packets that give their length (an MPEG
program stream), or end in a known way (the size of an FLV file's last tag): a file shorter than
that, or ending otherwise, was cut, and its last decoded frame may come from a packet the cut left
incomplete (FFmpeg conceals the missing part: up to 95 grey levels off in the measurements of
round 16).  A transport or program stream cut exactly between two packets is not seen as cut.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path

#: Bytes read from the start of the file: enough for three 192-byte transport packets.
_HEAD_BYTES = 4096
#: MPEG transport stream packets: (size, offset of the sync byte): plain, Blu-ray's M2TS with a 4-byte
#: timecode before each, and DVB's with 16 bytes of error correction after each.
_TS_PACKETS = ((188, 0), (192, 4), (204, 0))
#: Top-level ISO-BMFF (MP4, MOV, 3GP) box types a file may start with.
_BMFF_FIRST_BOXES = frozenset({b"ftyp", b"moov", b"mdat", b"free", b"skip", b"wide", b"pnot", b"uuid", b"styp",
                               b"sidx", b"moof"})
#: The ASF header object's GUID, the first 16 bytes of an ASF (WMV) file.
_ASF_GUID = bytes.fromhex("3026b2758e66cf11a6d900aa0062ce6c")
#: ASF's File Properties object, whose File Size field (a little-endian QWORD at byte 40) is the file's length.
_ASF_FILE_PROPERTIES = bytes.fromhex("a1dcab8c47a9cf118ee400c00c205365")
#: The final bytes of an MPEG program stream parsed for a cut (FFmpeg's packs are 2 KiB).
_PS_TAIL_BYTES = 65536
_PS_CUT = "its last MPEG program stream packet runs past the end of the file"

#: The containers :func:`sniff` knows, as named in the error message.
KNOWN_CONTAINERS = ("AVI", "MP4/MOV", "Matroska/WebM", "MPEG-TS", "MPEG-PS", "Ogg", "FLV", "ASF/WMV",
                    "Motion JPEG")


@dataclass(frozen=True)
class Container:
    """What :func:`sniff` found.

    ``name`` is one of :data:`KNOWN_CONTAINERS`, or None when the first bytes name no video
    container.  ``cut`` says why the container shows the file to be cut short (``''`` when it does
    not, or cannot tell).
    """

    name: str | None
    cut: str = ""


def _ts_packets(head: bytes) -> int:
    """The transport packet size whose sync bytes (0x47) start ``head`` at every packet, or 0."""
    for packet, offset in _TS_PACKETS:
        starts = range(offset, min(len(head), offset + 3 * packet), packet)
        if len(starts) >= 2 and all(head[start] == 0x47 for start in starts):
            return packet
    return 0


def _bmff_cut(path: Path, size: int) -> str:
    """Why the top-level MP4 boxes need more bytes than the file has, or ''."""
    offset = 0
    with path.open("rb") as file:
        while offset + 8 <= size:
            file.seek(offset)
            header = file.read(16)
            box_size = struct.unpack(">I", header[:4])[0]
            if box_size == 1 and len(header) == 16:
                box_size = struct.unpack(">Q", header[8:16])[0]
            if box_size == 0:  # the last box, up to the end of the file
                return ""
            if box_size < 8:
                return ""  # not a box structure this check reads; leave it to FFmpeg
            if offset + box_size > size:
                return (f"its MP4 box {header[4:8].decode('latin-1')!r} at byte {offset} needs {box_size} bytes, "
                        f"the file has {size - offset} from there")
            offset += box_size
    return ""


def _tail(path: Path, size: int, count: int) -> bytes:
    """The last ``count`` bytes of the file (all of it when shorter)."""
    with path.open("rb") as file:
        file.seek(max(0, size - count))
        return file.read(count)


def _flv_cut(path: Path, size: int) -> str:
    """Why the last FLV tag is incomplete, or '': a file ends with the size of its last tag, which must fit."""
    last = struct.unpack(">I", _tail(path, size, 4))[0]
    start = size - 4 - last
    if last >= 11 and start >= 9:
        with path.open("rb") as file:
            file.seek(start)
            header = file.read(4)
        if header[0] in (8, 9, 18) and int.from_bytes(header[1:4], "big") == last - 11:
            return ""
    return "its last FLV tag is incomplete"


def _ps_cut(path: Path, size: int) -> str:
    """Why the last packs of an MPEG program stream run past its end, or ''.

    Parsed from the last pack header in the final 64 KiB: each pack header (MPEG-1: 12 bytes;
    MPEG-2: 14 plus its stuffing), system header and PES packet gives its own length, so a stream
    cut inside one ends before it does.  A stream cut between two packets is not seen.
    """
    tail = _tail(path, size, _PS_TAIL_BYTES)
    at = tail.rfind(b"\x00\x00\x01\xba")
    if at < 0:
        return ""
    while at + 4 <= len(tail):
        if tail[at:at + 3] != b"\x00\x00\x01":
            return ""  # not a structure this check reads; leave it to FFmpeg
        code = tail[at + 3]
        if code == 0xB9:  # the program end code
            return ""
        if code == 0xBA:
            if at + 5 > len(tail):
                return _PS_CUT
            if tail[at + 4] & 0xC0 == 0x40:  # MPEG-2: 14 bytes and up to 7 of stuffing
                length = 14 + (tail[at + 13] & 7 if at + 14 <= len(tail) else 0)
            else:
                length = 12
        elif code >= 0xBB:  # a system header or a PES packet: a 16-bit length follows the code
            if at + 6 > len(tail):
                return _PS_CUT
            length = 6 + int.from_bytes(tail[at + 4:at + 6], "big")
        else:
            return ""
        at += length
    return "" if at == len(tail) else _PS_CUT


def _asf_cut(head: bytes, size: int) -> str:
    """Why the ASF header's File Size is more than the file has, or ''."""
    at = head.find(_ASF_FILE_PROPERTIES)
    if at < 0 or at + 48 > len(head):
        return ""
    declared = struct.unpack("<Q", head[at + 40:at + 48])[0]
    return f"its ASF header says {declared} bytes, the file has {size}" if declared > size else ""


def sniff(path: Path) -> Container:
    """Name the container of the file at ``path`` from its first bytes, and say whether it is cut."""
    size = path.stat().st_size
    with path.open("rb") as file:
        head = file.read(_HEAD_BYTES)
    if head[:4] == b"RIFF" and head[8:12] == b"AVI ":
        riff = struct.unpack("<I", head[4:8])[0] + 8
        cut = f"its RIFF header says {riff} bytes, the file has {size}" if riff > size else ""
        return Container("AVI", cut)
    if head[4:8] in _BMFF_FIRST_BOXES:
        return Container("MP4/MOV", _bmff_cut(path, size))
    if head[:4] == b"\x1a\x45\xdf\xa3":
        return Container("Matroska/WebM")
    packet = _ts_packets(head)
    if packet:
        cut = f"its size, {size} bytes, is not a whole number of {packet}-byte packets" if size % packet else ""
        return Container("MPEG-TS", cut)
    if head[:4] in (b"\x00\x00\x01\xba", b"\x00\x00\x01\xb3"):  # a pack header, or an MPEG video sequence header
        return Container("MPEG-PS", _ps_cut(path, size) if head[3] == 0xBA else "")
    if head[:4] == b"OggS":
        return Container("Ogg")
    if head[:4] == b"FLV\x01":
        return Container("FLV", _flv_cut(path, size))
    if head[:16] == _ASF_GUID:
        return Container("ASF/WMV", _asf_cut(head, size))
    if head[:3] == b"\xff\xd8\xff":  # a raw Motion JPEG stream: JPEG files back to back
        return Container("Motion JPEG")
    return Container(None)
