"""
Identify discrete state-space muscle models (orders 1 to 5) from recorded V**2 and force.

The model of order n is the output-error form of Eq. 3, written in observer canonical form::

    x[k+1] = A x[k] + B u[k],   y[k] = C x[k] + y_0,   C = [1, 0, ..., 0]

with ``A`` the companion matrix of ``z**n + a_1 z**(n-1) + ... + a_n`` and
``B = [b_1 ... b_n]^T`` (transfer function ``(b_1 z**(n-1) + ... + b_n) / A(z)``, one sample of
delay as in Table 2, ``D = 0``). The constant ``y_0`` (N) absorbs the mean of the force
disturbance (the paper's disturbance has a mean of -25 mN, which would otherwise bias the DC
gain) and any load-cell tare. Parameters ``(a, b, y_0, x_0)`` are fitted by the prediction
error method on the simulation error (the output-error predictor is the simulation itself),
with :func:`scipy.optimize.least_squares`, started from a least-squares ARX estimate whose
poles are reflected into the unit circle.

Fitness is that of MATLAB's ``compare``: ``100 (1 - ||y - yhat|| / ||y - mean(y)||)`` in %,
with the initial state of each data set estimated (``compare``'s default). Data are split
into a leading estimation part and a trailing held-out part.

An input that does not excite the muscle (constant or nearly constant V**2) is refused with
:class:`NotExcitingError`: with such data the DC gain and the pole cannot be separated and any
"model" would be an artefact of the noise. Orders that the data cannot resolve (rank-deficient
Jacobian at the optimum) are reported as not identifiable and never recommended.

No rclpy here: bags are read with ``rosbags`` (pure Python), CSVs with the standard library.
"""

import csv
from dataclasses import dataclass, field
import math
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares
from scipy.signal import lfilter

from tcp_muscle_control.control.model import MuscleModel
from tcp_muscle_control.params.yaml_text import scalar, scalar_list

MAX_ORDER = 5
# Smallest input standard deviation, relative to the input's RMS, that counts as excitation.
MIN_RELATIVE_EXCITATION = 1e-3
# Smallest absolute input standard deviation, V**2 (below the DAC's 8-bit step at 12 V).
MIN_ABSOLUTE_EXCITATION_V2 = 1e-3
# Jacobian singular values below this fraction of the largest mark unresolvable parameters.
RANK_TOLERANCE = 1e-7
CSV_INPUT_COLUMN = 'voltage_squared'
CSV_OUTPUT_COLUMN = 'force_n'
CSV_TIME_COLUMN = 't_s'


class IdentificationError(ValueError):
    """The data cannot produce a model (too short, malformed, unreadable)."""


class NotExcitingError(IdentificationError):
    """The input does not excite the muscle enough to identify a model."""


@dataclass
class IoData:
    """
    One input per force sample: ``u_v2[k]`` is held from force sample k to k+1.

    :param u_v2: inputs, V**2, shape (N,).
    :param y_n: measured forces, N, shape (N,).
    :param period_s: sample period T, s.
    :param source: where the data came from (file name and topics), for provenance.
    """

    u_v2: np.ndarray
    y_n: np.ndarray
    period_s: float
    source: str = ''

    def __post_init__(self):
        self.u_v2 = np.asarray(self.u_v2, dtype=float).reshape(-1)
        self.y_n = np.asarray(self.y_n, dtype=float).reshape(-1)
        if self.u_v2.shape != self.y_n.shape:
            raise IdentificationError(
                f'input and output lengths differ: {self.u_v2.size} and {self.y_n.size}')
        if not (np.all(np.isfinite(self.u_v2)) and np.all(np.isfinite(self.y_n))):
            raise IdentificationError('data contain NaN or infinite values')
        if not (math.isfinite(self.period_s) and self.period_s > 0.0):
            raise IdentificationError(f'period_s must be > 0, got {self.period_s!r}')

    def __len__(self):
        return self.u_v2.size

    def split(self, holdout_fraction):
        """Return ``(estimation, held_out)``: the leading and the trailing part."""
        if not 0.0 <= holdout_fraction < 1.0:
            raise IdentificationError(
                f'holdout fraction must be in [0, 1), got {holdout_fraction!r}')
        cut = int(round(len(self) * (1.0 - holdout_fraction)))
        est = IoData(self.u_v2[:cut], self.y_n[:cut], self.period_s, self.source)
        val = IoData(self.u_v2[cut:], self.y_n[cut:], self.period_s, self.source)
        return est, val


