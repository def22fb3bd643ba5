"""Typed, validated configuration of the SFS stage.

One frozen dataclass per concern, gathered in :class:`SFSConfig`.  Every value is
checked in ``__post_init__`` so a bad setting fails before the first frame, with the
bad value quoted in the message.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass, field

from sfs.camera import CameraConfig
from sfs.errors import SFSConfigError

#: Names accepted by ``SFSConfig.model``.
MODELS = ("paper", "near-light", "near-light-smooth", "near-light-exact", "inverse-sqrt")
#: Names accepted by ``SFSConfig.integrator``.
INTEGRATORS = ("dct", "dft")
#: Named values of ``SFSConfig.work_size`` (besides an explicit ``(width, height)``).
WORK_SIZES = ("auto", "full")
#: Width, in pixels, that ``work_size="auto"`` runs SFS at when the input is wider.  Measured,
#: Pearson r of the default model's depth against the truth on bench_perf's elbow views: 0.975
#: at 320x240 (full size 0.971), 0.976 at 640x480 (0.970), 0.962 at 1280x720 (0.942); on 7
#: rendered 640x480 scenes, SimCol3D (475x475) and the sinus frames (480 wide, Spearman) from
#: -0.004 (a tight bend) to +0.03 (sinus) against full size.  256 and 288 px were no more
#: accurate and slower; the navigation benchmark's angles were unchanged.
WORK_WIDTH = 240
#: Smallest working side accepted or produced.
MIN_WORK_SIDE = 16
#: Largest explicit working size, in pixels (a 4K frame): SFS costs grow with it, and
#: 20000x20000 already takes minutes a frame.
MAX_WORK_PIXELS = 3840 * 2160


#: Largest ``PreprocessConfig.highlight_k``: a pixel 1000 scaled MADs (1483 MADs) over its window's
#: median exceeds the whole 0..1 brightness range whenever the window's MAD is over 1/1483 (0.17 of
#: an 8-bit grey level), so every larger value is the same rule, "no window highlights"; 1e308
#: overflowed ``k * 1.4826 * MAD`` into numpy RuntimeWarnings (round 16's fault hunt).
MAX_HIGHLIGHT_K = 1000.0


def _require(condition: bool, message: str) -> None:
    if not condition:
        raise SFSConfigError(message)


def _require_types(config: object) -> None:
    """Every ``float`` field a finite real number, every ``int`` an integer, every ``bool`` a bool.

    The range checks after it compare numbers: a string would raise ``TypeError`` from the
    comparison instead of a message naming the field, and an infinity or NaN must be named as such.
    """
    for setting in dataclasses.fields(config):
        value = getattr(config, setting.name)
        if setting.type == "float":
            _require(isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value),
                     f"{setting.name} must be a finite number, got {value!r}")
        elif setting.type == "int":
            _require(isinstance(value, numbers.Integral) and not isinstance(value, bool),
                     f"{setting.name} must be an integer, got {value!r}")
        elif setting.type == "bool":
            _require(isinstance(value, bool), f"{setting.name} must be true or false, got {value!r}")


@dataclass(frozen=True, slots=True)
class PreprocessConfig:
    """Parameters of the paper's preprocessing (Sec. IV: grayscale, saliva, blanking).

    Attributes
    ----------
    field_stop : bool
        Detect the endoscope's field stop (black border of a circular or cropped view)
        and exclude it from every estimate.
    field_stop_threshold : float
        Brightness (0..1) under which a border-connected pixel belongs to the field stop.
        Valid: [0, 1) (0 finds no border; 1 or more would take the whole frame as border).
    dark_threshold : float
        Brightness (0..1) under which a pixel inside the field is "processed as blank"
        (the paper, Sec. IV-B): no light reached it, so shading says nothing there.
        Valid: [0, 1) (0 blanks nothing; 1 or more would blank every pixel).
    highlight_window_f : float
        Side of the window whose median and median absolute deviation define a saliva
        highlight outlier, as a fraction of the horizontal focal length of the image
        preprocessed (so it spans the same view angle at every working size).  0.125 is
        15 px at the default working size of a 90-degree view (240 px wide, fx = 120 px),
        the paper-sized window the defaults were measured with; the pixel side is odd and
        at least 15 (:func:`sfs.preprocess.highlight_window_px`).  Valid: (0, 1] (a window
        wider than the focal length spans over 53 degrees, more than any highlight).
    highlight_k : float
        A pixel brighter than ``median + highlight_k * 1.4826 * MAD`` of its window (three
        scaled MADs, the MATLAB ``isoutlier`` convention) is an outlier
        (the paper uses 3).  Valid: (0, :data:`MAX_HIGHLIGHT_K`] (0 or less would mark every
        pixel over the median; above the cap every value means "no window highlights").
    saturated_spots : bool
        Also treat small saturated spots (and their rims) as highlights, a departure from
        the paper whose window rule misses spots larger than about half the window (see
        :func:`sfs.preprocess.saturated_spot_mask`).  ``False`` reproduces the paper's rule.
    """

    field_stop: bool = True
    field_stop_threshold: float = 0.04
    dark_threshold: float = 0.02
    highlight_window_f: float = 0.125
    highlight_k: float = 3.0
    saturated_spots: bool = True

    def __post_init__(self) -> None:
        _require_types(self)
        _require(0.0 <= self.field_stop_threshold < 1.0,
                 f"field_stop_threshold must be in [0, 1), got {self.field_stop_threshold!r}")
        _require(0.0 <= self.dark_threshold < 1.0,
                 f"dark_threshold must be in [0, 1), got {self.dark_threshold!r}")
        _require(0.0 < self.highlight_window_f <= 1.0,
                 f"highlight_window_f must be a fraction of the focal length in (0, 1], got "
                 f"{self.highlight_window_f!r}")
        _require(0.0 < self.highlight_k <= MAX_HIGHLIGHT_K,
                 f"highlight_k must be in (0, {MAX_HIGHLIGHT_K:g}] scaled MADs (the paper uses 3), got "
                 f"{self.highlight_k!r}")


@dataclass(frozen=True, slots=True)
class SFSConfig:
    """Everything the SFS stage needs.

    Attributes
    ----------
    model : str
        One of :data:`MODELS`.  ``"near-light"`` (the default) is the point-light-at-the-tip
        model of :mod:`sfs.nearlight`, chosen by benchmarks/bench_accuracy.py: best on the
        rendered oral-elbow scenes and tied with the best cue on SimCol3D (gamma 2.2) and the
        real sinus frames.  ``"paper"`` is the seed paper's method, ``"inverse-sqrt"`` the
        shading-free falloff cue, ``"near-light-exact"`` the converged (slow, offline) solve,
        ``"near-light-smooth"`` the near-light model on albedo-smoothed brightness (:mod:`sfs.albedo`):
        better at ``work_size="full"`` (sinus 0.696 against 0.673), within the scatter at the
        ``"auto"`` working size, which itself averages the texture, for ~6 % more CPU.
    integrator : str
        Gradient-field integrator for the paper model, one of :data:`INTEGRATORS`.
    n_levels : int
        Number of contour levels of the 3-D contour map's top view.  Valid: [2, 64] (one
        level draws no contour; over 64 the lines merge at the views' sizes).
    max_slant_deg : float
        The paper model's largest surface slant phi (eq. 3), in degrees: ``E / Emax`` is
        clamped so ``tan(phi)`` stays finite where the image is nearly black.  Valid: (0, 90)
        (0 flattens every surface; 90 makes ``tan(phi)`` infinite).
    work_size : {"auto", "full"} or tuple of 2 ints
        Size SFS runs at; everything is resized back to the input size.  ``"auto"`` (the
        default): the input size when it is at most :data:`WORK_WIDTH` px wide, else that
        width with the aspect kept (see :meth:`working_size`).  ``"full"``: always the
        input size.  ``(width, height)``: that size; valid: each side an integer >= :data:`MIN_WORK_SIDE`
        and at most :data:`MAX_WORK_PIXELS` pixels in all.
    preprocess, camera :
        See :class:`PreprocessConfig` and :class:`CameraConfig`.
    """

    model: str = "near-light"
    integrator: str = "dct"
    n_levels: int = 10
    max_slant_deg: float = 80.0
    work_size: tuple[int, int] | str = "auto"
    preprocess: PreprocessConfig = field(default_factory=PreprocessConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)

    def __post_init__(self) -> None:
        _require_types(self)
        _require(isinstance(self.preprocess, PreprocessConfig),
                 f"preprocess must be a PreprocessConfig, got {type(self.preprocess).__name__}")
        _require(isinstance(self.camera, CameraConfig),
                 f"camera must be a CameraConfig, got {type(self.camera).__name__}")
        _require(self.model in MODELS, f"model must be one of {', '.join(MODELS)}; got {self.model!r}")
        _require(self.integrator in INTEGRATORS,
                 f"integrator must be one of {', '.join(INTEGRATORS)}; got {self.integrator!r}")
        _require(2 <= self.n_levels <= 64,
                 f"n_levels must be an integer in [2, 64], got {self.n_levels!r}")
        _require(0.0 < self.max_slant_deg < 90.0, f"max_slant_deg must be in (0, 90), got {self.max_slant_deg!r}")
        if isinstance(self.work_size, str):
            _require(self.work_size in WORK_SIZES,
                     f"work_size must be {' or '.join(map(repr, WORK_SIZES))} or two integers WIDTH,HEIGHT; "
                     f"got {self.work_size!r}")
        else:
            _require(isinstance(self.work_size, tuple) and len(self.work_size) == 2
                     and all(isinstance(v, int) and v >= MIN_WORK_SIDE for v in self.work_size),
                     f"work_size must be 'auto', 'full' or two integers WIDTH,HEIGHT >= {MIN_WORK_SIDE}, "
                     f"got {self.work_size!r}")
            _require(self.work_size[0] * self.work_size[1] <= MAX_WORK_PIXELS,
                     f"work_size {self.work_size[0]}x{self.work_size[1]} is over the cap of {MAX_WORK_PIXELS} "
                     f"pixels (3840x2160); pass a smaller size, or 'auto'")

    def working_size(self, height: int, width: int) -> tuple[int, int]:
        """``(width, height)`` SFS runs at for an input of ``height`` x ``width`` pixels.

        ``"auto"`` keeps the aspect ratio: the height is rounded, and at least
        :data:`MIN_WORK_SIDE` (or the input height, when that is smaller).
        """
        if self.work_size == "full" or (self.work_size == "auto" and width <= WORK_WIDTH):
            return width, height
        if self.work_size == "auto":
            return WORK_WIDTH, max(round(height * WORK_WIDTH / width), min(height, MIN_WORK_SIDE))
        return self.work_size
