"""NavCommand.to_json_dict: the same dict as the straightforward ``dataclasses.asdict`` reading."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, fields

import pytest

from nav.command import NavCommand


def reference(command: NavCommand) -> dict:
    out = asdict(command)
    for key, value in out.items():
        if isinstance(value, float) and not math.isfinite(value):
            out[key] = None
    out["outline"] = [list(point) for point in command.outline]
    return out


COMMANDS = [
    NavCommand(frame=3, timestamp_ns=100, lumen_x=0.25, lumen_y=-0.5, slope=math.nan, steer_x=math.inf,
               steer_y=-math.inf, advance=True, confidence=0.7, valid=True, innovation_nis=1.5, gated=False,
               coasting=False, bend=2, support=0.4, reason="ok", margin=0.1, runner_up_x=0.2, runner_up_y=0.3,
               outline=((0.0, 1.0), (2.5, -3.0)), at_rim=True),
    NavCommand(frame=0, timestamp_ns=0, lumen_x=math.nan, lumen_y=math.nan, slope=0.0, steer_x=0.0, steer_y=0.0,
               advance=False, confidence=0.0, valid=False, innovation_nis=math.nan, gated=True, coasting=True),
]


@pytest.mark.parametrize("command", COMMANDS)
def test_to_json_dict_is_the_asdict_reading_key_for_key(command: NavCommand) -> None:
    got, want = command.to_json_dict(), reference(command)
    assert list(got) == [field.name for field in fields(NavCommand)] == list(want)
    assert json.dumps(got) == json.dumps(want)
    assert {key: type(value) for key, value in got.items()} == {key: type(value) for key, value in want.items()}
    got["outline"].append([9.0, 9.0])  # a fresh list: the command is left alone
    assert len(command.outline) == len(want["outline"])