def fitness_percent(y, y_hat):
    """
    Return the normalised-RMSE fitness of MATLAB's ``compare``, in %.

    ``100 (1 - ||y - y_hat||_2 / ||y - mean(y)||_2)``: 100 is a perfect fit, 0 is no better
    than the mean, and it is negative for a worse fit.

    :raises IdentificationError: when ``y`` is constant (the fitness is undefined).
    """
    y = np.asarray(y, dtype=float)
    y_hat = np.asarray(y_hat, dtype=float)
    spread = np.linalg.norm(y - np.mean(y))
    if spread == 0.0:
        raise IdentificationError('fitness is undefined for a constant output')
    return float(100.0 * (1.0 - np.linalg.norm(y - y_hat) / spread))


def check_excitation(u_v2):
    """
    Refuse an input that does not excite the muscle.

    :raises NotExcitingError: when the input is constant or varies by less than
        ``MIN_RELATIVE_EXCITATION`` of its RMS (or ``MIN_ABSOLUTE_EXCITATION_V2``).
    """
    u = np.asarray(u_v2, dtype=float)
    std = float(np.std(u))
    rms = float(np.sqrt(np.mean(np.square(u)))) if u.size else 0.0
    if u.size < 2 or std < max(MIN_ABSOLUTE_EXCITATION_V2, MIN_RELATIVE_EXCITATION * rms):
        raise NotExcitingError(
            f'the input does not excite the muscle: V^2 has a standard deviation of '
            f'{std:.3g} V^2 around a mean of {float(np.mean(u)) if u.size else 0.0:.3g} V^2; '
            'record with a persistently exciting input (e.g. a random multi-level V^2 '
            'sequence held for 1 to 10 s per level)')


def companion(a_coeffs):
    """Observer canonical A for the denominator ``z**n + a_1 z**(n-1) + ... + a_n``."""
    a_coeffs = np.asarray(a_coeffs, dtype=float)
    n = a_coeffs.size
    mat = np.zeros((n, n))
    mat[:, 0] = -a_coeffs
    mat[:n - 1, 1:] = np.eye(n - 1)
    return mat


def _simulate(a_coeffs, b_coeffs, u, x0):
    """Noise-free output of the observer-canonical model from state ``x0``."""
    num = np.concatenate(([0.0], b_coeffs))
    den = np.concatenate(([1.0], a_coeffs))
    y, _ = lfilter(num, den, u, zi=np.asarray(x0, dtype=float))
    return y


def _free_response_basis(a_coeffs, n_samples):
    """Columns: the output from each unit initial state with zero input, shape (N, n)."""
    n = len(a_coeffs)
    zeros = np.zeros(n_samples)
    return np.column_stack([_simulate(a_coeffs, np.zeros(n), zeros, np.eye(n)[i])
                            for i in range(n)])


def _stabilise(a_coeffs, radius=0.999):
    """Reflect roots outside ``radius`` into the unit disc; return real coefficients."""
    roots = np.roots(np.concatenate(([1.0], a_coeffs)))
    mag = np.abs(roots)
    outside = mag > 1.0
    roots[outside] = roots[outside] / mag[outside] ** 2
    mag = np.abs(roots)
    roots = np.where(mag > radius, roots * radius / np.maximum(mag, 1e-300), roots)
    return np.real(np.poly(roots))[1:]


