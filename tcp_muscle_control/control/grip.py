"""
The position of the hand's ``hand_grip`` joint: how closed a force hand is, from 0 to 1.

A force-controlled hand has no joint encoder; what it knows per finger is the force it was
told to hold (the controller's target, ``<ns>/force_status``) and the force it measures
(``<ns>/force_states``). The grip rule turns those into one number that MoveIt, pymoveit2's
``GripperCommand`` and robot_state_publisher read as the position of the synergy joint:

* a finger with a target above 0 is *closing* towards it: its fraction is its measured force
  over its target, clipped to [0, 1]; once the force has reached the target (within
  ``hold_band_n``) or the controller has called it settled, the fraction is 1 for as long as
  that target stands and the finger follows it (tracking or settled): a held grasp reads
  closed whatever the noise of its force;
* a finger whose target is 0 is *released*: its controller has cut its muscle's power, which
  is what a GripperCommand open (a release) waits for before it succeeds; it counts for
  nothing, whatever passive force the cooling muscle still shows;
* the grip is the mean fraction of the closing fingers, and 0 when every finger is released.

So the grip is 0 for a hand at rest and as soon as a GripperCommand open has succeeded,
exactly 1 while a GripperCommand close holds (that goal succeeds when every finger has
settled), and rises with each finger's force while it closes (monotonic in every finger's
force at fixed targets). A finger that stops following its target (e-stop, stale, fault,
disabled) loses its hold and reads its force fraction again. Pure: no rclpy; time-free.
"""

from dataclasses import dataclass
import math
from typing import Dict

from tcp_muscle_control.control.trajectory import SETTLED, TRACKING
from tcp_muscle_control.hand_names import FINGERS

#: A closing finger holds once its force is within this of its target, N.
HOLD_BAND_N = 0.002
#: Finger modes in which a finger follows its target.
FOLLOWING = (TRACKING, SETTLED)


@dataclass
class _Finger:
    target_n: float = 0.0
    force_n: float = 0.0
    holding: bool = False
    following: bool = True


class GripRule:
    """
    The grip position and effort of a hand from its fingers' targets and forces.

    :param fingers: the fingers of the hand.
    :param hold_band_n: a finger within this of its target holds it, N.
    """

    def __init__(self, fingers=FINGERS, hold_band_n=HOLD_BAND_N):
        if not hold_band_n >= 0.0:
            raise ValueError(f'hold_band_n {hold_band_n!r}: must be >= 0')
        self.hold_band_n = float(hold_band_n)
        self._fingers = {f: _Finger() for f in fingers}

    @property
    def fingers(self):
        """The fingers, in the order they were given."""
        return tuple(self._fingers)

    def on_status(self, finger, target_n, mode, settled=False):
        """
        Take a finger's status: its target (N, None when unknown), mode and settled flag.

        A new target ends the finger's hold; a target of 0 releases the finger.
        """
        state = self._fingers.get(finger)
        if state is None or target_n is None or not math.isfinite(target_n):
            return
        target_n = max(0.0, float(target_n))
        if target_n != state.target_n:
            state.holding = False
        state.target_n = target_n
        state.following = mode in FOLLOWING
        if not state.following:
            state.holding = False
        elif settled and target_n > 0.0:
            state.holding = True
        self._update(state)

    def on_forces(self, forces_n):
        """Take measured forces, ``{finger: N}`` (others and non-finite values are ignored)."""
        for finger, force_n in forces_n.items():
            state = self._fingers.get(finger)
            if state is not None and force_n is not None and math.isfinite(force_n):
                state.force_n = float(force_n)
                self._update(state)

    def _update(self, state):
        if state.target_n > 0.0 and state.following and \
                state.force_n >= state.target_n - self.hold_band_n:
            state.holding = True

    def fraction(self, finger):
        """Return one finger's fraction in [0, 1], or None when it is released."""
        state = self._fingers[finger]
        if state.target_n <= 0.0:
            return None
        if state.holding:
            return 1.0
        return min(1.0, max(0.0, state.force_n / state.target_n))

    def position(self):
        """Return the grip position: the mean fraction of the closing fingers, 0 if none."""
        fractions = [x for x in map(self.fraction, self._fingers) if x is not None]
        return sum(fractions) / len(fractions) if fractions else 0.0

    def forces_n(self) -> Dict[str, float]:
        """Return the last measured force of every finger, N."""
        return {f: s.force_n for f, s in self._fingers.items()}

    def effort_n(self):
        """Return the grip's effort: the fingers' summed measured force, N."""
        return sum(s.force_n for s in self._fingers.values())
