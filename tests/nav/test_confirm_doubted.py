"""NavConfig.confirm_doubted: a doubted first frame of a swing, confirmed by the confident frame after it.

The steering filter on a known lumen track (normalized image x; y held at 0): the lumen sits at ``START`` and
swings to ``END`` in one frame.  The swing's first frame is measured part of the way, at ``FIRST``, and doubted
(``noise_scale`` 8.3: confidence 0.06 under ``confidence_noise_reference`` 0.5 and ``confidence_noise_floor``, as
fresh11 clip 10305's frame 147, docs/accuracy.md round 15); the frames after it at ``END``, confident.  A state
that stays near ``START`` on the confident frames lags the swing.
"""

from __future__ import annotations

import numpy as np

from nav.config import NavConfig
from nav.filter import SteeringFilter

FRAME_NS = 33_333_333
START, FIRST, END = -0.55, -0.10, 0.65
DOUBTED = 0.5 / 0.06


def _track(config: NavConfig, measurements: list[tuple[float, float]]) -> list:
    steering = SteeringFilter(config)
    return [steering.step(np.array([x, 0.0]), timestamp_ns=k * FRAME_NS, noise_scale=scale)
            for k, (x, scale) in enumerate(measurements)]


def test_a_doubted_first_frame_of_a_swing_is_followed_once_confirmed():
    measurements = [(START, 1.0)] * 20 + [(FIRST, DOUBTED)] + [(END, 1.0)] * 3
    new, old = _track(NavConfig(), measurements), _track(NavConfig(confirm_doubted=False), measurements)
    for steps in (new, old):
        assert abs(steps[19].position[0] - START) < 0.01
        # The doubted frame is taken, a share of the way: the state moves less than 0.05 of the 0.45 leap.
        assert not steps[20].gated and abs(steps[20].position[0] - START) < 0.05
    # Without the rule the first confident frame at END is gated: the state stays over 1.1 off the lumen.
    assert old[21].gated and abs(old[21].position[0] - END) > 1.1
    # With it that frame confirms the doubted one: both are taken, the state within 0.1 of the lumen.
    assert not new[21].gated and abs(new[21].position[0] - END) < 0.1
    # Two frames on, both are within 0.1 of it.
    assert all(abs(s[23].position[0] - END) < 0.1 for s in (new, old))


def test_without_a_doubted_measurement_the_filter_is_unchanged():
    rng = np.random.default_rng(15)
    track = np.concatenate([np.full(30, -0.4), np.linspace(-0.4, 0.6, 3), np.full(30, 0.6)])
    measurements = [(float(x + rng.normal(0.0, 0.05)), 1.0) for x in track]
    measurements[10] = (0.5, 1.0)  # a one-frame leap, rolled back the same way with and without the rule
    new, old = _track(NavConfig(), measurements), _track(NavConfig(confirm_doubted=False), measurements)
    assert [(tuple(s.position), s.gated, s.nis) for s in new] == [(tuple(s.position), s.gated, s.nis) for s in old]
    assert abs(new[11].position[0] - track[11]) < 0.15
