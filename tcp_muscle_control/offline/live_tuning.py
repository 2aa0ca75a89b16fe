"""
The pure part of live TSK fine-tuning (``tune --live``): candidates, scores, the resumable log.

The search is CMA-ES (the ``cma`` package) on the decision vector of
:mod:`tcp_muscle_control.offline.tuning` (logs of the five membership parameters, k_p, k_i and
the back-calculation tracking time), started at the simulation optimum with a small step,
anti-windup mode and V_max fixed. Each candidate is scored by Eq. 11 on the measured force
of one episode: the mean of ``(r - y)**2`` over the force samples of the episode, ``r``
the setpoint in force when the sample arrived.

The log is JSON lines, one record per event, appended and flushed as it happens:

* ``{"type": "start", ...}``: finger, V_max, the start set, the search settings;
* ``{"type": "candidate", "generation", "index", "x", "params", "score", ...}``: one
  scored candidate (``score`` null when the episode was aborted);
* ``{"type": "abort", "reason"}``: a safety abort;
* ``{"type": "final", "set", "score"}``: re-measurements of the start and best sets.

A run given an existing log resumes it: the start record is taken from the log (not from the
files, which a finished run overwrites), every complete generation is replayed into CMA-ES
with its logged candidates and scores, and a generation cut short continues with its logged
candidates counted.
"""

from dataclasses import dataclass, field, replace
import json
import math
from pathlib import Path
from typing import Optional

import numpy as np

from tcp_muscle_control.control.laws import TskParams
from tcp_muscle_control.offline.tuning import decode, encode, LOWER, UPPER

TSK_KEYS = ('v_max_v', 'm_nb_n', 'sigma_nb_n', 'sigma_s_n', 'm_pb_n', 'sigma_pb_n', 'kp', 'ki')


def eq11_score(setpoints_n, forces_n, skip_first=False):
    """
    Eq. 11 on one episode: the mean squared error of the measured force, N**2.

    :param skip_first: leave out the first sample of each setpoint (the first sample, and
        every one whose setpoint differs from the sample before): its force was set by the
        command computed before the setpoint changed, so no law can act on it, and it only
        adds the same large error, and the jitter of the old level, to every candidate.
    """
    r = np.asarray(setpoints_n, dtype=float)
    y = np.asarray(forces_n, dtype=float)
    if skip_first and r.size:
        keep = np.r_[False, r[1:] == r[:-1]]
        r, y = r[keep], y[keep]
    if r.size == 0:
        return math.inf
    return float(np.mean(np.square(r - y)))


@dataclass(frozen=True)
class Comparison:
    """
    Re-measured scores of two sets compared: means, spreads and Welch's t.

    ``difference`` is ``mean_start - mean_tuned`` (positive: the tuned set is better) and
    ``se`` its standard error, ``sqrt(sd_start**2 / n_start + sd_tuned**2 / n_tuned)``;
    ``significant`` when the difference exceeds ``margin`` standard errors.
    """

    n_start: int
    mean_start: float
    sd_start: float
    n_tuned: int
    mean_tuned: float
    sd_tuned: float
    difference: float
    se: float
    t: float
    dof: float
    margin: float

    @property
    def significant(self):
        """True when the tuned set is better by more than ``margin`` standard errors."""
        return self.difference > self.margin * self.se

    @property
    def relative(self):
        """The difference as a fraction of the start set's mean."""
        return self.difference / self.mean_start

    def summary(self):
        """One line: both means, their spreads, the episodes, the gain and its t."""
        micro = 1e6
        return (f'start {self.mean_start * micro:.1f} (sd {self.sd_start * micro:.1f}, '
                f'{self.n_start} episodes), tuned {self.mean_tuned * micro:.1f} (sd '
                f'{self.sd_tuned * micro:.1f}, {self.n_tuned} episodes) 1e-6 N^2: tuned '
                f'{-100.0 * self.relative:+.1f} %, start - tuned {self.difference * micro:.1f} '
                f'+- {self.se * micro:.1f}e-6 N^2, Welch t {self.t:.2f} (dof {self.dof:.1f}), '
                + ('significant' if self.significant else 'not significant')
                + f' at {self.margin:g} SE')


def compare_scores(start_scores, tuned_scores, margin=2.0):
    """
    Compare re-measured episode scores of the start and the tuned set (Welch's t-test).

    :param margin: how many standard errors of the difference make it significant.
    :raises ValueError: with fewer than two scores of either set.
    """
    a = np.asarray(start_scores, dtype=float)
    b = np.asarray(tuned_scores, dtype=float)
    if a.size < 2 or b.size < 2:
        raise ValueError('a comparison needs at least two scores of each set')
    va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
    se = math.sqrt(va + vb)
    diff = float(a.mean() - b.mean())
    t = diff / se if se > 0.0 else math.copysign(math.inf, diff) if diff else 0.0
    dof = ((va + vb) ** 2 / (va ** 2 / (a.size - 1) + vb ** 2 / (b.size - 1))
           if va + vb > 0.0 else float(a.size + b.size - 2))
    return Comparison(int(a.size), float(a.mean()), float(a.std(ddof=1)), int(b.size),
                      float(b.mean()), float(b.std(ddof=1)), diff, se, float(t), float(dof),
                      float(margin))


def parameter_values(params, anti_windup, tracking_time_s):
    """Return the controller parameters that set a TSK candidate: ``{name: value}``."""
    out = {'controller': 'tsk', 'anti_windup': anti_windup,
           'tracking_time_s': float(tracking_time_s)}
    out.update({f'tsk.{k}': float(getattr(params, k)) for k in TSK_KEYS})
    return out


