"""NavConfig: every check rejects its bad value with the value quoted."""

from __future__ import annotations

import numpy as np
import pytest

from nav.config import _CEILINGS, NavConfig
from nav.errors import NavConfigError
from nav.filter import SteeringFilter


def test_defaults_are_valid():
    NavConfig()


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("deep_fraction", 0.0),
        ("deep_fraction", 1.0),
        ("depth_offset", -0.5),
        ("darkness_weight", 1.5),
        ("min_support", 0.0),
        ("saturation_level", 1.5),
        ("bend_slope", -0.1),
        ("process_noise", 0.0),
        ("process_noise_max", 10.0),
        ("nis_window", 0),
        ("nis_window", 1.5),
        ("coast_velocity_decay_s", 0.0),
        ("blur_agreement", 1.5),
        ("initial_velocity_std", -1.0),
        ("measurement_noise", 0.0),
        ("gate_chi2", 0.0),
        ("max_gated", 0),
        ("max_gated", 2.5),
        ("overexposed_floor", 0.0),
        ("overexposed_floor", 1.5),
        ("overexposed_release", 0.0),
        ("overexposed_release", 0.2),
        ("advance_max_saturated", -0.1),
        ("advance_max_saturated", 1.5),
        ("advance_settle_frames", -1),
        ("advance_settle_frames", 2.0),
        ("reset_gap_s", 0.0),
        ("min_confidence", 1.2),
        ("advance_radius", 0.0),
        ("advance_confidence", -0.1),
        ("confidence_margin", -0.01),
        ("confidence_margin", 0.5),
    ],
)
def test_bad_value_is_rejected_and_quoted(field, value):
    with pytest.raises(NavConfigError, match=field) as info:
        NavConfig(**{field: value})
    assert repr(value) in str(info.value)


@pytest.mark.parametrize(("field", "threshold"), [("min_confidence", 0.95), ("advance_confidence", 0.95)])
def test_threshold_plus_margin_above_one_is_rejected_and_quoted(field, threshold):
    # A band reaching past 1 could never be entered: no frame valid, or no advance ever.
    with pytest.raises(NavConfigError, match=f"{field} \\+ confidence_margin") as info:
        NavConfig(**{field: threshold, "confidence_margin": 0.1})
    assert f"{field}={threshold!r}" in str(info.value) and "confidence_margin=0.1" in str(info.value)


@pytest.mark.parametrize("field", sorted(_CEILINGS))
def test_a_finite_but_absurd_value_is_rejected_and_quoted(field):
    # 1e308 is finite, but its square is not: measurement_noise=1e308 crashed the filter with an
    # OverflowError traceback on the first frame.
    with pytest.raises(NavConfigError, match=f"{field} must be <=") as info:
        NavConfig(**{field: 1e308})
    assert "1e+308" in str(info.value)


def test_the_filter_stays_finite_with_every_setting_at_its_ceiling():
    # The ceilings are safe: at all of them at once the filter's state and covariance stay finite
    # through measurements, coasting over an hour's gap and a re-initialization.
    config = NavConfig(**{name: type(getattr(NavConfig(), name))(ceiling) for name, ceiling in _CEILINGS.items()
                          if name not in ("blur_sharpness",)})
    filt = SteeringFilter(config)
    now_ns = 0
    for i in range(50):
        now_ns += 33_333_333 if i != 25 else 3_599 * 10**9
        step = filt.step(None if i % 7 == 3 else np.array([0.3, -0.2]), timestamp_ns=now_ns)
        assert np.all(np.isfinite(filt.covariance))
        assert np.all(np.isfinite(step.position)) and np.all(np.isfinite(step.velocity))
