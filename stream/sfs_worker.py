"""The SFS stage in a worker process, overlapped with navigation (``pipeline.sfs_worker``).

On one process the SFS stage and navigation take turns on the interpreter lock (a
navigation thread beside SFS gained nothing, :doc:`performance`), so the loop runs one
frame's depth after the other's command.  :class:`SFSWorkerStage` estimates the depth in a
child process (``python -m stream.sfs_worker``) instead: the loop hands it frame ``k + 1``
(:meth:`SFSWorkerStage.submit`) before it runs navigation and the sinks on frame ``k``, and
takes the depths back in the order the frames went in (:meth:`SFSWorkerStage.collect`).

It is the same computation: the child owns one :class:`~sfs.depth.DepthEstimator` and is
given every frame in order, so the field stop the estimator keeps between frames evolves as
it does in :class:`~stream.sfs_stage.SFSStage`, and the depth results are bit for bit the same
(``tests/stream/test_sfs_worker.py``).  Until the child is ready, frames are estimated in this
process, and the one whose field stop it keeps is replayed to the child before its first
(:meth:`SFSWorkerStage._hand_over`).

Transport: a shared memory file (``memfd``: no name to leak) holds a slot per frame in flight
for its image and one for its result (the working-size arrays of
:class:`~sfs.depth.DepthResult`, ~0.5 MB at 240x180); what does not fit goes through the pipe.
The requests and replies are :mod:`stream.wire` messages (JSON and raw buffers, no pickle) on
the child's stdin and stdout.  The child's stdin reaching EOF is its one stop signal, whether
the stage closes or this process dies (even by SIGKILL); its process group is its own, so a
Ctrl-C at the terminal reaches only this process, which coordinates the stop.

Start-up: when this process runs one thread only (the command's, when its stages are built: before
the source's reader and the sinks' threads start), the child is forked (:class:`_ForkedChild`): it
has numpy, OpenCV and :mod:`sfs` imported already and is ready at once, instead of a fresh
interpreter's ~0.45 s of imports (~1.5 ms of CPU a frame over a 300-frame run) and the frames this
process estimated meanwhile without the overlap.  With other threads running (a program that embeds
the pipeline), a fork could copy a lock another thread holds, so the child is a fresh ``python -m
stream.sfs_worker`` as before.  Either way it runs :func:`serve` on the same messages.

A child that ends mid-run (killed by the out-of-memory killer, say) or never becomes ready
does not end the run: the stage says so once (``log``) and estimates the frames in flight and
every later one in this process, with a fresh estimator (its field stop fitted again on the
first of them, so those depths are not bit for bit what the child would have given).
"""

from __future__ import annotations

import dataclasses
import fcntl
import gc
import json
import mmap
import os
import select
import signal
import subprocess
import sys
import time
import traceback
from collections import deque
from collections.abc import Callable
from typing import IO, Any

import numpy as np

from sfs.config import SFSConfig
from sfs.depth import DepthResult
from sfs.errors import ImageFormatError
from stream.processes import child_environment
from stream.wire import read_message, write_message

#: Image slots of the shared memory: at most this many frames may be in flight.
SLOTS = 3
#: Bytes of one slot: a 1920x1080 colour image of 16-bit samples; larger images go inline.
SLOT_BYTES = 1920 * 1080 * 3 * 2
#: The shared memory: an image slot and a result slot (the same size) per frame in flight.  Pages
#: are only allocated where written (a 640x480 frame and its 240x180 result use ~1.5 MB a slot).
MEMORY_BYTES = 2 * SLOTS * SLOT_BYTES
#: Requested capacity of the result pipe (Linux ``F_SETPIPE_SZ``, bounded by ``fs.pipe-max-size``):
#: a working-size result fits, so the child does not wait for the loop to read it.
PIPE_BYTES = 1 << 20
#: Frames estimated in this process while the child starts; the next one waits for the child
#: (a spawned one's imports take ~0.3 s on a quiet machine; see _hand_over for what it is then given).
HISTORY_LIMIT = 64
#: Seconds a frame waits for a child that is not ready once HISTORY_LIMIT frames were estimated here.
STARTUP_TIMEOUT_S = 60.0
# Seconds close() waits for the child to exit once its stdin is closed, before killing it.
_EXIT_WAIT_S = 5.0