def params_from_values(values):
    """Return ``(TskParams, anti_windup, tracking_time_s)`` from controller parameters."""
    return (TskParams(*(float(values[f'tsk.{k}']) for k in TSK_KEYS)),
            str(values['anti_windup']), float(values['tracking_time_s']))


class LogError(ValueError):
    """A tuning log cannot be resumed (unreadable, or for another finger or V_max)."""


@dataclass
class LiveLog:
    """The JSON-lines log of a live tuning run: read back, appended to as it runs."""

    path: Path
    records: list = field(default_factory=list)

    @classmethod
    def open(cls, path):
        """Read ``path`` if it exists (a run to resume), else start an empty log."""
        path = Path(path)
        log = cls(path)
        if path.exists():
            for number, line in enumerate(path.read_text(encoding='utf-8').splitlines(), 1):
                if not line.strip():
                    continue
                try:
                    log.records.append(json.loads(line))
                except json.JSONDecodeError as exc:
                    raise LogError(f'{path}:{number}: not a JSON line: {exc}') from None
        return log

    def append(self, record):
        """Append one record and flush it to disk."""
        self.records.append(record)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with open(self.path, 'a', encoding='utf-8') as stream:
            stream.write(json.dumps(record) + '\n')
            stream.flush()

    @property
    def start(self):
        """The start record, or None for a new log."""
        return next((r for r in self.records if r.get('type') == 'start'), None)

    def candidates(self):
        """Scored candidate records, in order."""
        return [r for r in self.records if r.get('type') == 'candidate'
                and r.get('score') is not None]

    @property
    def elapsed_s(self):
        """Episode time spent over every run of this log, s."""
        return float(sum(r.get('duration_s', 0.0) for r in self.records
                         if r.get('type') == 'candidate'))


class LiveSearch:
    """
    CMA-ES over TSK candidates, resumable from a :class:`LiveLog`.

    :param start: ``(TskParams, anti_windup, tracking_time_s)``, the simulation optimum.
    :param sigma0: initial step on the log-scale decision vector.
    :param popsize: candidates per generation.
    :param seed: the optimiser's seed.
    """

    def __init__(self, start, sigma0=0.1, popsize=6, seed=1):
        import cma

        self.start_params, self.anti_windup, self.start_tt = start
        self.v_max_v = self.start_params.v_max_v
        x0 = np.clip(encode(self.start_params, self.start_tt), LOWER, UPPER)
        self.es = cma.CMAEvolutionStrategy(x0.tolist(), float(sigma0), {
            'bounds': [LOWER.tolist(), UPPER.tolist()], 'verbose': -9,
            'popsize': int(popsize), 'seed': int(seed) % (2 ** 31 - 1) + 1})
        self.generation = 0
        self._asked = []
        self._scores = []
        self._pending_xs = None
        self._sampled = False
        self.best: Optional[tuple] = None

    def decode(self, x):
        """Return ``(TskParams, tracking_time_s)`` of a vector, at the fixed V_max."""
        return decode(x, self.v_max_v)

    def replay(self, records):
        """Feed logged candidate records (in order) back into the search."""
        for rec in records:
            if rec['generation'] != self.generation:
                raise LogError(f'log out of order at generation {rec["generation"]}')
            self._asked.append(np.asarray(rec['x'], dtype=float))
            self._record(rec['score'], self._asked[-1])

    def ask(self):
        """Return the next candidate vector of the current generation."""
        if self._pending_xs is None:
            sampled = self.es.ask()
            self._sampled = True
            self._pending_xs = [np.asarray(x) for x in sampled[len(self._scores):]]
        return self._pending_xs[0]

    def tell(self, x, score):
        """Record the score of the candidate :meth:`ask` returned."""
        self._pending_xs.pop(0)
        self._asked.append(np.asarray(x, dtype=float))
        self._record(score, self._asked[-1])

    def _record(self, score, x):
        score = float(score)
        self._scores.append(score)
        if self.best is None or score < self.best[0]:
            self.best = (score, np.asarray(x, dtype=float))
        if len(self._scores) == self.es.popsize:
            if not self._sampled:
                self.es.ask()
            self.es.tell([list(v) for v in self._asked], self._scores)
            self.generation += 1
            self._asked, self._scores = [], []
            self._pending_xs, self._sampled = None, False

    @property
    def index(self):
        """Index of the next candidate within its generation."""
        return len(self._scores)


def start_record(finger, namespace, start, settings):
    """Return the log's first record: what the run tunes and how."""
    params, anti_windup, tt = start
    return {'type': 'start', 'finger': finger, 'namespace': namespace,
            'v_max_v': params.v_max_v, 'start': parameter_values(params, anti_windup, tt),
            **settings}


def start_from_record(record):
    """Return ``(TskParams, anti_windup, tracking_time_s)`` of a start record."""
    return params_from_values(record['start'])


def check_resumable(record, finger, v_max_v):
    """
    Refuse to resume a log made for another finger or a higher V_max.

    :raises LogError: naming what differs.
    """
    if record['finger'] != finger:
        raise LogError(f'the log tunes {record["finger"]!r}, not {finger!r}')
    if record['v_max_v'] > v_max_v + 1e-9:
        raise LogError(f'the log tunes at V_max {record["v_max_v"]:g} V, above the finger\'s '
                       f'{v_max_v:g} V')


def with_v_max(start, v_max_v):
    """Return the start set at the finger's V_max (never above it)."""
    params, anti_windup, tt = start
    return replace(params, v_max_v=float(v_max_v)), anti_windup, tt
