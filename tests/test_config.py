"""The run configuration: TOML + overrides, unknown keys and bad values rejected before any frame."""

from __future__ import annotations

from pathlib import Path

import pytest

from sfs.camera import CameraConfig
from sfs.config import PreprocessConfig, SFSConfig
from sfs.errors import SFSConfigError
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


# Each numeric field of SFSConfig and its nested configs, with values outside its stated range: NaN,
# infinities, negatives, zero where zero means nothing, and huge finite values (1e308 overflowed
# highlight_k's threshold into numpy RuntimeWarnings, exit 0).  The error names the key as written.
BAD_SFS_VALUES = {
    "sfs.preprocess.field_stop_threshold": ["nan", "inf", "-0.1", "1.0", "1e308"],
    "sfs.preprocess.dark_threshold": ["nan", "-inf", "-0.01", "1.0", "1e308"],
    "sfs.preprocess.highlight_window_f": ["nan", "inf", "-0.125", "0.0", "1.5", "1e308"],
    "sfs.preprocess.highlight_k": ["nan", "inf", "-3.0", "0.0", "1001.0", "1e308"],
    "sfs.max_slant_deg": ["nan", "inf", "-80.0", "0.0", "90.0", "1e308"],
    "sfs.n_levels": ["-1", "0", "1", "65", "9223372036854775807"],
    "sfs.camera.hfov_deg": ["nan", "inf", "-90.0", "0.0", "0.5", "179.0", "1e308"],
    "sfs.camera.gamma": ["nan", "inf", "-2.2", "0.0", "5.5", "1e308"],
    "sfs.camera.intrinsics": ["[nan, 300, 160, 120]", "[300, inf, 160, 120]", "[0, 300, 160, 120]",
                              "[-300, 300, 160, 120]", "[300, 300, 1e308, 120]"],
    "sfs.work_size": ["[0, 240]", "[-320, 240]", "[15, 240]", "[100000, 100000]"],
}


def _toml(key: str, value: str) -> str:
    *tables, name = key.split(".")
    return f"[{'.'.join(tables)}]\n{name} = {value}\n"


@pytest.mark.parametrize(("key", "value"), [(key, value) for key, values in BAD_SFS_VALUES.items()
                                            for value in values])
def test_bad_sfs_number_names_its_key(tmp_path, key: str, value: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(_toml(key, value))
    with pytest.raises(ConfigError) as info:
        load_config(path)
    message = str(info.value)
    assert message.startswith(f"{key} "), message  # the key as the user wrote it, then the valid range
    assert "\n" not in message


@pytest.mark.parametrize(("key", "value"), [
    ("sfs.preprocess.field_stop_threshold", "0.0"), ("sfs.preprocess.field_stop_threshold", "0.999"),
    ("sfs.preprocess.dark_threshold", "0.0"), ("sfs.preprocess.highlight_window_f", "1.0"),
    ("sfs.preprocess.highlight_k", "1e-9"), ("sfs.preprocess.highlight_k", "1000.0"),
    ("sfs.max_slant_deg", "89.9"), ("sfs.n_levels", "2"), ("sfs.n_levels", "64"),
    ("sfs.camera.hfov_deg", "1.0"), ("sfs.camera.hfov_deg", "178.9"), ("sfs.camera.gamma", "0.1"),
    ("sfs.camera.gamma", "5.0"), ("sfs.camera.intrinsics", "[0.1, 1e6, -1e6, 1e6]"), ("sfs.work_size", "[16, 16]"),
])
def test_sfs_numbers_at_the_ends_of_their_ranges_load(tmp_path, key: str, value: str) -> None:
    path = tmp_path / "edge.toml"
    path.write_text(_toml(key, value))
    load_config(path)


@pytest.mark.parametrize(("cls", "kwargs"), [
    (PreprocessConfig, {"highlight_k": "3"}), (PreprocessConfig, {"dark_threshold": None}),
    (PreprocessConfig, {"field_stop": 1}), (SFSConfig, {"n_levels": 10.0}), (SFSConfig, {"max_slant_deg": "80"}),
    (SFSConfig, {"preprocess": {}}), (CameraConfig, {"gamma": "2.2"}), (CameraConfig, {"intrinsics": ("300",) * 4}),
])
def test_sfs_config_built_in_python_with_a_wrong_type_is_a_config_error(cls, kwargs) -> None:
    # Not a TypeError from a comparison deep in __post_init__: the field is named.
    with pytest.raises(SFSConfigError, match=next(iter(kwargs))):
        cls(**kwargs)


def test_readme_settings_file_loads(tmp_path) -> None:
    text = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
    block = text.split("```toml\n", 1)[1].split("```", 1)[0]
    assert "[sfs" in block
    path = tmp_path / "readme.toml"
    path.write_text(block)
    load_config(path)