# -- a DepthResult and an SFSConfig as wire fields ----------------------------------------------------

#: The arrays of a result, at the working size, that travel as raw buffers.
_ARRAYS = ("work_depth", "work_brightness", "work_field_mask", "work_highlight_mask")
_SIDE = ("profile_y", "lower_y", "upper_y", "profile_x", "lower_x", "upper_x")


def result_fields(result: DepthResult, duration_ns: int) -> dict[str, Any]:
    """The fields of :func:`stream.wire.write_message` that :func:`result_from_fields` rebuilds ``result`` from."""
    fields: dict[str, Any] = {name: getattr(result, name) for name in _ARRAYS}
    fields.update({f"side_{name}": getattr(result.work_side_view, name) for name in _SIDE})
    if result.work_clipped_mask is not None:
        fields["work_clipped_mask"] = result.work_clipped_mask
    if result.work_recorded_brightness is not None:
        fields["work_recorded_brightness"] = result.work_recorded_brightness
    fields.update(n_levels=result.n_levels, model=result.model, input_shape=list(result.input_shape),
                  intrinsics=result.intrinsics, work_intrinsics=result.work_intrinsics, duration_ns=duration_ns)
    return fields


def _pinhole(values: list[float] | None) -> tuple[float, float, float, float] | None:
    return None if values is None else (values[0], values[1], values[2], values[3])


def result_from_fields(fields: dict[str, Any]) -> DepthResult:
    """The :class:`~sfs.depth.DepthResult` of :func:`result_fields` (the same arrays, bit for bit)."""
    from sfs.views import SideView

    height, width = fields["input_shape"]
    return DepthResult.at_working_size(
        **{name: fields[name] for name in _ARRAYS},
        work_side_view=SideView(**{name: fields[f"side_{name}"] for name in _SIDE}),
        n_levels=fields["n_levels"], model=fields["model"], input_shape=(height, width),
        intrinsics=_pinhole(fields["intrinsics"]), work_intrinsics=_pinhole(fields["work_intrinsics"]),
        work_clipped_mask=fields.get("work_clipped_mask"),
        work_recorded_brightness=fields.get("work_recorded_brightness"))


