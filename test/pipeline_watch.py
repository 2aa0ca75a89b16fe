"""
Whether a finger's pipeline kept its schedule, read off the emulated chips.

Each sample of a finger is one conversion on the emulated HX711 and one update of its channel
on the emulated TLV5628. A command held longer than a period passes its target by what it
adds, whatever the law, so a test that judges a figure that depends on timing (an overshoot,
a settling time) checks the schedule of the window it judges: when the machine stalled the
finger's pipeline there (by default, two conversions or two DAC updates in a row less than
half or more than one and a half periods apart), the test prints that figure with the stall
instead of asserting it; what does not depend on the timing (that the finger settles at
all, its bounds) is still asserted.

The times are the emulators' own, exact to the update (``sim.stamp_ring``): the watch
creates the sim bus's stamp segment, so it must exist before the nodes start. The test also
looks at the bus while it spins (:meth:`PipelineWatch.look`), to know when the finger was
first driven in the window (a driver that starts writes 0 first, off the schedule).
"""

import time

from conftest import CONFIG
from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.params.dac import load_dac_config
from tcp_muscle_control.sim.stamp_ring import dac_stream, StampRing

#: Conversions or DAC updates closer or farther apart than these shares of the period: a stall.
REGULAR_SHARES = (0.5, 1.5)
#: Looser: only a sample missed (a gap over two periods) is a stall.
MISSED_SAMPLE_SHARES = (0.0, 2.0)


class PipelineWatch:
    """The stamps of the fingers' conversions and DAC updates, and the DAC volts per look."""

    def __init__(self, bus_name, fingers, period_s, config=CONFIG):
        """
        Create the stamp segment of sim bus ``bus_name``; call before the nodes start.

        ``fingers``: the fingers watched, their DAC channels those of ``config``;
        ``period_s``: their sample period.
        """
        self.bus_name = bus_name
        StampRing.unlink(bus_name)
        self.ring = StampRing(bus_name, create=True)
        dac = load_dac_config(config)
        self.channels = {f: dac.fingers[f].channel for f in fingers}
        self.period_s = float(period_s)
        # (time, {finger: DAC volts}), one per look.
        self.looks = []

    def close(self):
        """Remove the stamp segment."""
        self.ring.close()
        StampRing.unlink(self.bus_name)

    def look(self, bus, now_s=None):
        """Read the fingers' DAC volts on ``bus`` (a ``SimBus``) now."""
        now = time.monotonic() if now_s is None else now_s
        self.looks.append((now, {f: bus.dac_voltage(c) for f, c in self.channels.items()}))

    def watching(self, bus, predicate):
        """Return ``predicate`` that also looks at ``bus`` each time it is asked."""
        def check(*args):
            self.look(bus)
            return predicate(*args)
        return check

    def stall(self, finger, since_s, until_s=float('inf'), shares=REGULAR_SHARES):
        """
        Return how the pipeline of ``finger`` stalled between ``since_s`` and ``until_s``.

        ``shares``: the regular spacing of two conversions or two DAC updates, in periods.
        The window starts at the first look that sees the finger driven (DAC > 0 V). None if
        the pipeline kept its schedule, or if the finger was never driven in the window.
        """
        start = next((t for t, volts in self.looks
                      if since_s <= t <= until_s and volts[finger] > 0.0), None)
        if start is None:
            return None
        low, high = (share * self.period_s for share in shares)
        for stream, what in ((FINGERS.index(finger), 'conversions'),
                             (dac_stream(self.channels[finger]), 'DAC updates')):
            entries, lost = self.ring.read_since(stream, 0)
            if lost and (not entries or entries[0][1] * 1e-9 > start):
                return f'{what}: the stamps of the window were overwritten'
            times = [(seq, ns * 1e-9) for seq, ns, _ in entries if start < ns * 1e-9 <= until_s]
            for (seq_a, a), (seq_b, b) in zip(times, times[1:]):
                if seq_b != seq_a + 1:
                    return f'{what}: {seq_b - seq_a - 1} stamps lost'
                if not low <= b - a <= high:
                    return f'{what} {b - a:.3f} s apart'
        return None