def arx_estimate(u, y, order):
    """
    Least-squares ARX estimate ``y[k] + sum a_i y[k-i] = sum b_i u[k-i] + c``.

    :return: ``(a, b, c)`` with ``a`` stabilised, ``c`` the equation offset.
    """
    n = order
    rows = len(y) - n
    if rows <= 2 * n + 1:
        raise IdentificationError(f'too few samples ({len(y)}) for order {n}')
    cols = [-y[n - i:len(y) - i] for i in range(1, n + 1)]
    cols += [u[n - i:len(u) - i] for i in range(1, n + 1)]
    cols.append(np.ones(rows))
    phi = np.column_stack(cols)
    theta, *_ = np.linalg.lstsq(phi, y[n:], rcond=None)
    return _stabilise(theta[:n]), theta[n:2 * n], float(theta[-1])


@dataclass
class FittedModel:
    """
    One identified model and its quality.

    ``a_coeffs``/``b_coeffs`` define the observer canonical form; ``offset_n`` is ``y_0``.
    Fitness values are in %, MSE in N**2.
    """

    order: int
    a_coeffs: np.ndarray
    b_coeffs: np.ndarray
    offset_n: float
    period_s: float
    fitness_estimation_pct: float
    mse_estimation_n2: float
    fitness_validation_pct: float = float('nan')
    mse_validation_n2: float = float('nan')
    identifiable: bool = True
    stable: bool = True
    condition: float = 1.0
    notes: list = field(default_factory=list)

    @property
    def a_d(self):
        return companion(self.a_coeffs)

    @property
    def b_d(self):
        return self.b_coeffs.reshape(-1, 1).copy()

    @property
    def c_d(self):
        c = np.zeros((1, self.order))
        c[0, 0] = 1.0
        return c

    def muscle_model(self):
        """Return the model as a :class:`~tcp_muscle_control.control.model.MuscleModel`."""
        return MuscleModel(self.a_d, self.b_d, self.c_d, 0.0, self.period_s)

    @property
    def dc_gain(self):
        den = 1.0 + float(np.sum(self.a_coeffs))
        return float(np.sum(self.b_coeffs)) / den if den != 0.0 else math.inf

    @property
    def poles(self):
        return np.roots(np.concatenate(([1.0], self.a_coeffs)))

    def continuous_first_order(self):
        """
        Inverse ZOH of a first-order model: ``(a_c, b_c)`` in 1/s and N/(V**2 s).

        :raises IdentificationError: when the model is not first order or its pole is not in
            (0, 1) (no real continuous equivalent).
        """
        if self.order != 1:
            raise IdentificationError('inverse ZOH to (a_c, b_c) is defined here for order 1')
        a_d = -float(self.a_coeffs[0])
        b_d = float(self.b_coeffs[0])
        if not 0.0 < a_d < 1.0:
            raise IdentificationError(f'discrete pole {a_d:.6g} has no real continuous '
                                      'first-order equivalent')
        a_c = math.log(a_d) / self.period_s
        return a_c, b_d * a_c / (a_d - 1.0)

    def predict(self, u, y=None):
        """
        Simulate the model on ``u``; with ``y`` the initial state is estimated from it.

        :return: the predicted force, N.
        """
        u = np.asarray(u, dtype=float)
        free = _simulate(self.a_coeffs, self.b_coeffs, u, np.zeros(self.order))
        free = free + self.offset_n
        if y is None:
            return free
        basis = _free_response_basis(self.a_coeffs, u.size)
        x0, *_ = np.linalg.lstsq(basis, np.asarray(y, dtype=float) - free, rcond=None)
        return free + basis @ x0


