"""The output guard: same-file checks, temporary names, locks (stream.outputs)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from stream.errors import ConfigError, SinkError
from stream.outputs import (
    ALTERNATE_PART_SUFFIX,
    PART_SUFFIX,
    check_outputs,
    locked_folder,
    reserve_outputs,
    reserved_outputs,
    write_text_output,
)


def _file(path: Path, data: bytes = b"data") -> Path:
    path.write_bytes(data)
    return path


def test_an_output_that_is_an_input_by_path_symlink_or_hard_link_is_refused(tmp_path: Path) -> None:
    source = _file(tmp_path / "in.avi")
    (tmp_path / "soft.mcap").symlink_to(source)
    os.link(source, tmp_path / "hard.mcap")
    for output in (source, tmp_path / "soft.mcap", tmp_path / "hard.mcap", tmp_path / "sub" / ".." / "in.avi"):
        (tmp_path / "sub").mkdir(exist_ok=True)
        with pytest.raises(ConfigError, match="same file as --source"):
            check_outputs(inputs={"--source": source}, outputs={"--mcap": output})


def test_two_outputs_on_one_file_are_refused_whether_or_not_it_exists(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"--rrd .* same file as --mcap"):
        check_outputs(inputs={}, outputs={"--mcap": tmp_path / "x", "--rrd": tmp_path / "." / "x"})
    _file(tmp_path / "y")
    os.link(tmp_path / "y", tmp_path / "z")
    with pytest.raises(ConfigError, match="same file as --mcap"):
        check_outputs(inputs={}, outputs={"--mcap": tmp_path / "y", "--rrd": tmp_path / "z"})
    with pytest.raises(ConfigError, match="same file as --mcap"):
        check_outputs(inputs={}, outputs={"--mcap": tmp_path / "a", "--rrd": tmp_path / ("a" + PART_SUFFIX)})


def test_distinct_outputs_pass_and_missing_or_non_file_inputs_are_skipped(tmp_path: Path) -> None:
    planned = check_outputs(inputs={"--source": "v4l2:0", "--config": None, "--other": tmp_path / "missing"},
                            outputs={"--mcap": tmp_path / "a.mcap", "--rrd": tmp_path / "a.rrd", "--stats-json": None})
    assert list(planned) == ["--mcap", "--rrd"]
    assert planned["--mcap"].part == tmp_path / ("a.mcap" + PART_SUFFIX)


def test_bad_output_kinds_are_refused(tmp_path: Path) -> None:
    os.mkfifo(tmp_path / "pipe")
    with pytest.raises(ConfigError, match="not a regular file"):
        check_outputs(inputs={}, outputs={"--out": tmp_path / "pipe"})
    with pytest.raises(SinkError, match="is a directory"):
        check_outputs(inputs={}, outputs={"--out": tmp_path})
    with pytest.raises(SinkError, match="does not exist"):
        check_outputs(inputs={}, outputs={"--out": tmp_path / "no" / "x"})
    with pytest.raises(ConfigError, match="is empty"):
        check_outputs(inputs={}, outputs={"--out": ""})
    with pytest.raises(ConfigError, match="255-byte limit"):
        check_outputs(inputs={}, outputs={"--out": tmp_path / ("x" * 252)})  # fits, but its .part does not


def test_a_character_device_is_written_directly_and_may_repeat() -> None:
    planned = check_outputs(inputs={}, outputs={"--mcap": os.devnull, "--stats-json": os.devnull})
    assert all(output.direct and output.part == Path(os.devnull) for output in planned.values())


def test_commit_replaces_the_previous_file_only_at_the_end(tmp_path: Path) -> None:
    out = _file(tmp_path / "out.mcap", b"previous")
    with reserved_outputs(check_outputs(inputs={}, outputs={"--mcap": out})) as reserved:
        reserved.part("--mcap").write_bytes(b"new")
        assert out.read_bytes() == b"previous"
    assert out.read_bytes() == b"new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.mcap"]


def test_a_failure_discards_the_part_and_keeps_the_previous_file(tmp_path: Path) -> None:
    out = _file(tmp_path / "out.mcap", b"previous")
    with pytest.raises(RuntimeError), reserved_outputs(check_outputs(inputs={}, outputs={"--mcap": out})) as reserved:
        reserved.part("--mcap").write_bytes(b"half")
        raise RuntimeError("the source failed")
    assert out.read_bytes() == b"previous"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.mcap"]


def test_a_failure_after_frames_keeps_them_as_the_part(tmp_path: Path) -> None:
    out = tmp_path / "out.mcap"
    with pytest.raises(RuntimeError), reserved_outputs(check_outputs(inputs={}, outputs={"--mcap": out})) as reserved:
        reserved.part("--mcap").write_bytes(b"frames")
        reserved.keep_on_error = True
        raise RuntimeError("frame 30 failed")
    assert not out.exists() and (tmp_path / ("out.mcap" + PART_SUFFIX)).read_bytes() == b"frames"


def test_an_interrupt_commits_only_what_is_complete(tmp_path: Path) -> None:
    done, cut, empty = tmp_path / "done", tmp_path / "cut", tmp_path / "empty"
    planned = check_outputs(inputs={}, outputs={"done": done, "cut": cut, "empty": empty})
    with pytest.raises(KeyboardInterrupt), reserved_outputs(planned) as reserved:
        reserved.complete_when_interrupted.update({"done": lambda p: True, "cut": lambda p: False})
        reserved.part("done").write_bytes(b"whole")
        reserved.part("cut").write_bytes(b"half")
        raise KeyboardInterrupt
    assert done.read_bytes() == b"whole"
    assert not cut.exists() and (tmp_path / ("cut" + PART_SUFFIX)).read_bytes() == b"half"
    assert not empty.exists() and not (tmp_path / ("empty" + PART_SUFFIX)).exists()


def test_a_second_holder_is_refused_naming_the_pid(tmp_path: Path) -> None:
    planned = check_outputs(inputs={}, outputs={"--mcap": tmp_path / "out.mcap"})
    with reserved_outputs(planned):
        with pytest.raises(SinkError, match=f"being written by another run \\(pid {os.getpid()}\\)"), \
                reserved_outputs(planned):
            pass
    with reserved_outputs(planned) as reserved:  # released: free again
        reserved.part("--mcap").write_bytes(b"x")


def test_a_leftover_part_with_data_is_never_overwritten(tmp_path: Path) -> None:
    part = _file(tmp_path / ("out.mcap" + PART_SUFFIX), b"frames of a killed run")
    with pytest.raises(SinkError, match="left from an interrupted run"):
        with reserved_outputs(check_outputs(inputs={}, outputs={"--mcap": tmp_path / "out.mcap"})):
            pass
    assert part.read_bytes() == b"frames of a killed run"
    part.write_bytes(b"")  # an empty one (killed before writing) is taken over
    with reserved_outputs(check_outputs(inputs={}, outputs={"--mcap": tmp_path / "out.mcap"})) as reserved:
        reserved.part("--mcap").write_bytes(b"new")
    assert (tmp_path / "out.mcap").read_bytes() == b"new"


def test_a_symlinked_output_keeps_its_link(tmp_path: Path) -> None:
    target = _file(tmp_path / "real.mcap", b"old")
    (tmp_path / "link.mcap").symlink_to(target)
    with reserved_outputs(check_outputs(inputs={}, outputs={"--mcap": tmp_path / "link.mcap"})) as reserved:
        reserved.part("--mcap").write_bytes(b"new")
    assert (tmp_path / "link.mcap").is_symlink() and target.read_bytes() == b"new"


def test_recovering_x_part_into_x_uses_another_temporary_name(tmp_path: Path) -> None:
    part = _file(tmp_path / ("out.mcap" + PART_SUFFIX), b"frames of a killed run")
    planned = check_outputs(inputs={"RECORDING": part}, outputs={"--out": tmp_path / "out.mcap"})
    assert planned["--out"].part == tmp_path / ("out.mcap" + ALTERNATE_PART_SUFFIX)
    with reserved_outputs(planned) as reserved:
        reserved.part("--out").write_bytes(b"recovered")
    assert (tmp_path / "out.mcap").read_bytes() == b"recovered" and part.read_bytes() == b"frames of a killed run"


def test_an_error_after_frames_keeps_only_the_parts_that_hold_something(tmp_path: Path) -> None:
    # A report written after the run (--stats-json) is still empty when the run fails: nothing to keep.
    planned = check_outputs(inputs={}, outputs={"--mcap": tmp_path / "out.mcap", "--stats-json": tmp_path / "s.json"})
    with pytest.raises(RuntimeError), reserved_outputs(planned) as reserved:
        reserved.part("--mcap").write_bytes(b"frames")
        reserved.keep_on_error = True
        raise RuntimeError("frame 30 failed")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.mcap" + PART_SUFFIX]


def test_taking_over_replaces_a_killed_runs_part_but_never_a_live_one(tmp_path: Path) -> None:
    out = tmp_path / "out.mcap"
    _file(tmp_path / ("out.mcap" + PART_SUFFIX), b"frames of a killed batch")
    with reserved_outputs(check_outputs(inputs={}, outputs={"--mcap": out}), take_over_leftovers=True) as reserved:
        assert reserved.part("--mcap").read_bytes() == b""  # emptied under the lock
        with pytest.raises(SinkError, match=rf"being written by another run \(pid {os.getpid()}\)"):
            reserve_outputs(check_outputs(inputs={}, outputs={"--mcap": out}), take_over_leftovers=True)
        reserved.part("--mcap").write_bytes(b"new")
    assert out.read_bytes() == b"new" and sorted(p.name for p in tmp_path.iterdir()) == ["out.mcap"]


def test_a_text_output_is_replaced_whole(tmp_path: Path) -> None:
    out = _file(tmp_path / "summary.csv", b"old")
    write_text_output(out, "new\n", flag="--out summary.csv")
    assert out.read_text(encoding="utf-8") == "new\n" and sorted(p.name for p in tmp_path.iterdir()) == ["summary.csv"]


def test_a_locked_folder_refuses_a_second_holder_naming_the_pid_and_is_free_after(tmp_path: Path) -> None:
    with locked_folder(tmp_path, flag="--out"):
        with pytest.raises(SinkError, match=rf"--out '.*' is being written by another run \(pid {os.getpid()}\)"):
            with locked_folder(tmp_path, flag="--out"):
                pass
    with locked_folder(tmp_path, flag="--out"):
        pass
    with pytest.raises(SinkError, match="cannot be opened as a folder"):
        with locked_folder(_file(tmp_path / "file"), flag="--out"):
            pass
