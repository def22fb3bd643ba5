"""The vocalfolds repository loader of ``benchmarks/nav_eval.py`` on a tiny synthetic folder with known truth."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from benchmarks.nav_eval import GLOTTIS_PX, HIT_DILATION, load_vocalfolds_repo

SIZE = 512  # the dataset's frames are 512x512


def _write(root: Path, patient: int, sequence: int, name: str, label: np.ndarray) -> None:
    for kind, array in (("img", np.full((*label.shape, 3), 90, np.uint8)), ("annot", label)):
        folder = root / kind / f"patient{patient}" / f"seq{sequence}"
        folder.mkdir(parents=True, exist_ok=True)
        assert cv2.imwrite(str(folder / name), array)


def _label(glottis: tuple[slice, slice], tube: tuple[slice, slice] | None = None,
           tool: tuple[slice, slice] | None = None) -> np.ndarray:
    label = np.full((SIZE, SIZE), 2, np.uint8)
    label[glottis] = 3
    if tube is not None:
        label[tube] = 6
    if tool is not None:
        label[tool] = 5
    return label


@pytest.fixture
def repo(tmp_path: Path) -> Path:
    # Sequences 2 and 11 (none of 1, 3..10): the loader must find what exists.  Glottis areas:
    # 100x100 = 10,000 px (kept), 40x40 = 1,600 (too small), 300x300 = 90,000 (fills the view).
    _write(tmp_path, 1, 2, "0001.png", _label((slice(300, 400), slice(100, 200)), tube=(slice(300, 400),
                                                                                          slice(200, 300)),
                                              tool=(slice(0, 50), slice(0, 512))))
    _write(tmp_path, 1, 2, "0002.png", _label((slice(0, 40), slice(0, 40))))
    _write(tmp_path, 1, 11, "0007.png", _label((slice(100, 400), slice(100, 400))))
    _write(tmp_path, 1, 11, "0009.png", _label((slice(206, 306), slice(206, 306))))
    _write(tmp_path, 3, 5, "0001.png", _label((slice(0, 100), slice(0, 100))))
    return tmp_path


def test_keeps_frames_by_glottal_area_in_any_sequence(repo: Path):
    frames = load_vocalfolds_repo(repo, (1,))
    assert [(f.patient, f.sequence, f.name) for f in frames] == [(1, 2, "patient1/seq2/0001.png"),
                                                                  (1, 11, "patient1/seq11/0009.png")]
    assert GLOTTIS_PX[0] <= 10_000 <= GLOTTIS_PX[1] < 90_000 and 1_600 < GLOTTIS_PX[0]


def test_truth_is_the_airway_centroid_with_the_tube_and_a_dilated_zone(repo: Path):
    first, centred = load_vocalfolds_repo(repo, (1,))
    # Glottis columns 100..199 and tube 200..299 over rows 300..399: airway centroid (199.5, 349.5) px.
    assert first.centre == pytest.approx(((199.5 - 255.5) / 256, (349.5 - 255.5) / 256))
    assert centred.centre == pytest.approx((0.0, 0.0), abs=1e-12)
    assert first.airway.sum() == 20_000 and first.tool.sum() == 50 * 512 and not centred.tool.any()
    radius = round(HIT_DILATION * SIZE)
    assert first.hit_zone[300, 100 - radius] and not first.hit_zone[300, 100 - radius - 2]
    assert first.hit_zone.sum() > first.airway.sum()


def test_patients_are_read_in_turn(repo: Path):
    frames = load_vocalfolds_repo(repo, (3, 1))
    assert [f.patient for f in frames] == [3, 1, 1] and frames[0].sequence == 5


def test_missing_patient_is_named(repo: Path):
    with pytest.raises(FileNotFoundError, match="patient4"):
        load_vocalfolds_repo(repo, (4,))


def test_image_without_label_map_is_named(repo: Path):
    (repo / "annot" / "patient1" / "seq2" / "0001.png").unlink()
    with pytest.raises(FileNotFoundError, match="no label map"):
        load_vocalfolds_repo(repo, (1,))


def test_colour_label_map_is_refused(repo: Path):
    path = repo / "annot" / "patient1" / "seq2" / "0001.png"
    cv2.imwrite(str(path), np.zeros((SIZE, SIZE, 3), np.uint8))
    with pytest.raises(ValueError, match="single-channel"):
        load_vocalfolds_repo(repo, (1,))


def test_image_of_another_size_is_refused(repo: Path):
    cv2.imwrite(str(repo / "img" / "patient1" / "seq2" / "0001.png"), np.zeros((32, 32, 3), np.uint8))
    with pytest.raises(ValueError, match="label map's size"):
        load_vocalfolds_repo(repo, (1,))
