"""
Parameters of the load-cell driver (``/hand/load_cell_driver``).

One table for the node (:data:`LOAD_CELL_PARAMS`) and one per load cell
(:data:`CELL_PARAMS`, declared as ``<finger>.<name>``; :func:`cell_specs`).

Default calibration, from the paper's Table 1: an Omega LCEB-5 load cell (5 lb = 22.24 N
full scale, 3 mV/V) excited at the HX711's 3.3 V gives 9.9 mV at full scale; channel A x128
spans +-0.5 * 3.3 V / 128 = +-12.9 mV over +-2**23 counts, so one count is
22.24 N / (9.9 / 12.9 * 2**23) = 3.45e-6 N. The tare offset defaults to 0 counts; measure it
with the tare service and put it in the YAML.

Default SPI wiring (placeholders, set them for the board): load cell i on
``/dev/spidev1.<i>`` at 1 MHz, away from the DAC on ``/dev/spidev0.0``.

Default GPIO wiring (backend ``gpiod``): ``/dev/gpiochip0`` with the Raspberry Pi's BCM
numbers as line offsets (:data:`GPIO_LINES`), pins clear of SPI0, SPI1, I2C1 and UART0; see
``doc/load_cell_driver.md`` for a Jetson.
"""

from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.params.spec import (float_param as _f, int_param as _i, ParameterError,
                                            ParamSpec, per_finger, SIM_BUS_PARAM, with_fingers)

NODE_NAME = '/hand/load_cell_driver'  # in the default namespace
BACKENDS = ('spidev', 'gpiod', 'sim', 'sim_gpiod')
#: Default (PD_SCK, DOUT) line offsets per finger: Raspberry Pi BCM numbers on gpiochip0
#: (header pins 29/31, 32/33, 15/16, 18/22, 37/13), clear of SPI0, SPI1, I2C and UART.
GPIO_LINES = {'thumb': (5, 6), 'index': (12, 13), 'middle': (22, 23), 'ring': (24, 25),
              'little': (26, 27)}
GAINS = ('A128', 'A64', 'B32')
DEFAULT_SCALE_N_PER_COUNT = 3.45e-6


LOAD_CELL_PARAMS = (
    ParamSpec('backend', 'sim', 'Hardware backend: spidev (HX711s on /dev/spidevB.D), gpiod '
              '(HX711s on two GPIO lines each, bit-banged through libgpiod v2), sim '
              '(byte-level HX711 emulators behind the SPI protocol) or sim_gpiod (line-level '
              'emulators behind the GPIO protocol), both reading forces from the sim bus.',
              choices=BACKENDS, read_only=True),
    ParamSpec('gpio_chip', '/dev/gpiochip0', 'gpiod backend: the GPIO chip device whose '
              'lines the HX711s are on.', read_only=True),
    SIM_BUS_PARAM,
    ParamSpec('frame_prefix', '', 'Prefix of every header.frame_id (<frame_prefix><finger>'
              '_load_cell), so the frames of two hands differ, as the frame_prefix of '
              'robot_state_publisher does (e.g. left_).', read_only=True),
    _f('sample_period_s', 0.2, 'Sampling period of all five load cells, s (paper: T = '
       '0.2 s); at least one conversion period (1 / rate_sps).', 0.0125, 10.0),
    _i('rate_sps', 10, 'HX711 output data rate as the RATE pin is wired: 10 or 80 SPS.', 10,
       80, read_only=True),
    _f('data_ready_timeout_s', 0.12, 'Longest wait for DOUT low (data ready) per sample, '
       'shared by all cells, s; at most sample_period_s.', 0.0, 10.0, positive=True),
    _f('plausible_force_n', 2.0, 'Plausibility bound, N: a reading of larger magnitude is a '
       'fault, never a force.', 0.0, 1000.0, positive=True),
    ParamSpec('spike_filter', False, 'Publish the median of the last three valid forces '
              '(removes isolated spikes, delays steps by one sample).'),
    _i('fault_threshold', 3, 'Consecutive faults that put a load cell in the fault state.',
       1, 1000),
    _i('clear_threshold', 3, 'Consecutive valid samples that clear the fault state.', 1,
       1000),
    _i('tare_samples', 10, 'Samples the tare service averages.', 1, 1000),
    _f('calibration.force_n', 0.0, 'Reference force of calibrate_scale, N (0: use '
       'calibration.mass_kg).', 0.0, 1000.0),
    _f('calibration.mass_kg', 0.0, 'Reference mass of calibrate_scale, kg, times standard '
       'gravity 9.80665 m/s**2 (0: use calibration.force_n).', 0.0, 100.0),
    _i('calibration.samples', 10, 'Clean samples calibrate_scale averages with the reference '
       'on.', 1, 1000),
    _f('calibration.max_spread', 0.02, 'calibrate_scale refuses as unsettled when the samples '
       "spread (max - min) over more than this fraction of the reading's change.", 0.0, 1.0,
       positive=True),
    _f('calibration.min_counts', 1000.0, 'calibrate_scale refuses as too small to resolve '
       'when the reference changes the reading by fewer counts.', 1.0, 8388607.0),
    ParamSpec('calibration_file', '', 'Where ~/save_calibration writes the load-cell section '
              '(offset and scale of every cell) as a params-file fragment; relative to the '
              "node's working directory ('': saving refused)."),
    _f('diagnostics_period_s', 1.0, 'Period of /diagnostics, s.', 0.1, 10.0, read_only=True),
    ParamSpec('publish_force_states', True, 'Publish <ns>/force_states (all five forces in one '
              'sensor_msgs/JointState per sampling round).', read_only=True),
    _f('sim_noise_counts', 0.0, 'sim backend: standard deviation of the emulated ADC noise, '
       'counts.', 0.0, 1.0e6, read_only=True),
    _i('sim_seed', 0, 'sim backend: seed of the emulated ADC noise.', 0, 2 ** 31 - 1,
       read_only=True),
    _f('sim_alive_timeout_s', 1.0, 'sim backend: the muscle simulator counts as dead (WARN in '
       'diagnostics) when its heartbeat is older than this, s.', 0.0, 60.0, positive=True),
)