def fit_order(data, order):
    """
    Fit one order by the prediction error method (output error) on ``data``.

    :raises IdentificationError: when the data are too short for the order.
    """
    u, y = data.u_v2, data.y_n
    n = order
    a0, b0, c_arx = arx_estimate(u, y, n)
    den0 = 1.0 + np.sum(a0)
    offset0 = c_arx / den0 if abs(den0) > 1e-9 else float(np.mean(y))
    # Scale so every parameter is of order one for the solver.
    u_scale = max(float(np.std(u)), 1e-12)
    y_scale = max(float(np.std(y)), 1e-12)
    basis0 = _free_response_basis(a0, len(y))
    free0 = _simulate(a0, b0, u, np.zeros(n)) + offset0
    x00, *_ = np.linalg.lstsq(basis0, y - free0, rcond=None)

    def unpack(theta):
        a = theta[:n]
        b = theta[n:2 * n] * y_scale / u_scale
        c = theta[2 * n] * y_scale
        x0 = theta[2 * n + 1:] * y_scale
        return a, b, c, x0

    def residual(theta):
        a, b, c, x0 = unpack(theta)
        # A trial step may make the model unstable; a large finite residual rejects it.
        with np.errstate(all='ignore'):
            res = (_simulate(a, b, u, x0) + c - y) / y_scale
        return np.nan_to_num(res, nan=1e6, posinf=1e6, neginf=-1e6)

    theta0 = np.concatenate((a0, b0 * u_scale / y_scale, [offset0 / y_scale],
                             x00 / y_scale))
    sol = least_squares(residual, theta0, method='lm', xtol=1e-12, ftol=1e-12,
                        max_nfev=200 * (len(theta0) + 1))
    a, b, c, _ = unpack(sol.x)
    sv = np.linalg.svd(sol.jac, compute_uv=False)
    condition = float(sv[0] / sv[-1]) if sv[-1] > 0.0 else math.inf
    y_hat = y - sol.fun * y_scale
    model = FittedModel(order=n, a_coeffs=np.array(a), b_coeffs=np.array(b),
                        offset_n=float(c), period_s=data.period_s,
                        fitness_estimation_pct=fitness_percent(y, y_hat),
                        mse_estimation_n2=float(np.mean(np.square(y - y_hat))),
                        condition=condition)
    model.stable = bool(np.all(np.abs(model.poles) < 1.0))
    model.identifiable = bool(sv[-1] > RANK_TOLERANCE * sv[0])
    if not model.stable:
        model.notes.append('unstable')
    if not model.identifiable:
        model.notes.append('not identifiable from these data (rank-deficient Jacobian)')
    if not sol.success:
        model.notes.append(f'solver: {sol.message}')
    return model


@dataclass
class IdentificationResult:
    """Every fitted order, the recommended one and where the data came from."""

    models: list
    recommended: FittedModel
    source: str
    n_estimation: int
    n_validation: int
    period_s: float


def recommend(models, tolerance_pct=1.0):
    """
    Return the lowest identifiable, stable order within ``tolerance_pct`` of the best.

    Fitness on held-out data decides when there is any, estimation fitness otherwise:
    parsimony wins unless a higher order is clearly better.
    """
    usable = [m for m in models if m.identifiable and m.stable]
    if not usable:
        raise IdentificationError('no order gave a stable, identifiable model')

    def score(m):
        return m.fitness_validation_pct if math.isfinite(m.fitness_validation_pct) \
            else m.fitness_estimation_pct

    best = max(score(m) for m in usable)
    return min((m for m in usable if score(m) >= best - tolerance_pct), key=lambda m: m.order)


