"""
Load-cell scale calibration with a known weight, and the params-file fragment that keeps it.

:func:`calibrate_scale` turns N clean readings taken with the reference on (after a tare,
so ``offset_counts`` is the reading without it) into ``scale_n_per_count = F_ref / (mean -
offset)``, or refuses with the reason:

* **saturated**: the ADC answered a saturation code while the samples were taken (the
  reference is beyond the cell's range, or the wiring is broken);
* **too few samples**: fewer clean readings than asked for in the time allowed;
* **too small to resolve**: the reference moved the reading by fewer than ``min_counts``
  (one count of quantisation is then more than ``1 / min_counts`` of the scale);
* **wrong sign**: the reading fell with the weight on (the cell is mounted or wired the
  other way round; the scale must be positive);
* **unsettled**: the samples spread (max - min) over more than ``max_spread`` of the
  reading's change (the weight still swings, or the cell creeps).

The quantisation of the result is reported: the mean of the readings is within half a count
of the true one, so the scale is known to ``0.5 / |mean - offset|`` relative.

:func:`fragment_text` writes the load-cell section (offset and scale of every finger) as an
rcl params file, under the node's full name, to be given after the hand config; it reads the
text back before returning it and refuses one that names a parameter the load-cell driver
does not declare (:mod:`tcp_muscle_control.params.declared`). Nothing here imports ROS.
"""

from dataclasses import dataclass
import math
import os
import tempfile

from tcp_muscle_control.params.declared import check_section, node_tables
from tcp_muscle_control.params.files import ParamFile
from tcp_muscle_control.params.spec import ParameterError
from tcp_muscle_control.params.yaml_text import scalar

#: Standard gravity, m/s**2 (a mass in kg times this is its weight in N).
STANDARD_GRAVITY = 9.80665


def reference_force_n(force_n, mass_kg):
    """
    Return the reference force, N: ``force_n``, or ``mass_kg`` times standard gravity.

    :raises ParameterError: when neither or both are set.
    """
    if force_n > 0.0 and mass_kg > 0.0:
        raise ParameterError("parameters 'calibration.force_n' and 'calibration.mass_kg': "
                             'both are set; give the reference one way')
    if force_n > 0.0:
        return float(force_n)
    if mass_kg > 0.0:
        return float(mass_kg) * STANDARD_GRAVITY
    raise ParameterError("parameters 'calibration.force_n' and 'calibration.mass_kg': "
                         'neither is set; give the reference force (N) or mass (kg)')


@dataclass(frozen=True)
class ScaleResult:
    """
    The outcome of one calibration.

    :param scale_n_per_count: the new scale, or None when refused.
    :param reason: why it was refused ('' when accepted).
    :param message: one line for the service response and the log.
    """

    scale_n_per_count: object
    reason: str
    message: str

    @property
    def ok(self):
        return self.scale_n_per_count is not None


def _refuse(reason, message):
    return ScaleResult(None, reason, f'{reason}: {message}; scale unchanged')


def calibrate_scale(counts, offset_counts, reference_n, samples, max_spread, min_counts,
                    saturated=0):
    """
    Compute ``scale_n_per_count`` from readings with the reference on, or refuse.

    :param counts: the clean signed readings collected.
    :param offset_counts: the tare offset (the reading without the reference).
    :param reference_n: the reference force, N (> 0).
    :param samples: how many readings were asked for.
    :param max_spread: largest (max - min) of the readings, as a fraction of the change.
    :param min_counts: smallest change of the reading accepted, counts.
    :param saturated: saturation codes seen while collecting.
    :return: a :class:`ScaleResult`.
    """
    if saturated:
        return _refuse('saturated', f'the ADC saturated {saturated} time(s) while sampling; '
                       'use a lighter reference or check the wiring')
    if len(counts) < samples:
        return _refuse('too few samples', f'only {len(counts)} of {samples} clean samples')
    mean = sum(counts) / len(counts)
    delta = mean - offset_counts
    if abs(delta) < min_counts:
        return _refuse('too small to resolve', f'the reference moved the reading by '
                       f'{delta:.1f} counts, fewer than calibration.min_counts ({min_counts:g}); '
                       'use a heavier reference or tare first')
    if delta < 0.0:
        return _refuse('wrong sign', f'the reading fell by {-delta:.1f} counts with the '
                       'reference on; the load cell is mounted or wired the other way round')
    spread = max(counts) - min(counts)
    if spread > max_spread * delta:
        return _refuse('unsettled', f'the samples spread over {spread} counts, more than '
                       f'calibration.max_spread ({max_spread:g}) of the change {delta:.1f}; '
                       'let the reference settle')
    scale = reference_n / delta
    resolution = 0.5 / delta
    return ScaleResult(scale, '', (
        f'scale_n_per_count = {scale:.6g} N/count ({reference_n:g} N over {delta:.1f} counts, '
        f'mean of {len(counts)} samples, spread {spread} counts; quantisation '
        f'+-{resolution * 100:.2g} %)'))


def fragment_text(node_name, cells):
    """
    Return the params-file fragment of the load-cell calibration.

    :param node_name: the driver's full name (``/hand/load_cell_driver``).
    :param cells: ``{finger: (offset_counts, scale_n_per_count)}``.
    :raises ValueError: on a value that is not finite.
    :raises ConfigError: when the text would name a parameter the driver does not declare.
    """
    lines = [f'# Load-cell calibration of {node_name} (offset_counts from the tare service, '
             'scale_n_per_count',
             '# from calibrate_scale). Give it after the hand config:',
             '#   --params-file config/hbs2_hand.yaml --params-file <this file>',
             f'{node_name}:', '  ros__parameters:']
    for finger, (offset, scale) in cells.items():
        if not (math.isfinite(offset) and math.isfinite(scale)):
            raise ValueError(f'{finger}: calibration is not finite')
        lines.append(f'    {finger}: {{offset_counts: {scalar(float(offset))}, '
                     f'scale_n_per_count: {scalar(float(scale))}}}')
    text = '\n'.join(lines) + '\n'
    check_section(ParamFile.from_text(text, f'calibration fragment of {node_name}'), node_name,
                  node_tables()['load_cell_driver'], strict=True)
    return text


def write_fragment(path, text):
    """
    Write ``text`` to ``path`` atomically (a temporary file renamed into place).

    :raises OSError: when the directory cannot be made or the file written.
    """
    directory = os.path.dirname(os.path.abspath(path))
    os.makedirs(directory, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=directory, prefix='.calibration.', suffix='.tmp')
    try:
        with os.fdopen(fd, 'w', encoding='utf-8') as stream:
            stream.write(text)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