CELL_PARAMS = (
    _i('spi_bus', 1, 'SPI bus number B of /dev/spidevB.D for this HX711.', 0, 255,
       read_only=True),
    _i('spi_device', 0, 'SPI chip-select number D of /dev/spidevB.D for this HX711.', 0, 255,
       read_only=True),
    _i('spi_hz', 1_000_000, 'SPI clock, Hz: one PD_SCK level per bit, so 20 kHz - 5 MHz '
       '(PD_SCK high 0.2-50 us).', 20_000, 5_000_000, read_only=True),
    _i('pd_sck_line', 0, "gpiod backend: line offset of this HX711's PD_SCK (an output) "
       'on gpio_chip.', 0, 1023, read_only=True),
    _i('dout_line', 0, "gpiod backend: line offset of this HX711's DOUT (an input) on "
       'gpio_chip.', 0, 1023, read_only=True),
    ParamSpec('gain', 'A128', 'HX711 input and gain: A128, A64 or B32 (the calibration '
              'holds for this one).', choices=GAINS, read_only=True),
    _f('offset_counts', 0.0, 'Tare offset: the signed reading at zero force, counts.',
       -8388608.0, 8388607.0),
    _f('scale_n_per_count', DEFAULT_SCALE_N_PER_COUNT, 'Calibration scale, N per count at '
       'the configured gain.', 0.0, 1.0, positive=True),
    _f('sim_offset_error_counts', 0.0, 'sim backend: the emulated chip reads this many counts '
       'more than offset_counts at zero force (an error the tare service finds).',
       -1.0e6, 1.0e6, read_only=True),
    _f('sim_scale_factor', 1.0, "sim backend: the emulated load cell's true N per count is "
       'scale_n_per_count times this at start-up (an error calibrate_scale finds).', 0.0,
       100.0, positive=True, read_only=True),
)


def cell_specs(finger):
    """Return the per-cell table for ``finger`` (``<finger>.<name>``; device = its index)."""
    pd_sck, dout = GPIO_LINES[finger]
    return per_finger(CELL_PARAMS, finger, {'spi_device': FINGERS.index(finger),
                                            'pd_sck_line': pd_sck, 'dout_line': dout})


def all_specs():
    """Every parameter the load-cell driver declares."""
    return with_fingers(LOAD_CELL_PARAMS, cell_specs)


def check_load_cell_values(values, context=''):
    """
    Cross-field rules of the load-cell driver's parameters.

    :raises ParameterError: naming the parameters involved.
    """
    prefix = f'{context}: ' if context else ''
    rate = values['rate_sps']
    if rate not in (10, 80):
        raise ParameterError(f"{prefix}parameter 'rate_sps': got {rate!r}, expected 10 or 80")
    period = values['sample_period_s']
    if period < 1.0 / rate - 1e-9:
        raise ParameterError(f"{prefix}parameter 'sample_period_s': got {period!r}, expected "
                             f'at least one conversion period (1 / rate_sps = '
                             f'{1.0 / rate:g} s)')
    if values['calibration.force_n'] > 0.0 and values['calibration.mass_kg'] > 0.0:
        raise ParameterError(f"{prefix}parameters 'calibration.force_n' and "
                             "'calibration.mass_kg': both are set; give the reference one way")
    if values['data_ready_timeout_s'] > period:
        raise ParameterError(f"{prefix}parameter 'data_ready_timeout_s': got "
                             f'{values["data_ready_timeout_s"]!r}, expected at most '
                             f'sample_period_s ({period:g} s)')
    if values['backend'] == 'gpiod':
        lines = {}
        for finger in FINGERS:
            for role in ('pd_sck_line', 'dout_line'):
                name = f'{finger}.{role}'
                line = values[name]
                if line in lines:
                    raise ParameterError(f'{prefix}parameters {lines[line]} and {name}: both '
                                         f'are line {line}; every PD_SCK and DOUT needs its '
                                         'own line')
                lines[line] = name
    if values['backend'] == 'spidev':
        seen = {}
        for finger in FINGERS:
            dev = (values[f'{finger}.spi_bus'], values[f'{finger}.spi_device'])
            if dev in seen:
                raise ParameterError(
                    f'{prefix}parameters {seen[dev]}.spi_bus/spi_device and '
                    f'{finger}.spi_bus/spi_device: both are /dev/spidev{dev[0]}.{dev[1]}; '
                    'each HX711 needs its own device')
            seen[dev] = finger