def identify(data, orders=range(1, MAX_ORDER + 1), holdout_fraction=0.3, tolerance_pct=1.0):
    """
    Fit every order in ``orders`` and recommend one.

    :param data: :class:`IoData`.
    :param holdout_fraction: trailing fraction kept out of the fit, for validation.
    :raises NotExcitingError: when the input does not excite the muscle.
    :raises IdentificationError: when no order can be fitted.
    """
    orders = sorted(set(int(o) for o in orders))
    if not orders or orders[0] < 1 or orders[-1] > MAX_ORDER:
        raise IdentificationError(f'orders must be within 1..{MAX_ORDER}, got {orders}')
    est, val = data.split(holdout_fraction)
    check_excitation(est.u_v2)
    models = []
    for order in orders:
        if len(est) <= 4 * order + 2:
            continue
        model = fit_order(est, order)
        if len(val) > order + 1 and np.std(val.y_n) > 0.0:
            y_hat = model.predict(val.u_v2, val.y_n)
            model.fitness_validation_pct = fitness_percent(val.y_n, y_hat)
            model.mse_validation_n2 = float(np.mean(np.square(val.y_n - y_hat)))
        models.append(model)
    if not models:
        raise IdentificationError(f'too few samples ({len(data)}) to fit any order')
    return IdentificationResult(models, recommend(models, tolerance_pct), data.source,
                                len(est), len(val), data.period_s)


def load_csv(path, period_s=None):
    """
    Read a CSV with a header row: ``voltage_squared`` (V**2), ``force_n`` (N), optional ``t_s``.

    Row k holds the force sampled at t_k and the V**2 applied from t_k to t_(k+1). The period
    is the median spacing of ``t_s`` unless given.

    :raises IdentificationError: on a missing column or an unreadable file.
    """
    try:
        with open(path, newline='', encoding='utf-8') as stream:
            rows = list(csv.DictReader(stream))
    except OSError as exc:
        raise IdentificationError(f'{path}: cannot read: {exc.strerror}') from None
    if not rows:
        raise IdentificationError(f'{path}: no data rows')
    for col in (CSV_INPUT_COLUMN, CSV_OUTPUT_COLUMN):
        if col not in rows[0]:
            raise IdentificationError(f'{path}: missing column {col!r} (have '
                                      f'{", ".join(rows[0])})')
    try:
        u = np.array([float(r[CSV_INPUT_COLUMN]) for r in rows])
        y = np.array([float(r[CSV_OUTPUT_COLUMN]) for r in rows])
        t = (np.array([float(r[CSV_TIME_COLUMN]) for r in rows])
             if CSV_TIME_COLUMN in rows[0] else None)
    except (TypeError, ValueError) as exc:
        raise IdentificationError(f'{path}: not a number: {exc}') from None
    if period_s is None:
        if t is None or t.size < 2:
            raise IdentificationError(f'{path}: no {CSV_TIME_COLUMN!r} column; give the period')
        period_s = float(np.median(np.diff(t)))
    return IoData(u, y, period_s, f'{Path(path).name} (csv)')


def align_inputs(force_times_ns, input_times_ns, input_values):
    """
    Give each force sample the input that acted until the next sample.

    ``u[k]`` is the last input received before force sample k+1 (the last sample uses the
    last input received after it). Force samples before the first input are dropped.

    :return: ``(index_of_first_kept_sample, u)``.
    """
    ft = np.asarray(force_times_ns, dtype=np.int64)
    it = np.asarray(input_times_ns, dtype=np.int64)
    iv = np.asarray(input_values, dtype=float)
    order = np.argsort(it, kind='stable')
    it, iv = it[order], iv[order]
    nxt = np.append(ft[1:], np.iinfo(np.int64).max)
    idx = np.searchsorted(it, nxt, side='left') - 1
    first = int(np.searchsorted(idx, 0, side='left'))
    # The first kept sample needs an input received at or after it (or before).
    return first, iv[idx[first:]]


