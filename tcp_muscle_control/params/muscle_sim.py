"""
Parameters of the muscle simulator (``/hand/muscle_sim``).

The model parameters are :data:`MODEL_PARAMS` (Table 2), shared by all fingers, and
``<finger>.model.a_c`` / ``<finger>.model.b_c`` overriding them per finger (their defaults are
the shared values). The amplifier and channel map describe the *physical* hardware the
simulator stands for; their defaults are those of the DAC driver's calibration
(:data:`~tcp_muscle_control.params.dac.FINGER_DAC_PARAMS`: finger i on channel i, gain 4.0
muscle V per DAC V, offset 0 V), so driver and simulator agree unless a test makes them differ
on purpose.
"""

import dataclasses

from tcp_muscle_control.control.model import MuscleModel, PAPER_DISTURBANCE_N, PAPER_NOISE_N
from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.params.dac import FINGER_DAC_PARAMS
from tcp_muscle_control.params.files import ConfigError, ParamFile
from tcp_muscle_control.params.spec import (check_own_per_finger, float_param as _f,
                                            ParameterError, ParamSpec, SIM_BUS_PARAM, spec_table)

NODE_NAME = '/hand/muscle_sim'

#: The first-order muscle model of Table 2, shared by every finger unless overridden.
MODEL_PARAMS = (
    _f('model.a_c', -0.1837, 'Continuous pole A_C of the first-order muscle model, 1/s '
       '(Table 2).', -100.0, 0.0),
    _f('model.b_c', 0.004313, 'Continuous input gain B_C, N/(V**2 s) (Table 2).', 0.0, 10.0,
       positive=True),
)
_DAC = spec_table(FINGER_DAC_PARAMS)


#: The thermo-electric muscle's constants (``plant: thermal``), shared by every finger. Their
#: sources are in :mod:`tcp_muscle_control.sim.thermal_plant` and doc/thermal_plant.md; the
#: still-air loss and the force per kelvin are not parameters but solved per finger, so its
#: linearisation at 70 mN is that finger's model (A_C, B_C, Deltas).
THERMAL_PARAMS = (
    _f('thermal.resistance_ohm', 11.0, 'Thermal plant: resistance R_0 at the reference '
       'ambient, Ohm (Table 2).', 0.0, 1000.0, positive=True, read_only=True),
    _f('thermal.resistance_tempco_per_k', 0.0038, 'Thermal plant: temperature coefficient '
       'alpha of the resistance, 1/K, R = R_0 (1 + alpha theta) (silver); must keep R > 0 up '
       'to thermal.max_temperature_rise_k.', -1.0, 1.0, read_only=True),
    _f('thermal.heat_capacity_j_per_k', 0.047762, 'Thermal plant: heat capacity C, J/K (the '
       "seed's 28.6 mg of nylon 6,6 at 1670 J/(kg K)).", 0.0, 100.0, positive=True,
       read_only=True),
    _f('thermal.force_peak_k', 150.0, 'Thermal plant: temperature rise at which the '
       'saturating force curve F = g_0 theta (1 - theta / (2 theta_peak)) would peak, K; must '
       'lie above thermal.max_temperature_rise_k so the force rises with heat over the whole '
       'operating range.', 0.0, 10000.0, positive=True, read_only=True),
    _f('thermal.max_temperature_rise_k', 100.0, 'Thermal plant: operating ceiling theta_max, '
       'K above the ambient (the thermal guard is derived from it).', 0.0, 1000.0,
       positive=True, read_only=True),
    _f('thermal.coil_diameter_m', 0.0008, 'Thermal plant: outer coil diameter, m (the '
       'surface the air flows across).', 0.0, 0.1, positive=True, read_only=True),
    _f('thermal.length_m', 0.110, "Thermal plant: the muscle's length, m.", 0.0, 10.0,
       positive=True, read_only=True),
    _f('thermal.fan_air_speed_m_s', 0.0, 'Thermal plant: steady air speed across the '
       'muscles, m/s (a fan switching on is a step of it; it raises the convective loss).',
       0.0, 20.0),
    _f('thermal.gust_air_speed_m_s', 0.15, 'Thermal plant: largest random gust, m/s, drawn '
       'uniform on [0, it] per finger and held sample_period_s when disturbance_enabled (the '
       "air-flow disturbance; 0.15 m/s takes about the paper's mean 25 mN from 70 mN).",
       0.0, 20.0),
    _f('thermal.ambient_offset_k', 0.0, 'Thermal plant: ambient temperature above the '
       'reference ambient of the tare, K.', -50.0, 50.0),
)

