"""
What bit-banging an HX711 costs in CPU, against the spidev wiring, measured in one run.

Times (CPU time of this process, ``time.process_time``) many conversion reads of

* the GPIO protocol (:class:`~tcp_muscle_control.hw.hx711_gpio.Hx711Gpio`) on lines that
  do nothing: the driver's own Python per read (25 pulses: 50 line writes, 25 reads, 50 clock
  reads), the floor under any real line access;
* the same on the line-level emulator (what the ``sim_gpiod`` backend costs);
* the SPI protocol (:class:`~tcp_muscle_control.hw.hx711.Hx711`) on a port that does
  nothing: one 7-byte transfer and its decoding;

and prints microseconds per read and the share of one core for five cells at 10 and 80 SPS.
On real hardware each line access adds one ioctl (about 1-3 us on a Raspberry Pi 4 or a
Jetson), i.e. 75 more system calls per read that the spidev wiring does in one.

Run it::

    python -m tcp_muscle_control.tools.gpio_cost [--reads 2000]
"""

import argparse
import time

from tcp_muscle_control.hw.hx711 import Hx711, Hx711Fault
from tcp_muscle_control.hw.hx711_gpio import Hx711Gpio
from tcp_muscle_control.sim.hx711_emulator import Hx711LineEmulator
from tcp_muscle_control.sim.sim_bus import SimBus


class NullLines:
    """Lines that cost nothing: DOUT always reads high (the tail of a clean read)."""

    now_s = staticmethod(time.monotonic)

    def set_clock(self, high):
        pass

    def read_data(self):
        return 1

    def close(self):
        pass


class NullPort:
    """An SPI port that costs nothing: MISO all ones."""

    def xfer(self, data):
        return b'\xff' * len(data)

    def close(self):
        pass


def cpu_per_call_s(call, reads):
    """
    Time ``reads`` calls of ``call()``.

    :return: ``(CPU s per call, calls that raised a fault)``; a stretched high phase (this
        process pre-empted mid-pulse) is such a fault, as it would be on the hardware.
    """
    faults = 0
    start = time.process_time()
    for _ in range(reads):
        try:
            call()
        except Hx711Fault:
            faults += 1
    return (time.process_time() - start) / reads, faults


def _emulated_read(chip, emu):
    def read():
        # A conversion is always ready: move the emulated clock to the next one.
        emu.skew_s += emu.conversion_s
        chip.read()
    return read


def measure(reads=2000):
    """Return ``{name: (CPU seconds per read, faulted reads)}`` for the three paths."""
    out = {'gpio, null lines': cpu_per_call_s(Hx711Gpio(NullLines()).read, reads),
           'spidev, null port': cpu_per_call_s(Hx711(NullPort()).read, reads)}
    with SimBus.for_test('gpio_cost') as bus:
        emu = Hx711LineEmulator(bus, 'index')
        chip = Hx711Gpio(emu, sleep=lambda s: None)
        out['gpio, line emulator'] = cpu_per_call_s(_emulated_read(chip, emu), reads)
    return out


def main(argv=None):
    """Print the table."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--reads', type=int, default=2000, help='reads per path')
    opts = parser.parse_args(argv)
    results = measure(opts.reads)
    base = results['spidev, null port'][0]
    print(f'{"path":22s} {"us/read":>9s} {"x spidev":>9s} {"5 cells 10 SPS":>15s} '
          f'{"5 cells 80 SPS":>15s} {"discarded":>10s}')
    for name, (per_read, faults) in results.items():
        print(f'{name:22s} {per_read * 1e6:9.1f} {per_read / base:9.1f} '
              f'{per_read * 50 * 100:14.2f}% {per_read * 400 * 100:14.2f}% '
              f'{faults:5d}/{opts.reads}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