def load_bag(path, finger, input_topic='applied', namespace=None):
    """
    Read one finger's V**2 and force from a rosbag2 (MCAP or sqlite3) without ROS.

    Only those two topics are decoded: a robot's bag may hold any other topics and types.

    :param finger: finger name; topics ``<ns>/<finger>/force`` and
        ``<ns>/<finger>/applied_voltage_squared`` (or ``voltage_squared``).
    :param input_topic: ``'applied'`` (what the DAC applied, preferred), ``'command'``
        (what the controller asked for) or ``'auto'`` (applied if recorded, else command).
    :param namespace: the hand's namespace ``<ns>`` (default: detected, when the bag holds
        exactly one hand; ``/hand`` when it holds none).
    :raises IdentificationError: when the bag or a topic is missing.
    :raises NamespaceError: for a namespace that is invalid, not in the bag or ambiguous.
    """
    from tcp_muscle_control.bag.storage import BagError, BagReader
    from tcp_muscle_control.bag.topics import (applied_topic, command_topic, force_topic,
                                               resolve_namespace)
    try:
        reader = BagReader(path)
    except BagError as exc:
        raise IdentificationError(f'{path}: cannot open bag: {exc}') from None
    try:
        inputs = {'applied': ('applied_voltage_squared',),
                  'command': ('voltage_squared',)}.get(input_topic)
        namespace, _ = resolve_namespace({n: t.msgtype for n, t in reader.topics.items()},
                                         namespace, str(path), inputs)
        forces = force_topic(finger, namespace)
        applied = applied_topic(finger, namespace)
        command = command_topic(finger, namespace)
        topics = set(reader.topics)
        if input_topic == 'auto':
            in_topic = applied if applied in topics else command
        else:
            in_topic = applied if input_topic == 'applied' else command
        for topic in (forces, in_topic):
            if topic not in topics:
                raise IdentificationError(f'{path}: topic {topic} not recorded (have '
                                          f'{", ".join(sorted(topics))})')
        ft, fy, it, iv = [], [], [], []
        for item, msg in reader.decoded({forces, in_topic}):
            if item.topic == forces:
                ft.append(item.timestamp_ns)
                fy.append(float(msg.wrench.force.z))
            else:
                it.append(item.timestamp_ns)
                iv.append(float(msg.data))
        skipped = reader.skipped_lines()
    except BagError as exc:
        raise IdentificationError(str(exc)) from None
    finally:
        reader.close()
    if skipped:
        raise IdentificationError(f'{path}: ' + '; '.join(skipped))
    if len(ft) < 3 or not iv:
        raise IdentificationError(f'{path}: too few messages ({len(ft)} forces, {len(iv)} '
                                  'inputs)')
    ft = np.asarray(ft, dtype=np.int64)
    order = np.argsort(ft, kind='stable')
    ft, fy = ft[order], np.asarray(fy)[order]
    first, u = align_inputs(ft, it, iv)
    period_s = float(np.median(np.diff(ft))) * 1e-9
    return IoData(u, fy[first:], period_s, f'{Path(path).name} ({forces}, {in_topic})')


def load_data(path, finger=None, input_topic='applied', period_s=None, namespace=None):
    """
    Load a CSV (``.csv``) or a bag (anything else) into :class:`IoData`.

    :param namespace: the hand's namespace in a bag (see :func:`load_bag`).
    """
    if str(path).lower().endswith('.csv'):
        return load_csv(path, period_s)
    if finger is None:
        raise IdentificationError('a bag needs the finger whose topics to read')
    data = load_bag(path, finger, input_topic, namespace)
    if period_s is not None:
        data.period_s = float(period_s)
    return data


def _fmt_list(values):
    return scalar_list((float(v) for v in values), 10)