#: The MuJoCo hand's physics, object and scenario (``plant: mujoco``, doc/mujoco.md). The hand's
#: own dimensions come from urdf/hbs2_hand_dimensions.yaml; the muscles' heat from thermal.*.
MUJOCO_PARAMS = (
    _f('mujoco.timestep_s', 0.002, 'MuJoCo plant: the physics step, s (at least 500 Hz); '
       'the heat model steps with it.', 0.0001, 0.002, positive=True, read_only=True),
    _f('mujoco.muscle_stiffness_n_per_m', 4.0, "MuJoCo plant: the cold muscle's stiffness "
       'along its tendon, N/m (approx.: a free stroke of 25 mm at 0.1 N, 23 % of the 110 mm '
       'muscle).', 0.0, 1000.0, positive=True, read_only=True),
    _f('mujoco.stiffness_tempco_per_k', -0.003, "MuJoCo plant: the muscle stiffness's "
       'temperature coefficient, 1/K, k = k_0 (1 + beta theta) (approx.: nylon softens as it '
       'heats); must keep k > 0 up to thermal.max_temperature_rise_k.', -1.0, 1.0,
       read_only=True),
    ParamSpec('mujoco.object', 'cylinder', 'MuJoCo plant: the object in the palm: cylinder '
              '(upright, across the palm), box, sphere or none.',
              choices=('cylinder', 'box', 'sphere', 'none'), read_only=True),
    _f('mujoco.object_mass_kg', 0.003, "MuJoCo plant: the object's mass, kg (3 g: what five "
       '80 mN tendons hold by friction, doc/mujoco.md).', 0.0, 10.0, positive=True,
       read_only=True),
    _f('mujoco.object_radius_m', 0.020, "MuJoCo plant: a cylinder's or sphere's radius, or "
       "half a box's side along the palm's y and z, m.", 0.0, 0.2, positive=True,
       read_only=True),
    _f('mujoco.object_half_length_m', 0.040, "MuJoCo plant: half a cylinder's length, or half "
       "a box's side along the palm's x (upright), m.", 0.0, 0.2, positive=True,
       read_only=True),
    _f('mujoco.object_friction', 1.0, "MuJoCo plant: the object's sliding friction (it takes "
       "over from the hand's surfaces where they touch).", 0.0, 10.0, read_only=True),
    _f('mujoco.object_x_m', 0.0, "MuJoCo plant: the object's centre in the palm frame, x "
       '(towards the thumb), m.', -0.2, 0.2, read_only=True),
    _f('mujoco.object_y_m', 0.036, "MuJoCo plant: the object's centre in the palm frame, y "
       '(out of the grasping side), m.', -0.2, 0.2, read_only=True),
    _f('mujoco.object_z_m', 0.070, "MuJoCo plant: the object's centre in the palm frame, z "
       '(towards the fingertips), m.', -0.2, 0.3, read_only=True),
    _f('mujoco.slip_speed_m_s', 0.005, 'MuJoCo plant: a contact whose object slides along '
       'the finger faster than this is a slip, m/s.', 0.0, 10.0, positive=True),
    _f('mujoco.support_drop_m', 0.0, 'MuJoCo plant (scenario): lower the pedestal the object '
       'stands on this far below its start, m, at 0.02 m/s: a held object stays in the hand.',
       0.0, 1.0),
    _f('mujoco.pull_n', 0.0, 'MuJoCo plant (scenario): pull the object down out of the hand '
       'with this force, N, until it is 0.1 m below where the pull began (then it is held '
       'there: taken away); 0 lets it go. Lower the pedestal out of its way first '
       '(mujoco.support_drop_m 0.15).', 0.0, 10.0),
    _f('mujoco.state_period_s', 0.02, 'MuJoCo plant: period of simulated_joint_states, '
       'object_pose and the contact and slip checks published, s.', 0.001, 10.0,
       read_only=True),
    ParamSpec('frame_prefix', '', 'MuJoCo plant: starts the joint names of '
              "simulated_joint_states and the palm frame of object_pose (the description's "
              "prefix: the load-cell driver's frame_prefix).", read_only=True),
)

