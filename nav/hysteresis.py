"""A confidence threshold with a dead band, so a decision does not chatter from frame to frame.

The lumen confidence swings from frame to frame (0.2 to 1 between consecutive frames of the
rendered elbow, benchmarks/bench_nav.py) without the scene changing.  A plain threshold turned
those swings into ``valid`` and ``advance`` flipping on and off while the confidence hovered
near it: a robot told to go, stop, go on successive frames.  :class:`Hysteresis` switches on
only once the confidence reaches ``threshold + margin`` and off only once it falls below
``threshold - margin``, or, with ``hard_floor``, below ``threshold`` itself: the band then lies
above the threshold, which is never undercut (the navigator's ``advance``: a robot is never
told to move forward on less than ``advance_confidence``).  A frame without a measurement
at all (lens covered, over-exposed, nothing usable) switches it off on that frame, whatever
the margin.  With ``resume``, a decision that was on when the measurements stopped comes back
on at the lower threshold once they return: the gate interrupted it, the confidence did not
fall, and a lumen tracked at a confidence inside the band would otherwise stay lost after
every covered or over-exposed stretch (the torus renderer's clip 9006, confidence 0.20-0.28,
benchmarks/bench_nav_torus.py).  With ``resume_frames`` N, a decision that was on up to N frames
before the measurements stopped resumes too, and the lower threshold holds for the first N + 1
frames after them: a stretch a gate rejects rarely begins or ends on a clean frame (a cover arriving
or lifting, a gain stepping, over a frame or two), and the frames at its edges read a low confidence
without failing a gate (the torus clip 9006: 0.01 on the frame before its gain x6 stretch, 0.19-0.27
after it; fresh5, clip 9703: valid 4 frames before its covered stretch).  A caller may also ask
for the lower threshold on a frame (``rejoin``): the navigator does when a lost track's raw point
is found again where it was last valid (``NavConfig.rejoin``).
"""

from __future__ import annotations


class Hysteresis:
    """On at ``threshold + margin``, off below ``threshold - margin`` (``threshold``); off at the start.

    Parameters
    ----------
    threshold : float
        The decision's nominal threshold (``NavConfig.min_confidence`` or
        ``advance_confidence``).
    margin : float
        Half width of the dead band (``NavConfig.confidence_margin``); 0 is a plain
        ``value >= threshold``.
    hard_floor : bool
        Switch off below ``threshold`` rather than ``threshold - margin``.
    resume : bool
        After frames without a measurement, come back on at the lower threshold if the decision
        was on when they began.
    resume_frames : int
        ... or on within this many frames before they began; the lower threshold then applies to
        the first ``resume_frames + 1`` frames after them (0: to the first only).
    """

    def __init__(self, threshold: float, margin: float, *, hard_floor: bool = False, resume: bool = False,
                 resume_frames: int = 0) -> None:
        self._enter = threshold + margin
        self._leave = threshold if hard_floor else threshold - margin
        self._on = False
        self._resume = resume
        self._resume_frames = resume_frames
        # On when the measurements stopped, or up to ``resume_frames`` frames before (``resume``): the
        # lower threshold brings it back on any of the first ``resume_frames + 1`` frames after.
        self._interrupted = False
        # Frames with a measurement since the decision was last on (0 while on); after an interruption.
        self._since_on = resume_frames + 1
        self._after = 0

    @property
    def on(self) -> bool:
        """The decision after the last :meth:`update`."""
        return self._on

    def update(self, value: float, *, available: bool = True, rejoin: bool = False) -> bool:
        """Fold in this frame's ``value`` and return the decision.

        Parameters
        ----------
        value : float
            This frame's confidence.
        available : bool
            False when the frame has no measurement at all: the decision is off at once.
        rejoin : bool
            Come on at the lower threshold on this frame, as after an interruption (the caller's
            evidence that the decision lost is back: ``NavConfig.rejoin``).

        Returns
        -------
        bool
        """
        if not available:
            if not self._interrupted:
                self._interrupted = self._resume and (self._on or self._since_on <= self._resume_frames)
                self._after = 0
            self._on = False
            return False
        self._on = value >= (self._leave if self._on or self._interrupted or rejoin else self._enter)
        self._since_on = 0 if self._on else self._since_on + 1
        self._after += 1
        if self._on or self._after > self._resume_frames:
            self._interrupted = False
        return self._on