def model_fragment(result, finger):
    """
    Return the rcl ``--params-file`` YAML text for an identified model.

    Sections match the nodes in any hand namespace (``/**/...``), as the hand's own params
    file does.

    * ``/**/muscle_sim``: ``<finger>.model.a_c`` and ``<finger>.model.b_c`` from the
      first-order model (inverse ZOH), which the simulator and ``params.muscle_sim.load_model``
      read.
    * ``/**/<finger>/identified_model``: the recommended model of any order, as discrete
      matrices ``a_d`` (row-major, n*n), ``b_d`` (n), ``c_d`` (n), ``d_d``, with ``order``,
      ``period_s``, ``offset_n`` and the fitness values. No node runs under that name, so
      rcl ignores the section at run time; tools read it with ``params.files.ParamFile``.
    * ``/**/<finger>/force_controller``: ``mpc.model.a_d``, ``b_d``, ``c_d`` and
      ``period_s``, the same model for the ``mpc`` controller, so the fragment given after
      the hand's config makes the MPC predict with it.
    """
    rec = result.recommended
    first = next((m for m in result.models if m.order == 1), None)
    lines = [f'# Muscle model of the {finger} finger, identified by prediction error '
             '(output error).',
             f'# data: {result.source}; {result.n_estimation} estimation and '
             f'{result.n_validation} held-out samples at T = {result.period_s:.6g} s',
             '# order  fit_est_%  fit_val_%  mse_val_N2  notes']
    for m in result.models:
        lines.append(f'#   {m.order}    {m.fitness_estimation_pct:8.3f}  '
                     f'{m.fitness_validation_pct:8.3f}  {m.mse_validation_n2:10.3g}  '
                     f'{"; ".join(m.notes)}')
    lines.append(f'# recommended order: {rec.order}')
    if first is not None:
        try:
            a_c, b_c = first.continuous_first_order()
        except IdentificationError as exc:
            lines.append(f'# no first-order continuous model: {exc}')
        else:
            lines += ['/**/muscle_sim:', '  ros__parameters:', f'    {finger}:',
                      '      model:',
                      f'        a_c: {scalar(a_c, 10)}            # 1/s (A_D = '
                      f'{-first.a_coeffs[0]:.6g})',
                      f'        b_c: {scalar(b_c, 10)}            # N/(V^2 s) (B_D = '
                      f'{first.b_coeffs[0]:.6g})']
    a_d = rec.a_d.reshape(-1)
    lines += [f'/**/{finger}/identified_model:', '  ros__parameters:',
              f'    order: {rec.order}',
              f'    period_s: {scalar(rec.period_s, 10)}',
              f'    a_d: {_fmt_list(a_d)}',
              f'    b_d: {_fmt_list(rec.b_d.reshape(-1))}',
              f'    c_d: {_fmt_list(rec.c_d.reshape(-1))}',
              '    d_d: 0.0',
              f'    offset_n: {scalar(rec.offset_n, 10)}',
              f'    dc_gain_n_per_v2: {scalar(rec.dc_gain, 10)}',
              f'    fitness_estimation_pct: {scalar(round(rec.fitness_estimation_pct, 4))}',
              f'    fitness_validation_pct: {scalar(round(rec.fitness_validation_pct, 4))}',
              '# The MPC predicts with the recommended model (controller: mpc).',
              f'/**/{finger}/force_controller:', '  ros__parameters:', '    mpc:',
              '      model:',
              f'        a_d: {_fmt_list(a_d)}',
              f'        b_d: {_fmt_list(rec.b_d.reshape(-1))}',
              f'        c_d: {_fmt_list(rec.c_d.reshape(-1))}',
              f'        period_s: {scalar(rec.period_s, 10)}']
    return '\n'.join(lines) + '\n'


def load_identified_model(path, finger, namespace='/hand'):
    """
    Read a ``<ns>/<finger>/identified_model`` section back as a MuscleModel.

    :raises IdentificationError: when the section is missing or malformed.
    """
    from tcp_muscle_control.params.files import ParamFile
    from tcp_muscle_control.hand_names import finger_topic
    raw = ParamFile(path).node_params(finger_topic(namespace, finger, 'identified_model'))
    try:
        n = int(raw['order'])
        a = np.asarray(raw['a_d'], dtype=float).reshape(n, n)
        return MuscleModel(a, np.asarray(raw['b_d'], dtype=float), np.asarray(
            raw['c_d'], dtype=float), float(raw.get('d_d', 0.0)), float(raw['period_s']))
    except (KeyError, TypeError, ValueError) as exc:
        raise IdentificationError(f'{path}: no valid identified model for {finger}: '
                                  f'{exc}') from None