MUSCLE_SIM_PARAMS = (
    SIM_BUS_PARAM,
    ParamSpec('plant', 'linear', 'The simulated muscle: linear (the first-order model '
              'itself, Table 2 with the Deltas: the figures of the paper) or thermal (the '
              'thermo-electric muscle of doc/thermal_plant.md, linearised at 70 mN to the same '
              'model; thermal.*) or mujoco (the thermal muscles pulling the tendons of a MuJoCo '
              'hand grasping an object, doc/mujoco.md; mujoco.*; needs the mujoco extra).',
              choices=('linear', 'thermal', 'mujoco'), read_only=True),
    ParamSpec('muscle_driver', 'dac', 'Which emulated driver the muscles are wired to: dac '
              '(TLV5628 voltages through the amplifiers) or pwm (PCA9685 duties: the muscle '
              'sees duty * supply_v**2).', choices=('dac', 'pwm'), read_only=True),
    _f('step_period_s', 0.01, 'Simulator step, s: the models are discretised exactly (ZOH) '
       'at it; the simulator catches up with wall time when a step is late.', 0.0005, 1.0,
       read_only=True),
    _f('sample_period_s', 0.2, 'Control period T, s: one disturbance draw is held this '
       'long (the paper draws one per sample).', 0.001, 10.0, positive=True),
    ParamSpec('noise_enabled', False, "Add the paper's uniform measurement noise to the "
              'force the load cells see.'),
    _f('noise_n', PAPER_NOISE_N, 'Peak-to-peak width of the uniform measurement noise, N '
       '(paper: 4 mN).', 0.0, 1.0),
    ParamSpec('disturbance_enabled', False, "Apply the paper's uniform force disturbance "
              'on [-disturbance_n, 0].'),
    _f('disturbance_n', PAPER_DISTURBANCE_N, 'Magnitude of the uniform force disturbance, N '
       '(paper: 50 mN).', 0.0, 10.0),
    ParamSpec('seed', 0, 'Seed of the noise and disturbance draws.', 0, 2 ** 31 - 1,
              read_only=True),
    _f('supply_v', 12.0, 'Power supply rail of the muscle drivers, V: no muscle sees more.',
       0.0, 30.0, positive=True),
    ParamSpec('publish_true_force', True, 'Publish /hand/<finger>/true_force (std_msgs/'
              'Float64, N, noise-free) for tests and plots.', read_only=True),
    _f('true_force_period_s', 0.05, 'Period of /hand/<finger>/true_force, s.', 0.001, 10.0,
       read_only=True),
) + tuple(dataclasses.replace(spec, read_only=True, description=(
    f'{spec.description} Shared by all fingers; the start-up default of each '
    f'<finger>.{spec.name}, which is what changes at run time.')) for spec in MODEL_PARAMS) \
    + THERMAL_PARAMS + MUJOCO_PARAMS


def finger_specs(finger, model_defaults):
    """
    Return ``<finger>.*``: model overrides (defaulting to ``model_defaults``) and hardware.

    :param model_defaults: ``{'model.a_c': ..., 'model.b_c': ...}``, the shared values.
    """
    index = FINGERS.index(finger)
    out = [dataclasses.replace(spec, name=f'{finger}.{spec.name}',
                               default=model_defaults[spec.name],
                               description=f'{spec.description} Overrides {spec.name} for '
                               f'the {finger}.')
           for spec in MODEL_PARAMS]
    out.append(_f(f'{finger}.dc_gain_factor', 1.0, 'Delta on the DC gain of this muscle '
                  '(MuscleModel.perturbed): B scaled by it, pole kept. A perturbed muscle for '
                  'robustness and live-tuning tests.', 0.0, 10.0, positive=True))
    out.append(_f(f'{finger}.pole_factor', 1.0, 'Delta on the time constant of this muscle '
                  '(MuscleModel.perturbed): A_C -> A_C / Delta with B_C kept, so Delta > 1 is '
                  'slower and has a larger DC gain.', 0.0, 10.0, positive=True))
    out.append(ParamSpec(f'{finger}.channel', index, 'DAC channel 0..7 whose voltage drives '
                         'this muscle (the physical wiring).', 0, 7, read_only=True))
    gain, offset = _DAC['amplifier_gain'], _DAC['amplifier_offset_v']
    out.append(dataclasses.replace(gain, name=f'{finger}.amplifier_gain', description=(
        'Physical amplifier gain, muscle volts per DAC volt (muscle V = min(supply_v, '
        'max(0, gain * DAC V + offset)).')))
    out.append(dataclasses.replace(offset, name=f'{finger}.amplifier_offset_v', description=(
        'Physical amplifier offset: muscle voltage at 0 V from the DAC, V.')))
    out.append(ParamSpec(f'{finger}.pwm_channel', index, 'PCA9685 output 0..15 whose duty '
                         'drives this muscle (muscle_driver pwm; the physical wiring).', 0, 15,
                         read_only=True))
    out.append(_f(f'{finger}.external_force_n', 0.0, "External force on this finger's load "
                  "cell, N, added to the muscle's (a known weight, for calibration tests).",
                  -1000.0, 1000.0))
    return tuple(out)


