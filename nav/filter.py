"""Kalman filter on the steering point: where the lumen sits in the image, and how it moves.

State ``[x, vx, y, vy]`` in normalized image coordinates (x right, y down, -1..1 over half
width and height) and their rates per second; a constant-velocity model driven by white
acceleration.  ``F`` and ``Q`` are set from each frame's ``dt``, taken from the frame
timestamps (never a clock), with ``Q`` in the exact discretized white-acceleration form
(the one ``filterpy.common.Q_continuous_white_noise`` builds: ``q [[dt^3/3, dt^2/2], [dt^2/2, dt]]``
per axis), written in place into two arrays the filter keeps: building them with filterpy's helpers
(``np.kron``, ``scipy.linalg.block_diag``) took 2.5 times as long as filterpy's predict and update.

The predict and update are the textbook linear Kalman equations in numpy (:class:`_LinearKalman`),
not filterpy's :class:`~filterpy.kalman.KalmanFilter`: importing ``filterpy.kalman`` pulls in
``scipy.stats``, ``scipy.linalg`` and ``scipy.ndimage`` for its other filters and took 1.0-1.6 s
here, against 0.15 s for ``import numpy, cv2``: most of the time to the first steering
command (issue #14; ``benchmarks/bench_perf.py --only ratios``). filterpy stays the reference:
``tests/nav/test_filter.py`` runs both on the same random sequences and asserts equal states and
covariances step by step.

Around that filter:

* ``R = sigma^2 I`` in the gate whatever the measurement's confidence, and in the update too for a
  confident one; a doubted one (confidence under ``NavConfig.confidence_noise_reference``) is weighed by
  ``R = (sigma c_ref / max(c, c_floor))^2 I`` in the update (``step``'s ``noise_scale``, set by the navigator:
  see ``NavConfig.confidence_noise_floor``), so a leap of the raw point to a region it doubts moves the state
  a share of the way; when the next, confident measurement fails the gate there and passes it once the doubted
  one is taken in full, the doubted one was a swing's first frame and both are taken
  (``NavConfig.confirm_doubted``).  The navigator offers every frame that
  passed the quality gates and has a region, and the confidence decides only whether the command
  is ``valid`` (``min_confidence`` with its hysteresis) and may advance.  Offering only the valid
  ones left the steering on a stale prediction through low-confidence stretches (on the rendered
  tuning-occluded family, benchmarks/bench_nav.py: steering p90 46.2 deg against 19.7 when all are
  offered; the tuning family unchanged).  The lumen confidence ranks how lumen-like the deep region looks, not
  how noisy its centroid is: on the rendered elbow (benchmarks/bench_nav.py)
  the raw lumen's frame-to-frame step does not correlate with it (Spearman -0.03, near-light
  model), while it swings from 0.2 to 1 between consecutive frames.  ``R = (sigma /
  confidence)^2`` turned those swings into 25-fold swings of ``R``: the filter lagged through
  the low-confidence frames and jumped on the next confident one.  With the default noises the
  steering ray's second-difference p90 is 1.05 deg with that ``R`` and 0.77 with a constant
  one, the p90 error with the lumen in view 15.1 against 13.3 deg.
* A chi-square gate on the normalized innovation squared ``NIS = y^T S^-1 y``,
  ``S = H P H^T + R``, rejects outliers before they reach the state.  After ``max_gated``
  consecutive rejections the filter re-initializes on the measurement: the scene really
  moved (the tip swung to another wall), and a gate that rejects forever would steer on a
  stale prediction.  A gated step holds the last position with the velocity dropped
  (``NavConfig.gated_prediction``): the measurement disagreed with the prediction, so its velocity is
  suspect, and extrapolating it carried the command out of the image after a one-frame leap of the
  point (fresh5).  And a gated measurement is tested again against the state before the last accepted
  one (``NavConfig.max_rollback``): within the gate there, the last one was the outlier, a leap the
  point made for one frame, and it is taken back.
* The process noise adapts to the innovations (issue #13's lag on fast swings).  A constant
  noise is either smooth and late into a swing (gated as an outlier for up to ``max_gated``
  frames, then a jump) or quick and noisy.  Here ``NavConfig.process_noise`` is the floor, used
  while the NIS is what the filter expects; a measurement beyond the gate under the current noise
  is tested again under ``process_noise_max``: within the gate there, it is a swing, followed at
  once with that noise, otherwise an outlier, gated.  When the NIS of the last ``nis_window``
  measurements sums above its chi-square 95 % quantile (Wilson-Hilferty), the noise is multiplied
  by their mean over its expectation, 2 (at least doubled); after each measurement within it, it
  halves back toward the floor (the adjustable process noise of Bar-Shalom, Li & Kirubarajan 2001, ch. 11,
  for manoeuvring targets).
* Frames without a usable measurement only predict (coasting), with the velocity relaxing to
  zero (time constant ``coast_velocity_decay_s``): a swing rarely goes on unseen, and carrying
  the last velocity on drifted the command off the lumen.  When nothing has been
  accepted for longer than ``reset_gap_s`` the state is forgotten and the next measurement
  starts afresh.
* The update uses the Joseph form ``P = (I - KH) P (I - KH)^T + K R K^T``, as filterpy 2.0's
  ``KalmanFilter.update`` does, which keeps ``P`` positive semi-definite for any gain; ``P``
  is re-symmetrized after each step against round-off.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nav.config import NavConfig
from nav.errors import NavInputError, NavTimestampError

#: One-sided standard-normal quantile of the NIS test that raises the process noise (95 %).
_ADAPT_QUANTILE_Z = 1.645
#: Per measurement within expectation, the adapted process noise shrinks by this factor toward its floor.
_ADAPT_DECAY = 0.5


def _chi2_quantile(dof: int, z: float) -> float:
    """Chi-square quantile with ``dof`` degrees of freedom at standard-normal quantile ``z`` (Wilson-Hilferty)."""
    c = 2.0 / (9.0 * dof)
    return dof * (1.0 - c + z * math.sqrt(c)) ** 3


#: Measurement matrix: the filter observes the lumen position (x, y) of the state [x, vx, y, vy].
_H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])


class _LinearKalman:
    """The linear Kalman filter's state and its two steps, as filterpy's ``KalmanFilter`` has them.

    ``x`` is a column ``(n, 1)`` and ``P`` its covariance; :meth:`predict` and :meth:`update`
    follow ``filterpy.kalman.KalmanFilter.predict`` (``x = F x``, ``P = F P F^T + Q``) and
    ``update`` (gain ``K = P H^T S^-1``, Joseph-form covariance) for a measurement ``z`` with
    covariance ``R``.
    """

    def __init__(self, dim_x: int, H: np.ndarray) -> None:
        self.x = np.zeros((dim_x, 1))
        self.P = np.eye(dim_x)
        self.H = H
        self._I = np.eye(dim_x)

    def predict(self, F: np.ndarray, Q: np.ndarray) -> None:
        self.x = F @ self.x
        self.P = F @ self.P @ F.T + Q

    def update(self, z: np.ndarray, R: np.ndarray) -> None:
        H, P = self.H, self.P
        PHT = P @ H.T
        S = H @ PHT + R
        # K = P H^T S^-1, solved rather than inverted: S is symmetric, so K^T = S^-1 (P H^T)^T.
        K = np.linalg.solve(S, PHT.T).T
        self.x = self.x + K @ (z.reshape(-1, 1) - H @ self.x)
        I_KH = self._I - K @ H
        self.P = I_KH @ P @ I_KH.T + K @ R @ K.T


@dataclass(frozen=True, slots=True)
class FilterStep:
    """What one :meth:`SteeringFilter.step` did.

    Attributes
    ----------
    position : ndarray, shape (2,)
        Filtered lumen position ``(x, y)`` (normalized image coordinates); NaN while the
        filter has no state (before the first measurement, after a reset).
    velocity : ndarray, shape (2,)
        Its rate (normalized units / s); NaN without state.
    nis : float
        Normalized innovation squared of the offered measurement; NaN when none was offered
        or the filter (re-)initialized on it.
    gated : bool
        The measurement was rejected by the chi-square gate.
    coasting : bool
        The filter only predicted (no usable measurement, or it was gated).
    reset : bool
        The filter forgot its state on this step (long gap) or re-initialized on the
        measurement (gate lock-out broken).
    """

    position: np.ndarray
    velocity: np.ndarray
    nis: float
    gated: bool
    coasting: bool
    reset: bool


class SteeringFilter:
    """Gated, coasting constant-velocity Kalman filter on the lumen position.

    Parameters
    ----------
    config : NavConfig
        ``process_noise``, ``process_noise_max``, ``nis_window``, ``coast_velocity_decay_s``,
        ``initial_velocity_std``, ``measurement_noise``, ``gate_chi2``, ``max_gated`` and
        ``reset_gap_s`` are used.
    """

    def __init__(self, config: NavConfig) -> None:
        self._config = config
        self._kf = _LinearKalman(4, _H)
        # Transition and process noise of the last dt, state order [x, vx, y, vy]; see _predict.
        self._F = np.eye(4)
        self._Q = np.zeros((4, 4))
        self._initialized = False
        self._last_ns: int | None = None
        self._last_accepted_ns: int | None = None
        self._n_gated = 0
        # Innovation-adaptive process noise: the spectral density in use and the last NIS values.
        self._q = config.process_noise
        self._recent_nis: list[float] = []
        # (x, P, q, recent NIS, its time) before the last step, when that step accepted a measurement.
        self._undo: tuple | None = None
        # This step's measurement standard deviation over measurement_noise (step's noise_scale).
        self._noise_scale = 1.0
        # The last accepted measurement and its noise_scale, when that was over 1 (NavConfig.confirm_doubted).
        self._doubted: np.ndarray | None = None

    @property
    def initialized(self) -> bool:
        """True while the filter holds a state."""
        return self._initialized

    @property
    def process_noise(self) -> float:
        """The process noise spectral density in use (``NavConfig.process_noise`` when steady)."""
        return self._q

    @property
    def covariance(self) -> np.ndarray:
        """State covariance ``P``, shape (4, 4), order ``[x, vx, y, vy]`` (a copy)."""
        return self._kf.P.copy()

    def predicted_position(self, timestamp_ns: int) -> tuple[float, float] | None:
        """Where the state extrapolates to at ``timestamp_ns`` (constant velocity), without changing it.

        None while the filter holds no state, or when the time is not after the last step.
        """
        if not self._initialized or self._last_ns is None or timestamp_ns <= self._last_ns:
            return None
        dt = (timestamp_ns - self._last_ns) * 1e-9
        x = self._kf.x[:, 0]
        return float(x[0] + dt * x[1]), float(x[2] + dt * x[3])

    def step(self, measurement: np.ndarray | None, *, timestamp_ns: int, noise_scale: float = 1.0) -> FilterStep:
        """Advance to ``timestamp_ns`` and fold in ``measurement`` if it is usable.

        Parameters
        ----------
        measurement : ndarray, shape (2,), or None
            Measured lumen position ``(x, y)``; None when the frame gave none (or too little
            evidence for one): the filter coasts.
        timestamp_ns : int
            The frame's media timestamp; must increase from call to call.
        noise_scale : float
            The measurement's standard deviation in units of ``measurement_noise`` (1: the configured noise) in
            the update, which moves the state less the larger it is.  The gate, the swing test and the roll-back
            still test it under ``measurement_noise``: a larger ``R`` there would let through the leaps they
            reject.

        Returns
        -------
        FilterStep
        """
        z = self._check(measurement, timestamp_ns)
        if not (math.isfinite(noise_scale) and noise_scale > 0.0):
            raise NavInputError(f"noise_scale must be a finite number > 0, got {noise_scale!r}")
        self._noise_scale = noise_scale
        cfg = self._config
        reset = False
        if self._initialized and (timestamp_ns - self._last_accepted_ns) * 1e-9 > cfg.reset_gap_s:
            self._initialized = False
            reset = True
        dt = None if self._last_ns is None else (timestamp_ns - self._last_ns) * 1e-9
        previous_ns, self._last_ns = self._last_ns, timestamp_ns
        # The state before the last step, if that step accepted a measurement: what a roll-back returns to.
        undo, self._undo = self._undo, None

        if not self._initialized:
            if z is not None:
                self._initialize(z, timestamp_ns)
            return self._result(nis=math.nan, gated=False, coasting=z is None, reset=reset)

        before = (self._kf.x.copy(), self._kf.P.copy())
        snapshot = (before[0], before[1], self._q, list(self._recent_nis), previous_ns)
        self._predict(dt, coasting=z is None)
        if z is None:
            return self._result(nis=math.nan, gated=False, coasting=True, reset=reset)

        nis = self._swing_tested_nis(z, self._measurement_covariance())
        doubted, self._doubted = self._doubted, None
        if nis > cfg.gate_chi2 and undo is not None and cfg.max_rollback >= 1:
            rolled = self._roll_back(undo, z, timestamp_ns)
            if rolled is not None:
                return self._result(nis=rolled, gated=False, coasting=False, reset=reset)
        if nis > cfg.gate_chi2 and undo is not None and doubted is not None and noise_scale == 1.0:
            confirmed = self._confirm(undo, doubted, previous_ns, z, timestamp_ns)
            if confirmed is not None:
                return self._result(nis=confirmed, gated=False, coasting=False, reset=reset)
        self._adapt(nis)
        if nis > cfg.gate_chi2:
            self._n_gated += 1
            if self._n_gated < cfg.max_gated:
                self._coast_gated(before, dt)
                return self._result(nis=nis, gated=True, coasting=True, reset=reset)
            # The gate has rejected max_gated measurements in a row: trust the camera.
            self._initialize(z, timestamp_ns)
            return self._result(nis=nis, gated=False, coasting=False, reset=True)

        self._kf.update(z, R=self._measurement_covariance(self._noise_scale))
        self._symmetrize()
        self._n_gated = 0
        self._last_accepted_ns = timestamp_ns
        self._undo = snapshot
        if cfg.confirm_doubted and noise_scale > 1.0:
            self._doubted = z
        return self._result(nis=nis, gated=False, coasting=False, reset=reset)

    def _swing_tested_nis(self, z: np.ndarray, R: np.ndarray) -> float:
        """The NIS of ``z`` (noise ``R``) against the predicted state, with the swing test.

        Beyond the gate under the steady process noise: is it a swing the largest process noise would
        expect?  Then it is followed at once, with that noise (``P`` and ``q`` raised here), rather than
        gated, and the NIS returned is the swing's.
        """
        cfg = self._config
        innovation = z - _H @ self._kf.x[:, 0]
        S = _H @ self._kf.P @ _H.T + R
        nis = float(innovation @ np.linalg.solve(S, innovation))
        if nis > cfg.gate_chi2 and self._q < cfg.process_noise_max:
            extra = self._Q * ((cfg.process_noise_max - self._q) / self._q)
            nis_swing = float(innovation @ np.linalg.solve(S + _H @ extra @ _H.T, innovation))
            if nis_swing <= cfg.gate_chi2:
                self._kf.P = self._kf.P + extra
                self._q = cfg.process_noise_max
                nis = nis_swing
        return nis

    def _confirm(self, undo: tuple, doubted: np.ndarray, doubted_ns: int, z: np.ndarray,
                 timestamp_ns: int) -> float | None:
        """Take the last measurement again at full weight when the confident ``z`` confirms it
        (``NavConfig.confirm_doubted``).

        The last step accepted a doubted measurement (``noise_scale`` over 1), which moved the state a share of
        the way; ``z``, a confident one, failed the gate against that state.  If ``z`` passes the gate against the
        state that takes the doubted measurement in full (from before it, the swing test applied to it as to any
        measurement), the doubted leap was the first frame of a swing, and the state becomes that one with ``z``.
        Returns the NIS of ``z`` there, or None (nothing changed) when it fails that gate too.
        """
        cfg = self._config
        current = (self._kf.x, self._kf.P, self._q, list(self._recent_nis), self._F.copy(), self._Q.copy())
        x, P, q, recent, state_ns = undo
        self._kf.x, self._kf.P, self._q, self._recent_nis = x.copy(), P.copy(), q, list(recent)
        for point, ns, previous in ((doubted, doubted_ns, state_ns), (z, timestamp_ns, doubted_ns)):
            self._predict((ns - previous) * 1e-9)
            R = self._measurement_covariance()
            nis = self._swing_tested_nis(point, R)
            if nis > cfg.gate_chi2:
                self._kf.x, self._kf.P, self._q, self._recent_nis, self._F, self._Q = current
                return None
            self._adapt(nis)
            self._kf.update(point, R=R)
            self._symmetrize()
        self._n_gated = 0
        self._last_accepted_ns = timestamp_ns
        return nis

    def _roll_back(self, undo: tuple, z: np.ndarray, timestamp_ns: int) -> float | None:
        """Take back the last accepted measurement when it, not ``z``, was the outlier (``NavConfig.max_rollback``).

        ``z`` failed the gate against the state the last measurement left; if it passes against the state
        before that measurement, predicted over both frames, the last one was a jump the lumen did not make
        (a noisy point that leapt for a frame and came back), and following it then gating the way back left
        the command on the jump.  The state returns to before it and takes ``z``; the NIS of ``z`` there is
        returned, or None (nothing changed) when ``z`` fails that gate too.
        """
        cfg = self._config
        current = (self._kf.x, self._kf.P, self._q, list(self._recent_nis), self._F.copy(), self._Q.copy())
        x, P, q, recent, state_ns = undo
        self._kf.x, self._kf.P, self._q, self._recent_nis = x.copy(), P.copy(), q, list(recent)
        self._predict((timestamp_ns - state_ns) * 1e-9)
        R = self._measurement_covariance()
        innovation = z - _H @ self._kf.x[:, 0]
        S = _H @ self._kf.P @ _H.T + R
        nis = float(innovation @ np.linalg.solve(S, innovation))
        if nis > cfg.gate_chi2:
            self._kf.x, self._kf.P, self._q, self._recent_nis, self._F, self._Q = current
            return None
        self._adapt(nis)
        self._kf.update(z, R=self._measurement_covariance(self._noise_scale))
        self._symmetrize()
        self._n_gated = 0
        self._last_accepted_ns = timestamp_ns
        return nis

    def _coast_gated(self, before: tuple[np.ndarray, np.ndarray], dt: float) -> None:
        """A gated step is a coast (``NavConfig.gated_prediction``), not the constant-velocity prediction the
        gate was tested against: the measurement disagreed with that prediction, so its velocity is suspect."""
        mode = self._config.gated_prediction
        if mode == "extrapolate":
            return
        self._kf.x, self._kf.P = before
        if mode == "hold":
            # The position stays where the last accepted measurement left it, the velocity forgotten.
            self._kf.x = self._kf.x.copy()
            self._kf.x[1, 0] = self._kf.x[3, 0] = 0.0
        self._predict(dt, coasting=True)

    def _check(self, measurement: np.ndarray | None, timestamp_ns: int) -> np.ndarray | None:
        if not isinstance(timestamp_ns, int | np.integer):
            raise NavInputError(f"timestamp_ns must be an integer (ns), got {timestamp_ns!r}")
        if self._last_ns is not None and timestamp_ns <= self._last_ns:
            raise NavTimestampError(
                f"timestamp_ns must increase: got {timestamp_ns} after {self._last_ns}; "
                "pass each frame's media timestamp, in order"
            )
        if measurement is None:
            return None
        z = np.asarray(measurement, dtype=np.float64)
        if z.shape != (2,) or not np.all(np.isfinite(z)):
            raise NavInputError(
                f"measurement must be two finite numbers (x, y) or None, got {measurement!r}"
            )
        return z

    def _measurement_covariance(self, scale: float = 1.0) -> np.ndarray:
        """``R``: the configured noise, which the gate tests every measurement under, or ``scale`` times its
        standard deviation, which a measurement's update weighs it by (``step``'s ``noise_scale``)."""
        return np.eye(2) * (self._config.measurement_noise * scale)**2

    def _initialize(self, z: np.ndarray, timestamp_ns: int) -> None:
        kf = self._kf
        kf.x = np.array([[z[0]], [0.0], [z[1]], [0.0]])
        position_var = self._config.measurement_noise**2
        velocity_var = self._config.initial_velocity_std**2
        kf.P = np.diag([position_var, velocity_var, position_var, velocity_var])
        self._initialized = True
        self._n_gated = 0
        self._last_accepted_ns = timestamp_ns
        self._q = self._config.process_noise
        self._recent_nis.clear()

    def _adapt(self, nis: float) -> None:
        """Scale the process noise by the recent NIS against its chi-square expectation (module docstring)."""
        cfg = self._config
        self._recent_nis.append(nis)
        del self._recent_nis[:-cfg.nis_window]
        n = len(self._recent_nis)
        total = sum(self._recent_nis)
        if total > _chi2_quantile(2 * n, _ADAPT_QUANTILE_Z):
            # The innovations are larger than the filter expects: the lumen moves faster than the
            # process noise allows.  Their mean over its expectation (2, two degrees of freedom)
            # is how much the predicted covariance is short.
            self._q = min(cfg.process_noise_max, self._q * max(2.0, total / (2.0 * n)))
        else:
            self._q = max(cfg.process_noise, self._q * _ADAPT_DECAY)

    def _predict(self, dt: float, *, coasting: bool = False) -> None:
        q = self._q
        self._F[0, 1] = self._F[2, 3] = dt
        self._F[1, 1] = self._F[3, 3] = 1.0
        if coasting:
            # Coasting: the velocity relaxes to zero with time constant tau, and the position moves by
            # its integral, tau (1 - exp(-dt / tau)), not by v dt: a swing rarely goes on unseen.
            tau = self._config.coast_velocity_decay_s
            self._F[1, 1] = self._F[3, 3] = math.exp(-dt / tau)
            self._F[0, 1] = self._F[2, 3] = -tau * math.expm1(-dt / tau)
        # Per axis q [[dt^3/3, dt^2/2], [dt^2/2, dt]]: white acceleration integrated over dt.
        axis_q = np.array([[dt**3 / 3.0, dt**2 / 2.0], [dt**2 / 2.0, dt]]) * q
        self._Q[0:2, 0:2] = self._Q[2:4, 2:4] = axis_q
        self._kf.predict(F=self._F, Q=self._Q)
        self._symmetrize()

    def _symmetrize(self) -> None:
        self._kf.P = 0.5 * (self._kf.P + self._kf.P.T)

    def _result(self, *, nis: float, gated: bool, coasting: bool, reset: bool) -> FilterStep:
        if self._initialized:
            x = self._kf.x[:, 0]
            position, velocity = np.array([x[0], x[2]]), np.array([x[1], x[3]])
        else:
            position = velocity = np.full(2, np.nan)
        return FilterStep(position=position, velocity=velocity, nis=nis, gated=gated, coasting=coasting,
                          reset=reset)