def _to_memory(fields: dict[str, Any], memory: mmap.mmap, *, offset: int) -> dict[str, Any]:
    """``fields`` with its arrays written to ``memory`` from ``offset`` on (they then do not go through
    the pipe), when they fit in a slot; the pipe carries where each is, under ``"in_memory"``."""
    arrays = {name: value for name, value in fields.items() if isinstance(value, np.ndarray)}
    if sum(array.nbytes + 64 for array in arrays.values()) > SLOT_BYTES:
        return fields
    placed = []
    for name, array in arrays.items():
        np.copyto(np.ndarray(array.shape, dtype=array.dtype, buffer=memory, offset=offset), array)
        placed.append([name, array.dtype.str, list(array.shape), offset])
        offset += -(-array.nbytes // 64) * 64
    return {name: value for name, value in fields.items() if name not in arrays} | {"in_memory": placed}


def _from_memory(fields: dict[str, Any], memory: mmap.mmap) -> dict[str, Any]:
    """The arrays :func:`_to_memory` placed, copied out of ``memory`` (the slot is reused after)."""
    for name, dtype, shape, offset in fields.pop("in_memory", ()):
        fields[name] = np.ndarray(tuple(shape), dtype=np.dtype(dtype), buffer=memory, offset=offset).copy()
    return fields


def _error_fields(error: Exception) -> dict[str, Any]:
    return {"type": type(error).__name__, "message": str(error)}


def _error(fields: dict[str, Any]) -> Exception:
    """The error the child reported: an :mod:`sfs.errors` type by name, with its message."""
    import sfs.errors

    kind = getattr(sfs.errors, fields["type"], None)
    if isinstance(kind, type) and issubclass(kind, Exception):
        try:
            return kind(fields["message"])
        except Exception:  # a type whose constructor takes more than a message
            pass
    return SFSWorkerError(f"{fields['type']} in the SFS worker: {fields['message']}")


def _grow_pipe(fd: int) -> None:
    try:
        fcntl.fcntl(fd, getattr(fcntl, "F_SETPIPE_SZ", 1031), PIPE_BYTES)
    except OSError:
        return  # a smaller pipe only makes the child wait for the reader now and then


class SFSWorkerError(RuntimeError):
    """The worker process ended or answered out of turn (a bug or a killed process, not bad input)."""


class SFSWorkerStage:
    """The SFS stage (name ``"sfs"``) computed in a child process, frames in flight overlapped.

    :meth:`process` is :class:`~stream.sfs_stage.SFSStage`'s, one frame at a time; the pipeline
    loop uses :meth:`submit` and :meth:`collect` to keep up to :attr:`depth` frames in flight.

    Parameters
    ----------
    config : SFSConfig
        Passed to the child's :class:`~sfs.depth.DepthEstimator` (validated there on the
        first frame as in this process: the same errors, raised by :meth:`collect`).
    """

    name = "sfs"
    #: Frames the pipeline may keep in flight: one computed while the loop finishes the other.
    depth = 2

    def __init__(self, config: SFSConfig, *, log: Callable[[str], None] | None = None) -> None:
        # Validate here, as SFSStage does when it builds its estimator.
        from sfs.depth import DepthEstimator

        self._config = config
        self._log = log if log is not None else (lambda line: print(f"oralstream: {line}", file=sys.stderr))
        # The child ended or never became ready: every frame is estimated here (_fall_back).
        self._fallen_back = False
        # Frames are estimated here until the child is ready (see _hand_over); None after.
        self._local: DepthEstimator | None = DepthEstimator(config)
        # The image this process's estimator last fitted its field stop to (the one state it keeps between
        # frames), replayed to the child at the hand-over; None before any frame and after the hand-over.
        self._fitted_image: np.ndarray | None = None
        self._estimated_here = 0
        self._memfd = os.memfd_create("oralstream-sfs", os.MFD_CLOEXEC)
        try:
            os.ftruncate(self._memfd, MEMORY_BYTES)
            self._memory = mmap.mmap(self._memfd, MEMORY_BYTES)
            self._child: subprocess.Popen[bytes] | _ForkedChild = (
                _ForkedChild(self._memfd, self._memory) if can_fork() else subprocess.Popen(
                    [sys.executable, "-m", "stream.sfs_worker", str(self._memfd)], stdin=subprocess.PIPE,
                    stdout=subprocess.PIPE, pass_fds=(self._memfd,), env=child_environment(),
                    start_new_session=True))
        except BaseException:
            if hasattr(self, "_memory"):
                self._memory.close()
            os.close(self._memfd)
            raise
        _grow_pipe(self._child.stdout.fileno())  # type: ignore[union-attr]
        self._in: IO[bytes] = self._child.stdin  # type: ignore[assignment]
        self._out: IO[bytes] = self._child.stdout  # type: ignore[assignment]
        self._inflight: deque[Any] = deque()
        self._next_slot = 0
        self._closed = False
        write_message(self._in, "config", {"sfs": json.dumps(dataclasses.asdict(config))})

    def submit(self, frame: Any) -> None:
        """Hand ``frame`` to the child; its depth comes back from :meth:`collect`, in submission order.

        Until the child is ready (a forked one within milliseconds; a spawned one imports numpy, OpenCV, :mod:`sfs`),
        the frame is estimated here, at once, by this process's own estimator; see :meth:`_hand_over`.
        """
        if len(self._inflight) >= SLOTS:
            raise SFSWorkerError(f"{SLOTS} frames already in flight; collect one first")
        if self._local is not None:
            try:
                ready = not self._fallen_back and self._hand_over(wait=self._must_wait())
            except SFSWorkerError as error:
                self._fall_back(error)
                ready = False
            if not ready:
                stop = self._local.field_stop
                self._inflight.append((frame, *self._estimate_here(frame)))
                self._estimated_here += 1
                if self._local.field_stop is not stop:
                    self._fitted_image = frame.image  # fitted anew: what came before no longer counts
                return
        image = np.asarray(frame.image)
        # Slot k of the images and of the results is this frame's until it is collected.
        slot, self._next_slot = self._next_slot, (self._next_slot + 1) % SLOTS
        fields: dict[str, Any] = {"slot": slot}
        if image.nbytes <= SLOT_BYTES and not image.dtype.hasobject:
            view = np.ndarray(image.shape, dtype=image.dtype, buffer=self._memory, offset=slot * SLOT_BYTES)
            np.copyto(view, image)
            fields |= {"shape": list(image.shape), "dtype": image.dtype.str}
        else:
            fields["image"] = image
        self._inflight.append((frame, None, 0))
        try:
            self._send("frame", fields)
        except SFSWorkerError as error:
            self._fall_back(error)

    def _estimate_here(self, frame: Any) -> tuple[Any, int]:
        """``frame`` with its depth by this process's estimator (or the error collect() raises), and the ns it took."""
        assert self._local is not None
        began = time.perf_counter_ns()
        try:
            done: Any = frame.with_(depth=self._local(frame.image))
        except ImageFormatError as error:  # raised by collect(), for this frame, as the child's would be
            from stream.sfs_stage import source_error

            done = source_error(frame, error)
            done.__cause__ = error
        except Exception as error:
            done = error
        return done, time.perf_counter_ns() - began

    def _fall_back(self, error: SFSWorkerError) -> None:
        """The child is gone (or never came): estimate the frames in flight and every later one here."""
        from sfs.depth import DepthEstimator

        if self._fallen_back:
            return
        self._fallen_back = True
        self._local = DepthEstimator(self._config)
        self._fitted_image = None
        pending = list(self._inflight)
        first = next((f.index for f, done, _ in pending if done is None), None)
        self._log(f"{error}; estimating depth in this process from "
                  f"{'frame ' + str(first) if first is not None else 'the next frame'} on (the run goes on)")
        self._inflight.clear()
        for frame, done, duration_ns in pending:
            entry = (frame, done, duration_ns) if done is not None else (frame, *self._estimate_here(frame))
            self._inflight.append(entry)

    def ready(self, timeout: float = 0.0) -> bool:
        """Wait up to ``timeout`` seconds for the child to be ready; True once frames go to it."""
        if self._fallen_back:
            return False
        return self._local is None or self._hand_over(wait=timeout)

    def _must_wait(self) -> float:
        return STARTUP_TIMEOUT_S if self._estimated_here >= HISTORY_LIMIT else 0.0

    def _hand_over(self, *, wait: float) -> bool:
        """Whether the child is ready; the first time it is, bring its estimator to this one's state.

        The estimator keeps one thing from frame to frame, the field stop it fitted last
        (:attr:`~sfs.depth.DepthEstimator.field_stop`), re-fitted to a frame only when the kept one does
        not hold for it: the child is given the image this process's estimator last fitted its stop to
        (it estimates it and replies nothing), so that its estimator keeps the same stop, hence gives
        the next frame the depth this one would.  (The frames after it kept that stop: they changed
        nothing.  Replaying every frame estimated here, as before, held the next frame for as many
        estimates in the child: 0.1-0.4 s once a run at realtime on the loaded 2-core machine.)  Once
        :data:`HISTORY_LIMIT` frames were estimated here, the next waits for the child.
        """
        assert self._local is not None
        if self._child.poll() is not None:
            raise self._gone()
        readable, _, _ = select.select([self._out], [], [], wait)
        if not readable:
            if wait >= STARTUP_TIMEOUT_S:
                raise SFSWorkerError(f"the SFS worker process did not start within {STARTUP_TIMEOUT_S:g} s")
            return False
        reply = read_message(self._out)
        if reply is None or reply[0] != "ready":
            raise self._gone()
        if self._fitted_image is not None:
            self._send("replay", {"image": np.asarray(self._fitted_image)})
        self._fitted_image = None
        self._local = None
        return True

    def _send(self, kind: str, fields: dict[str, Any]) -> None:
        try:
            write_message(self._in, kind, fields)
        except (BrokenPipeError, OSError) as error:
            raise self._gone() from error

    def collect(self) -> tuple[Any, int]:
        """The oldest submitted frame with its depth, and the compute time in ns (the child's, or this process's).

        Raises what :class:`~stream.sfs_stage.SFSStage` raises for that frame.
        """
        if not self._inflight:
            raise SFSWorkerError("no frame in flight")
        frame, done, duration_ns = self._inflight.popleft()
        if done is not None:
            if isinstance(done, Exception):
                raise done
            return done, duration_ns
        try:
            reply = read_message(self._out)
        except (OSError, ValueError):
            reply = None
        if reply is None:
            self._inflight.appendleft((frame, None, 0))
            self._fall_back(self._gone())
            return self.collect()
        kind, fields = reply
        if kind == "error":
            from stream.sfs_stage import source_error

            error = _error(fields)
            if isinstance(error, ImageFormatError):
                raise source_error(frame, error) from error
            raise error
        return frame.with_(depth=result_from_fields(_from_memory(fields, self._memory))), fields["duration_ns"]

    def process(self, frame: Any) -> Any:
        """Return ``frame.with_(depth=...)``, one frame at a time."""
        self.submit(frame)
        return self.collect()[0]

    def _gone(self) -> SFSWorkerError:
        status = self._child.poll()
        how = f"killed by signal {-status}" if status is not None and status < 0 else \
            f"exit status {status}; see its message above"
        return SFSWorkerError(f"the SFS worker process ended ({how})")

    def close(self) -> None:
        """Close the child's stdin, wait for it to exit (kill it after a few seconds), release the memory."""
        if self._closed:
            return
        self._closed = True
        for stream_ in (self._in, self._out):
            try:
                stream_.close()
            except OSError:
                pass
        try:
            self._child.wait(_EXIT_WAIT_S)
        except subprocess.TimeoutExpired:
            self._child.kill()
            self._child.wait()
        self._memory.close()
        os.close(self._memfd)


def can_fork() -> bool:
    """Whether the worker may be forked from this process: POSIX ``fork``, and this process runs one thread.

    Counted in ``/proc/self/task`` (Linux), so native threads count too (OpenBLAS's, OpenCV's pool,
    FFmpeg's); elsewhere, or with a second thread, the worker is spawned.
    """
    if not hasattr(os, "fork"):
        return False
    try:
        return len(os.listdir("/proc/self/task")) == 1
    except OSError:
        return False


#: The name the forked child gives itself (``/proc/<pid>/comm``): it has no command line of its own.
FORKED_NAME = b"oralstream-sfs"


class _ForkedChild:
    """The worker forked from this process: the part of :class:`subprocess.Popen` the stage uses.

    ``stdin`` and ``stdout`` are this side's ends of the request and reply pipes; ``pid``,
    ``returncode``, ``poll``, ``wait`` and ``kill`` as Popen's.  The child runs :func:`serve` and
    leaves by ``os._exit``, so nothing of this process (its exit handlers, its buffered output, its
    ``finally`` blocks) runs in it.
    """

    def __init__(self, memfd: int, memory: mmap.mmap) -> None:
        request_read, request_write = os.pipe()
        reply_read, reply_write = os.pipe()
        try:
            pid = os.fork()
        except BaseException:
            for fd in (request_read, request_write, reply_read, reply_write):
                os.close(fd)
            raise
        if pid == 0:  # the child: never returns
            status = 1
            try:
                status = _forked_main(request_read, reply_write, memfd, memory)
            except BaseException:
                traceback.print_exc()
            finally:
                os._exit(status)
        os.close(request_read)
        os.close(reply_write)
        self.pid = pid
        self.returncode: int | None = None
        self.stdin: IO[bytes] = os.fdopen(request_write, "wb")
        self.stdout: IO[bytes] = os.fdopen(reply_read, "rb")

    def poll(self) -> int | None:
        if self.returncode is None:
            try:
                pid, status = os.waitpid(self.pid, os.WNOHANG)
            except ChildProcessError:  # reaped elsewhere (a SIGCHLD handler of the embedding program)
                self.returncode = 0
                return self.returncode
            if pid:
                self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        deadline = None if timeout is None else time.monotonic() + timeout
        pause = 0.0005
        while (status := self.poll()) is None:
            if deadline is not None and time.monotonic() >= deadline:
                raise subprocess.TimeoutExpired(["sfs worker", str(self.pid)], timeout or 0.0)
            time.sleep(pause)
            pause = min(pause * 2, 0.05)
        return status

    def kill(self) -> None:
        if self.poll() is None:
            os.kill(self.pid, signal.SIGKILL)


def _forked_main(requests_fd: int, replies_fd: int, memfd: int, memory: mmap.mmap) -> int:
    """The forked child, as :func:`_main` is the spawned one: its own session, none of this process's
    signal handlers or descriptors but its pipes, the shared memory and the standard ones."""
    gc.freeze()  # this process's objects, never collected here: no page of them is touched to scan it
    os.setsid()
    signal.set_wakeup_fd(-1)
    for signum in signal.valid_signals():
        if callable(signal.getsignal(signum)):  # a Python handler of this process's (the run's stop handlers)
            signal.signal(signum, signal.SIG_DFL)
    for signum in (signal.SIGINT, signal.SIGHUP, signal.SIGQUIT):
        signal.signal(signum, signal.SIG_IGN)
    kept = sorted({0, 1, 2, requests_fd, replies_fd, memfd})
    low = 0
    for fd in kept:
        if low < fd:  # closerange(n, n) would close from n on: it passes high - 1 to close_range(2)
            os.closerange(low, fd)
        low = fd + 1
    os.closerange(low, os.sysconf("SC_OPEN_MAX"))
    # Standard input and output on /dev/null (a spawned child's are its pipes): a library's stray line in this
    # process must not land in this process's output, which may carry the commands (--command-out -).
    null = os.open(os.devnull, os.O_RDWR)
    for fd in (0, 1):
        if fd not in (requests_fd, replies_fd, memfd, null):
            os.dup2(null, fd)
    if null not in (0, 1):
        os.close(null)
    _set_name(FORKED_NAME)
    from stream.processes import tune_forked_child

    tune_forked_child()
    if "OPENCV_FOR_THREADS_NUM" not in os.environ:
        import cv2

        cv2.setNumThreads(1)
    try:
        return serve(os.fdopen(requests_fd, "rb"), os.fdopen(replies_fd, "wb"), memory)
    except BrokenPipeError:
        return 0


def _set_name(name: bytes) -> None:
    """``prctl(PR_SET_NAME)``: the name ``ps`` and ``/proc/<pid>/comm`` show (Linux; elsewhere nothing)."""
    import ctypes

    try:
        ctypes.CDLL(None).prctl(15, ctypes.c_char_p(name), 0, 0, 0)
    except (AttributeError, OSError):
        pass


def serve(requests: IO[bytes], replies: IO[bytes], memory: mmap.mmap) -> int:
    """The child: estimate each requested frame in order and reply; returns at EOF of ``requests``."""
    from sfs.depth import DepthEstimator
    from stream.config import build_dataclass

    opening = read_message(requests)
    if opening is None:
        return 0
    estimator = DepthEstimator(build_dataclass(SFSConfig, json.loads(opening[1]["sfs"]), prefix="sfs"))
    write_message(replies, "ready", {})
    while (message := read_message(requests)) is not None:
        kind, fields = message
        if kind == "replay":  # the frame the parent last fitted its field stop to while this process started
            try:
                estimator(fields["image"])  # its field stop is checked and fitted as here
            except Exception:  # the parent raised it for that frame already
                pass
            continue
        if "image" in fields:
            image = fields["image"]
        else:
            image = np.ndarray(tuple(fields["shape"]), dtype=np.dtype(fields["dtype"]), buffer=memory,
                               offset=fields["slot"] * SLOT_BYTES)
        began = time.perf_counter_ns()
        try:
            result = estimator(image)
        except Exception as error:  # raised in the pipeline's process, as SFSStage would
            write_message(replies, "error", _error_fields(error))
            continue
        write_message(replies, "depth", _to_memory(result_fields(result, time.perf_counter_ns() - began), memory,
                                                   offset=(SLOTS + fields["slot"]) * SLOT_BYTES))
    return 0


def _main(argv: list[str]) -> int:
    # The parent coordinates every stop (and closes our stdin); a signal to the group is not ours to act on.
    for signum in (signal.SIGINT, signal.SIGHUP, signal.SIGQUIT):
        signal.signal(signum, signal.SIG_IGN)
    if "OPENCV_FOR_THREADS_NUM" not in os.environ:
        import cv2

        cv2.setNumThreads(1)  # as the pipeline sets it for its own process (stream.pipeline)
    memfd = int(argv[0])
    memory = mmap.mmap(memfd, MEMORY_BYTES)
    try:
        return serve(sys.stdin.buffer, sys.stdout.buffer, memory)
    except BrokenPipeError:
        return 0  # the parent went away; nothing is left to answer
    finally:
        memory.close()


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
