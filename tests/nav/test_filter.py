"""SteeringFilter on synthetic measurement sequences with known truth."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from filterpy.common import Q_continuous_white_noise

from nav.config import NavConfig
from nav.errors import NavInputError, NavTimestampError
from nav.filter import SteeringFilter

FPS = 30.0
FRAME_NS = int(1e9 / FPS)


def _fixed(config: NavConfig) -> NavConfig:
    """``config`` with a constant process noise, an undamped coast and a gated step extrapolated: the plain
    constant-velocity filter."""
    return dataclasses.replace(config, process_noise_max=config.process_noise, coast_velocity_decay_s=1e30,
                               gated_prediction="extrapolate", max_rollback=0)


def _assert_covariance_ok(filt: SteeringFilter) -> None:
    P = filt.covariance
    assert np.array_equal(P, P.T), "P must stay exactly symmetric"
    assert np.linalg.eigvalsh(P).min() >= -1e-12, "P must stay positive semi-definite"


def _track(filt, times_s, truth, rng, sigma):
    estimates, steps = [], []
    for t, p in zip(times_s, truth, strict=True):
        z = p + rng.normal(0.0, sigma, 2)
        step = filt.step(z, timestamp_ns=round(t * 1e9))
        _assert_covariance_ok(filt)
        estimates.append(step.position)
        steps.append(step)
    return np.array(estimates), steps


def test_constant_velocity_target_tracked_without_lag():
    # A constant-velocity target is inside the model: after convergence the CV filter has no
    # steady-state lag (|mean error| < 0.01) and averages the noise: the RMS error is below
    # 0.7 sigma and below the filter's own reported position sigma (which also budgets for
    # process noise this truth does not have).
    config = NavConfig(measurement_noise=0.03, process_noise=0.2)
    filt = SteeringFilter(config)
    rng = np.random.default_rng(0)
    t = np.arange(300) / FPS
    truth = np.array([-0.4, 0.3]) + t[:, None] * np.array([0.3, -0.2])
    estimates, steps = _track(filt, t, truth, rng, sigma=config.measurement_noise)
    error = estimates[60:] - truth[60:]
    assert np.all(np.abs(error.mean(axis=0)) < 0.01)
    rms = np.sqrt((error**2).mean())
    assert rms < 0.7 * config.measurement_noise
    assert rms < np.sqrt(filt.covariance[0, 0])
    assert not any(s.gated for s in steps[60:])


def test_filter_is_consistent_on_its_own_model():
    # Truth drawn from the filter's own model (white acceleration of the configured spectral
    # density, measurement noise sigma): the NIS is chi-square with 2 dof, mean 2 (bound
    # 1.7..2.3 over 1000 steps), and the reported position variance matches the actual
    # squared error (ratio 0.75..1.33).
    config = NavConfig(measurement_noise=0.03, process_noise=1.0)
    filt = SteeringFilter(config)
    rng = np.random.default_rng(4)
    dt = 1.0 / FPS
    n = 1060
    accel = rng.normal(0.0, np.sqrt(config.process_noise / dt), (n, 2))
    velocity = np.cumsum(accel * dt, axis=0)
    truth = np.cumsum(velocity * dt, axis=0)
    t = np.arange(n) * dt
    estimates, steps = _track(filt, t, truth, rng, sigma=config.measurement_noise)
    nis = np.array([s.nis for s in steps[60:]])
    assert 1.7 < nis.mean() < 2.3
    squared_error = ((estimates[60:] - truth[60:]) ** 2).mean()
    reported = filt.covariance[[0, 2], [0, 2]].mean()
    assert 0.75 < squared_error / reported < 1.33


def test_variable_dt_and_dropped_frames_keep_tracking():
    # Frame times jitter by +-30 % and 30 % of frames never arrive: with F and Q built from
    # each dt the filter still tracks a constant-velocity target within 0.8 sigma RMS.
    config = NavConfig(measurement_noise=0.03, process_noise=0.2)
    filt = SteeringFilter(config)
    rng = np.random.default_rng(1)
    t = np.arange(400) / FPS + rng.uniform(-0.3, 0.3, 400) / FPS
    t = t[rng.uniform(size=400) > 0.3]
    truth = np.array([0.5, -0.5]) + t[:, None] * np.array([-0.25, 0.25])
    estimates, _ = _track(filt, t, truth, rng, sigma=config.measurement_noise)
    error = estimates[40:] - truth[40:]
    assert np.sqrt((error**2).mean()) < 0.8 * config.measurement_noise


def test_longer_dt_predicts_with_more_uncertainty():
    # Q and F come from dt: the predicted position variance after a 0.2 s gap exceeds the
    # one after 0.033 s from the same posterior.
    variances = []
    for gap_ns in (FRAME_NS, 6 * FRAME_NS):
        filt = SteeringFilter(NavConfig())
        filt.step(np.array([0.1, 0.1]), timestamp_ns=0)
        filt.step(np.array([0.1, 0.1]), timestamp_ns=FRAME_NS)
        filt.step(None, timestamp_ns=FRAME_NS + gap_ns)
        variances.append(filt.covariance[0, 0])
    assert variances[1] > variances[0]


def test_single_outlier_is_gated_and_does_not_move_the_state():
    config = NavConfig(measurement_noise=0.02, process_noise=30.0)
    filt = SteeringFilter(config)
    rng = np.random.default_rng(2)
    truth = np.array([0.2, -0.1])
    for k in range(60):
        filt.step(truth + rng.normal(0, 0.02, 2), timestamp_ns=k * FRAME_NS)
    step = filt.step(truth + np.array([0.8, 0.6]), timestamp_ns=60 * FRAME_NS)
    assert step.gated and step.coasting
    assert step.nis > config.gate_chi2
    assert np.linalg.norm(step.position - truth) < 0.02
    after = filt.step(truth, timestamp_ns=61 * FRAME_NS)
    assert not after.gated


def test_gate_cannot_lock_out_forever():
    # The lumen really jumps (the tip swung): after max_gated rejections the filter
    # re-initializes on the measurement and follows the new position (a constant process noise:
    # the adaptive one lets a persistent jump through sooner, see the swing tests below).
    config = _fixed(NavConfig(measurement_noise=0.02, process_noise=30.0, max_gated=4))
    filt = SteeringFilter(config)
    for k in range(60):
        filt.step(np.array([-0.5, 0.0]), timestamp_ns=k * FRAME_NS)
    new_position = np.array([0.5, 0.4])
    steps = [filt.step(new_position, timestamp_ns=(60 + k) * FRAME_NS) for k in range(8)]
    assert [s.gated for s in steps[: config.max_gated - 1]] == [True] * (config.max_gated - 1)
    reacquired = steps[config.max_gated - 1]
    assert reacquired.reset and not reacquired.gated
    assert np.allclose(reacquired.position, new_position)
    assert not any(s.gated for s in steps[config.max_gated :])
    _assert_covariance_ok(filt)


def test_missing_measurements_coast_then_recover():
    # 10 frames without measurement: predict-only along the estimated velocity (error within
    # 3 reported sigma after 0.33 s of coasting), the position variance grows every frame, and the
    # first measurement afterwards is accepted, not gated.
    config = NavConfig(measurement_noise=0.02, process_noise=0.2)
    filt = SteeringFilter(config)
    rng = np.random.default_rng(3)
    velocity = np.array([0.2, 0.1])
    for k in range(90):
        filt.step(np.array([-0.3, -0.2]) + k / FPS * velocity + rng.normal(0, 0.02, 2), timestamp_ns=k * FRAME_NS)
    variances = []
    for k in range(90, 100):
        step = filt.step(None, timestamp_ns=k * FRAME_NS)
        assert step.coasting and not step.gated and np.isnan(step.nis)
        variances.append(filt.covariance[0, 0])
        _assert_covariance_ok(filt)
    truth = np.array([-0.3, -0.2]) + 99 / FPS * velocity
    sigma = np.sqrt(filt.covariance[[0, 2], [0, 2]])
    assert np.all(np.abs(step.position - truth) < 3 * sigma)
    assert np.linalg.norm(step.position - truth) < 0.1
    assert np.all(np.diff(variances) > 0)
    recovered = filt.step(truth + velocity / FPS, timestamp_ns=100 * FRAME_NS)
    assert not recovered.coasting and not recovered.gated


def test_no_state_before_first_measurement():
    filt = SteeringFilter(NavConfig())
    step = filt.step(None, timestamp_ns=0)
    assert not filt.initialized and np.all(np.isnan(step.position)) and step.coasting


def test_long_gap_resets_on_the_next_measurement():
    config = NavConfig(reset_gap_s=0.5)
    filt = SteeringFilter(config)
    for k in range(30):
        filt.step(np.array([-0.5, -0.5]), timestamp_ns=k * FRAME_NS)
    step = filt.step(np.array([0.6, 0.6]), timestamp_ns=29 * FRAME_NS + int(0.6e9))
    assert step.reset and not step.gated
    assert np.allclose(step.position, [0.6, 0.6])


def test_long_coast_forgets_the_state():
    config = NavConfig(reset_gap_s=0.5)
    filt = SteeringFilter(config)
    filt.step(np.array([0.2, 0.2]), timestamp_ns=0)
    steps = [filt.step(None, timestamp_ns=k * FRAME_NS) for k in range(1, 20)]
    assert not filt.initialized
    assert sum(s.reset for s in steps) == 1
    assert np.all(np.isnan(steps[-1].position))


def test_rejects_non_increasing_timestamp():
    filt = SteeringFilter(NavConfig())
    filt.step(None, timestamp_ns=100)
    with pytest.raises(NavTimestampError, match="must increase"):
        filt.step(None, timestamp_ns=100)


def test_rejects_float_timestamp():
    with pytest.raises(NavInputError, match="integer"):
        SteeringFilter(NavConfig()).step(None, timestamp_ns=1.5)


def test_rejects_measurement_of_wrong_shape():
    with pytest.raises(NavInputError, match="two finite numbers"):
        SteeringFilter(NavConfig()).step(np.zeros(3), timestamp_ns=0)


def test_rejects_nan_measurement():
    with pytest.raises(NavInputError, match="two finite numbers"):
        SteeringFilter(NavConfig()).step(np.array([np.nan, 0.0]), timestamp_ns=0)


def test_prediction_adds_the_exact_white_acceleration_noise():
    # P after coasting steps of changing dt equals F P F^T + Q with filterpy's Q_continuous_white_noise
    # for each dt (the filter writes F and Q in place; no dt may leak into the next step).
    config = _fixed(NavConfig())
    filt = SteeringFilter(config)
    filt.step(np.array([0.1, -0.2]), timestamp_ns=0)
    expected = filt.covariance
    now_ns = 0
    for dt_ns in (FRAME_NS, 3 * FRAME_NS, FRAME_NS // 2):
        now_ns += dt_ns
        filt.step(None, timestamp_ns=now_ns)
        dt = dt_ns * 1e-9
        F = np.kron(np.eye(2), np.array([[1.0, dt], [0.0, 1.0]]))
        Q = Q_continuous_white_noise(dim=2, dt=dt, spectral_density=config.process_noise, block_size=2)
        expected = F @ expected @ F.T + Q
        np.testing.assert_allclose(filt.covariance, expected, rtol=1e-12, atol=0.0)


def _nis_offset(config: NavConfig, nis: float) -> float:
    """x offset of a measurement one frame after initialization at the origin whose NIS is ``nis``.

    After the first predict over dt, the x variance is sigma^2 + dt^2 v0^2 + q dt^3 / 3 (constant
    velocity, exact white acceleration); the innovation variance adds sigma^2.
    """
    dt = FRAME_NS * 1e-9
    sigma2 = config.measurement_noise**2
    s_xx = sigma2 + dt**2 * config.initial_velocity_std**2 + config.process_noise * dt**3 / 3.0 + sigma2
    return float(np.sqrt(nis * s_xx))


@pytest.mark.parametrize(("nis", "gated"), [(13.0, False), (14.5, True)])
def test_gate_boundary_at_the_default_chi2(nis, gated):
    # The default gate 13.8 (chi-square, 2 dof, 99.9 %): NIS 13 passes, 14.5 is rejected.  A gate
    # three times as wide (41.4) would accept 14.5, so this test pins the gate's value (with a
    # constant process noise: the adaptive one first asks whether the largest would expect it).
    config = _fixed(NavConfig())
    assert config.gate_chi2 == 13.8
    filt = SteeringFilter(config)
    filt.step(np.array([0.0, 0.0]), timestamp_ns=0)
    step = filt.step(np.array([_nis_offset(config, nis), 0.0]), timestamp_ns=FRAME_NS)
    assert step.nis == pytest.approx(nis, rel=1e-9)
    assert step.gated is gated
    assert step.coasting is gated


def test_predicted_position_extrapolates_without_changing_the_state():
    filt = SteeringFilter(NavConfig())
    assert filt.predicted_position(0) is None
    filt.step(np.array([0.1, -0.2]), timestamp_ns=0)
    before = filt.covariance
    assert filt.predicted_position(FRAME_NS) == pytest.approx((0.1, -0.2))
    assert filt.predicted_position(0) is None
    assert np.array_equal(filt.covariance, before)


def test_predict_and_update_match_filterpy_step_by_step():
    # The numpy predict/update (nav.filter._LinearKalman) against filterpy's KalmanFilter, the
    # reference it replaced for start-up time: a tracked sequence with coasting stretches, changing
    # dt and a gated outlier, both fed the same F, Q, z and R; states and covariances agree at
    # every step to round-off (a constant process noise and an undamped coast, the F and Q built here).
    from filterpy.kalman import KalmanFilter

    config = _fixed(NavConfig())
    filt = SteeringFilter(config)
    reference = KalmanFilter(dim_x=4, dim_z=2)
    reference.H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
    rng = np.random.default_rng(11)
    now_ns, last_ns, compared = 0, None, 0
    for i in range(200):
        now_ns += int(rng.choice([FRAME_NS, 2 * FRAME_NS, FRAME_NS // 2]))
        z = None if 50 <= i < 56 else np.array([0.5 * np.sin(i / 20), 0.3 * np.cos(i / 15)]) + rng.normal(0, 0.02, 2)
        if i == 120:
            z = np.array([0.9, -0.9])  # an outlier the gate rejects
        step = filt.step(z, timestamp_ns=now_ns)
        if i == 0:
            reference.x = np.array([[z[0]], [0.0], [z[1]], [0.0]])
            reference.P = filt.covariance
        else:
            dt = (now_ns - last_ns) * 1e-9
            F = np.kron(np.eye(2), np.array([[1.0, dt], [0.0, 1.0]]))
            Q = Q_continuous_white_noise(dim=2, dt=dt, spectral_density=config.process_noise, block_size=2)
            reference.predict(F=F, Q=Q)
            reference.P = 0.5 * (reference.P + reference.P.T)
            if z is not None and not step.gated:
                reference.update(z, R=np.eye(2) * config.measurement_noise**2)
                reference.P = 0.5 * (reference.P + reference.P.T)
        last_ns = now_ns
        assert not step.reset
        assert step.gated == (i == 120)
        np.testing.assert_allclose(step.position, reference.x[[0, 2], 0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(step.velocity, reference.x[[1, 3], 0], rtol=0, atol=1e-10)
        np.testing.assert_allclose(filt.covariance, reference.P, rtol=1e-10, atol=1e-15)
        compared += 1
    assert compared == 200


def _swing(config: NavConfig) -> tuple[SteeringFilter, np.ndarray, list]:
    """60 steady frames at x -0.3, a swing to +0.3 in 3 frames (the rendered families' fast swing), 20 held."""
    filt = SteeringFilter(config)
    rng = np.random.default_rng(7)
    truth = np.concatenate([np.full(60, -0.3), [-0.1, 0.1, 0.3], np.full(20, 0.3)])
    steps = [filt.step(np.array([x, 0.0]) + rng.normal(0.0, 0.01, 2), timestamp_ns=k * FRAME_NS)
             for k, x in enumerate(truth)]
    return filt, truth, steps


def test_fast_swing_is_followed_not_gated():
    # A swing of 0.6 in 3 frames is far beyond the steady process noise (NIS > the gate), but
    # within what process_noise_max expects: the adaptive filter follows it at once (no frame
    # gated; 0.05 of the truth by the swing's last frame), while the constant-noise filter gates
    # it and is still off by more than 0.2 on that frame (a floor of 30).
    config = NavConfig(measurement_noise=0.02, process_noise=30.0)
    _, truth, steps = _swing(config)
    assert not any(s.gated for s in steps)
    assert abs(steps[62].position[0] - truth[62]) < 0.05
    _, _, fixed_steps = _swing(_fixed(config))
    assert any(s.gated for s in fixed_steps[60:63])
    assert abs(fixed_steps[62].position[0] - truth[62]) > 0.2


def test_process_noise_returns_to_its_floor_when_steady():
    # Raised by the swing's innovations, the process noise halves per consistent measurement back to
    # NavConfig.process_noise within 10 frames of the swing's end; steady tracking never raises it
    # past 8 times the floor (a floor of 30).
    config = NavConfig(measurement_noise=0.02, process_noise=30.0)
    filt = SteeringFilter(config)
    rng = np.random.default_rng(8)
    levels = []
    for k in range(60):
        filt.step(np.array([-0.3, 0.0]) + rng.normal(0.0, 0.02, 2), timestamp_ns=k * FRAME_NS)
        levels.append(filt.process_noise)
    assert max(levels[10:]) <= 8 * config.process_noise
    filt, _, _ = _swing(config)
    assert filt.process_noise == config.process_noise
    filt = SteeringFilter(config)
    for k, x in enumerate([-0.3] * 30 + [-0.1, 0.1, 0.3]):
        filt.step(np.array([x, 0.0]), timestamp_ns=k * FRAME_NS)
    assert filt.process_noise > config.process_noise
    for k in range(33, 43):
        filt.step(np.array([0.3, 0.0]), timestamp_ns=k * FRAME_NS)
    assert filt.process_noise == config.process_noise


def test_coasting_relaxes_the_velocity():
    # A target moving at 0.6 units/s, then 30 frames (1 s) without measurement: the coast's velocity
    # decays as exp(-t / coast_velocity_decay_s) and the position travels at most v tau, where the
    # undamped filter carries on along v t.
    config = NavConfig(measurement_noise=0.01, reset_gap_s=2.0)
    velocity = 0.6
    results = {}
    for name, cfg in (("damped", config), ("undamped", _fixed(config))):
        filt = SteeringFilter(cfg)
        for k in range(60):
            filt.step(np.array([-0.5 + velocity * k / FPS, 0.0]), timestamp_ns=k * FRAME_NS)
        start = filt.step(None, timestamp_ns=60 * FRAME_NS)
        for k in range(61, 90):
            end = filt.step(None, timestamp_ns=k * FRAME_NS)
        results[name] = (start, end)
    start, end = results["damped"]
    tau = config.coast_velocity_decay_s
    assert end.velocity[0] == pytest.approx(start.velocity[0] * np.exp(-29 / FPS / tau), rel=1e-6)
    assert end.position[0] - start.position[0] <= velocity * tau * 1.05
    start, end = results["undamped"]
    assert end.position[0] - start.position[0] == pytest.approx(velocity * 29 / FPS, rel=0.05)


def _jump_and_back(config: NavConfig) -> list:
    """30 steady frames at (0.1, 0), one frame whose point leaps to (0.8, 0), then 10 frames back at (0.1, 0)."""
    filt = SteeringFilter(config)
    rng = np.random.default_rng(5)
    truth = np.array([0.1, 0.0])
    points = [truth + rng.normal(0.0, 0.01, 2) for _ in range(30)] + [np.array([0.8, 0.0])]
    points += [truth + rng.normal(0.0, 0.01, 2) for _ in range(10)]
    return [filt.step(z, timestamp_ns=(k + 1) * FRAME_NS) for k, z in enumerate(points)]


def test_a_one_frame_leap_is_taken_back_when_the_point_returns():
    # A noisy lumen point (fresh5, behind a black instrument) leaps for one frame and comes back.  The
    # leap fits the swing test, so it is followed; the way back fails the gate against the state the
    # leap left (tests below).  Tested against the state before the leap it passes: the leap is taken
    # back (max_rollback 1) and the command is on the lumen again on the return frame.
    steps = _jump_and_back(NavConfig())
    assert not steps[30].gated and steps[30].position[0] > 0.3  # the leap was followed (a swing)
    assert not any(s.gated for s in steps[31:])
    assert all(abs(s.position[0] - 0.1) < 0.05 for s in steps[31:])


def test_without_roll_back_the_gated_return_leaves_the_command_on_the_leap():
    # The same with max_rollback 0 and the gated step extrapolated (the filter before the roll-back):
    # the return is gated and the command carries the leap's velocity on, off the lumen.
    old = dataclasses.replace(NavConfig(), max_rollback=0, gated_prediction="extrapolate")
    steps = _jump_and_back(old)
    assert steps[31].gated
    assert steps[31].position[0] > 1.0  # carried out of the image (x > 1)


def test_a_gated_step_holds_the_position_instead_of_extrapolating_the_velocity():
    # gated_prediction 'hold': a gated step coasts from the previous state with the velocity dropped, so the
    # command stays where the last accepted measurement left it; 'extrapolate' carries it on.
    no_rollback = dataclasses.replace(NavConfig(), max_rollback=0)
    held = _jump_and_back(no_rollback)
    extrapolated = _jump_and_back(dataclasses.replace(no_rollback, gated_prediction="extrapolate"))
    assert held[31].gated and extrapolated[31].gated
    np.testing.assert_allclose(held[31].position, held[30].position, atol=1e-12)
    np.testing.assert_allclose(held[31].velocity, 0.0, atol=1e-12)
    assert extrapolated[31].position[0] > held[31].position[0] + 0.1
