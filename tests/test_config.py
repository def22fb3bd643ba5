"""The run configuration: TOML + overrides, unknown keys and bad values rejected before any frame."""

from __future__ import annotations

import pytest

from stream.config import AppConfig, load_config
from stream.errors import ConfigError


def test_defaults_are_valid() -> None:
    assert load_config() == AppConfig()


def test_file_then_overrides(tmp_path) -> None:
    path = tmp_path / "run.toml"
    path.write_text('[pipeline]\npace = "asap"\n[sfs.camera]\ngamma = 2.2\nhfov_deg = 100\n')
    config = load_config(path, overrides={"sfs": {"camera": {"gamma": 1.8}}})
    assert config.pipeline.pace == "asap"
    assert config.sfs.camera.hfov_deg == 100.0
    assert config.sfs.camera.gamma == 1.8  # the flag wins over the file


def test_lists_become_tuples(tmp_path) -> None:
    config = load_config(overrides={"sfs": {"camera": {"intrinsics": [300, 300, 160, 120]}, "work_size": [320, 240]}})
    assert config.sfs.camera.intrinsics == (300.0, 300.0, 160.0, 120.0)
    assert config.sfs.work_size == (320, 240)


@pytest.mark.parametrize(("text", "expected"), [
    ("", "auto"),
    ('[sfs]\nwork_size = "auto"\n', "auto"),
    ('[sfs]\nwork_size = "full"\n', "full"),
    ("[sfs]\nwork_size = [256, 192]\n", (256, 192)),
])
def test_work_size_from_toml(tmp_path, text: str, expected) -> None:
    path = tmp_path / "run.toml"
    path.write_text(text)
    assert load_config(path).sfs.work_size == expected


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("[pipeline]\npace = 'sometimes'\n", "pipeline.pace"),
        ("[sfs]\nmodl = 'paper'\n", "unknown key 'modl' in [sfs]"),
        ("[nonsense]\nx = 1\n", "unknown key 'nonsense'"),
        ("[sfs.camera]\ngamma = 40\n", "gamma"),
        ("[sfs.camera]\ngamma = 'high'\n", "sfs.camera.gamma must be a number"),
        ("[pipeline]\nmax_frames = -3\n", "max_frames"),
        ("[sfs.preprocess]\nhighlight_window_f = 4\n", "highlight_window_f"),
        ("[nav]\ngate_chi2 = 0\n", "gate_chi2"),
        ("[sfs]\nwork_size = [320]\n", "work_size"),
        ("[sfs]\nwork_size = 'half'\n", "work_size must be 'auto' or 'full'"),
        ("[sfs]\nwork_size = 320\n", "work_size"),
        ("pipeline = 3\n", "[pipeline] must be a table"),
        ("[pipeline\npace = 'asap'\n", "not valid TOML"),
    ],
)
def test_bad_config_is_one_clear_error(tmp_path, text: str, needle: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    message = str(info.value)
    assert needle in message
    assert "\n" not in message


def test_missing_and_directory_config(tmp_path) -> None:
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "nope.toml")
    with pytest.raises(ConfigError, match="is a directory"):
        load_config(tmp_path)


def test_config_error_is_a_value_error() -> None:
    with pytest.raises(ValueError):
        load_config(overrides={"pipeline": {"pace": "warp"}})