def simulated_continuous(values, finger):
    """
    Return the ``(A_C, B_C)`` the simulator runs for ``finger``: its model with its Deltas.

    The same perturbation as :meth:`~tcp_muscle_control.control.model.MuscleModel.perturbed`
    for a first-order model: ``A_C / pole_factor`` and ``B_C * dc_gain_factor``.
    """
    return (values[f'{finger}.model.a_c'] / values[f'{finger}.pole_factor'],
            values[f'{finger}.model.b_c'] * values[f'{finger}.dc_gain_factor'])


def check_muscle_sim_values(values, context=''):
    """
    Cross-field rules: each finger on its own channel, and stable models.

    :raises ParameterError: naming the parameters involved.
    """
    prefix = f'{context}: ' if context else ''
    check_own_per_finger(values, 'channel', context)
    check_own_per_finger(values, 'pwm_channel', context, 'PWM output')
    for finger in FINGERS:
        if not values[f'{finger}.model.a_c'] < 0.0:
            raise ParameterError(f"{prefix}parameter '{finger}.model.a_c': got "
                                 f'{values[f"{finger}.model.a_c"]!r}, expected < 0 (a stable '
                                 'muscle)')
    check_thermal_values(values, context)


def check_thermal_values(values, context=''):
    """
    Check the thermal plant's physical rules that span parameters.

    A resistance that stays positive up to ``thermal.max_temperature_rise_k``, and a force
    that rises with heat over the whole operating range (``thermal.force_peak_k`` above it).

    :raises ParameterError: naming the parameter and its range.
    """
    prefix = f'{context}: ' if context else ''
    ceiling = values['thermal.max_temperature_rise_k']
    alpha = values['thermal.resistance_tempco_per_k']
    if not alpha > -1.0 / ceiling:
        raise ParameterError(
            f"{prefix}parameter 'thermal.resistance_tempco_per_k': got {alpha!r}, expected > "
            f'{-1.0 / ceiling:.6g} (the resistance must stay > 0 up to '
            f'thermal.max_temperature_rise_k = {ceiling:g} K)')
    peak = values['thermal.force_peak_k']
    if not peak > ceiling:
        raise ParameterError(
            f"{prefix}parameter 'thermal.force_peak_k': got {peak!r}, expected > "
            f'thermal.max_temperature_rise_k = {ceiling:g} K (above its peak the force falls '
            'with heat, inside the operating range)')


def thermal_physical(values):
    """Return the ``thermal.*`` constants as keyword arguments of the thermal plant."""
    keys = ('resistance_ohm', 'resistance_tempco_per_k', 'heat_capacity_j_per_k',
            'force_peak_k', 'max_temperature_rise_k', 'coil_diameter_m', 'length_m')
    return {k: values[f'thermal.{k}'] for k in keys}


def load_model(path, node_name='/hand/muscle_sim', finger=None):
    """
    Read the muscle model from a params file.

    ``model.a_c``/``model.b_c`` apply to every finger; ``<finger>.model.a_c`` overrides them
    for one finger.

    :raises ConfigError: naming the offending parameter.
    """
    pfile = path if isinstance(path, ParamFile) else ParamFile(path)
    raw = pfile.node_params(node_name)
    values = {}
    for spec in MODEL_PARAMS:
        key = f'{finger}.{spec.name}' if finger and f'{finger}.{spec.name}' in raw else spec.name
        try:
            values[spec.name] = spec.check(raw[key]) if key in raw else spec.default
        except ParameterError as exc:
            raise ConfigError(f'{pfile.path}: {node_name}: {exc}') from None
    period = raw.get('sample_period_s', 0.2)
    return MuscleModel.from_continuous(values['model.a_c'], values['model.b_c'], 1.0, 0.0,
                                       float(period))
