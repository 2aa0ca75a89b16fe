"""
``tune --live``: CMA-ES fine-tuning of one finger's TSK set on the running hand.

Only the hand's public interface is used: the controller's parameters
(``<ns>/<finger>/force_controller/set_parameters``, ``get_parameters``), its setpoint topic
(``<ns>/<finger>/force_setpoint``), the measured force (``<ns>/<finger>/force``), its command
(``<ns>/<finger>/voltage_squared``), its ``~/enable`` service, ``<ns>/estop`` and
``/diagnostics``. Works the same on the sim backend and on hardware.

Each candidate (``--episodes`` times; its score is the mean): a cool-down at setpoint 0,
then the parameters are set and the integral cleared (``~/reset_integral``), and the finger is
driven through ``--steps`` (each held ``--hold-s``, the scored ones for exactly
``round(hold_s / T)`` samples); the first level only brings the muscle to a common starting
force, and the score is Eq. 11 on the measured force over the others
(:mod:`tcp_muscle_control.offline.live_tuning`). The first candidate of a new run is the start
set itself (the simulation optimum), so its live score is the reference. With
``--repeat-best`` the start and the best set are re-measured alternately and compared by
Welch's t (:func:`~tcp_muscle_control.offline.live_tuning.compare_scores`); with two or more
re-measurements each, the tuned set is written only if it is better by more than
``--margin-se`` standard errors.

Safety: every candidate's ``tsk.v_max_v`` is the finger's V_max (the lower of the config's
and the running controller's), never above it, and the run aborts when a command above
V_max**2 is seen; it aborts, sets the setpoint to 0 and disables the finger when the
controller or any node of the hand reports an ERROR (fault, stale measurement), when no force
sample arrives for ``--stale-s``, or when the e-stop is latched (then the controller has
zeroed itself; the tool only sets the setpoint to 0). Exit code 3 on an abort; the log keeps
everything scored so far and a second run with the same ``--log`` resumes.
"""

import dataclasses
import math
from pathlib import Path
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.srv import GetParameters, SetParameters
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.qos import qos_profile_sensor_data
from std_msgs.msg import Bool, Float64
from std_srvs.srv import SetBool, Trigger

from tcp_muscle_control import contract
from tcp_muscle_control import hand_names as names
from tcp_muscle_control.contract_ros import CommandInput
from tcp_muscle_control.hand_names import FINGERS
from tcp_muscle_control.nodes.common import COMMAND_QOS, LATCHED_QOS
from tcp_muscle_control.offline.live_tuning import (check_resumable, compare_scores, eq11_score,
                                                    LiveLog, LiveSearch, LogError,
                                                    parameter_values, params_from_values,
                                                    start_from_record, start_record, with_v_max)
from tcp_muscle_control.offline.tuning import fragment_lines
from tcp_muscle_control.params.controller import (CONTROLLER_PARAMS, controller_values,
                                                  FingerConfig, load_finger_config,
                                                  write_finger_fragment)
from tcp_muscle_control.params.declared import check_section
from tcp_muscle_control.params.files import ConfigError, ParamFile

EXIT_ABORTED = 3
ERROR_LEVEL = 2


class Aborted(RuntimeError):
    """A safety condition stopped the run; the message says which."""


class LiveFinger(Node):
    """The tuner's side of one finger of a running hand."""

    def __init__(self, namespace, finger, stale_s, period_s=0.2, **kwargs):
        super().__init__('tune_live', **kwargs)
        self.period_s = float(period_s)
        self.ns = namespace
        self.finger = finger
        self.stale_s = float(stale_s)
        self.controller = names.controller_node(namespace, finger)
        self.setpoint_pub = self.create_publisher(
            Float64, names.finger_topic(namespace, finger, 'force_setpoint'), LATCHED_QOS)
        self.create_subscription(WrenchStamped, names.finger_topic(namespace, finger, 'force'),
                                 self._on_force, qos_profile_sensor_data)
        self.create_subscription(Float64, names.finger_topic(namespace, finger,
                                                             'voltage_squared'),
                                 self._on_command, COMMAND_QOS)
        # The e-stop as the hand's nodes read it: any publisher's QoS, each sample once, an
        # engage never dropped, every dropped sample counted and a dropped command logged.
        estop = contract.endpoint('estop')
        self.estop_input = CommandInput(self, Bool, names.hand_topic(namespace, estop.name),
                                        self._on_estop, estop.readers,
                                        always=lambda msg: msg.data)
        self.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 50)
        self.set_client = self.create_client(SetParameters, f'{self.controller}/set_parameters')
        self.get_client = self.create_client(GetParameters, f'{self.controller}/get_parameters')
        self.enable_client = self.create_client(SetBool, f'{self.controller}/enable')
        self.reset_client = self.create_client(Trigger, f'{self.controller}/reset_integral')
        self.exe = SingleThreadedExecutor(context=kwargs.get('context'))
        self.exe.add_node(self)
        self.setpoint_n = 0.0
        self.samples = []
        self.recording = False
        self.last_force_s = None
        self.sample_count = 0
        self.max_command_v2 = 0.0
        self.u_limit_v2 = math.inf
        self.estop = False
        self.fault = None
        # Another finger's controller may be idle or faulted without concerning this one.
        self.other_controllers = {names.controller_node(namespace, f) for f in FINGERS
                                  if f != finger}

    # ----------------------------------------------------------------- inputs

    def _on_force(self, msg):
        self.last_force_s = time.monotonic()
        self.sample_count += 1
        if self.recording:
            self.samples.append((self.setpoint_n, msg.wrench.force.z))

    def _on_command(self, msg):
        self.max_command_v2 = max(self.max_command_v2, msg.data)
        if msg.data > self.u_limit_v2 * (1.0 + 1e-9) and self.fault is None:
            self.fault = (f'command {msg.data:.3f} V^2 above V_max^2 = {self.u_limit_v2:.3f} '
                          'V^2')

    def _on_estop(self, msg):
        self.estop = bool(msg.data)

    def _on_diag(self, msg):
        for st in msg.status:
            level = st.level[0] if isinstance(st.level, (bytes, bytearray)) else int(st.level)
            ours = st.name.startswith(self.ns + '/') and st.name not in self.other_controllers
            if level >= ERROR_LEVEL and ours and self.fault is None:
                self.fault = f'{st.name}: {st.message}'

    # ----------------------------------------------------------------- plumbing

    def spin_for(self, duration_s, check=True):
        """Spin for ``duration_s``; raise :class:`Aborted` on a safety condition."""
        end = time.monotonic() + duration_s
        while True:
            if check:
                self.check_safety()
            left = end - time.monotonic()
            if left <= 0.0:
                return
            self.exe.spin_once(timeout_sec=min(0.02, left))

    def spin_until(self, predicate, timeout_s):
        end = time.monotonic() + timeout_s
        while not predicate() and time.monotonic() < end:
            self.exe.spin_once(timeout_sec=0.02)
        return bool(predicate())

    def _unsafe(self):
        try:
            self.check_safety()
        except Aborted:
            return True
        return False

    def check_safety(self):
        if self.estop:
            raise Aborted('e-stop latched')
        if self.fault is not None:
            raise Aborted(self.fault)
        if self.last_force_s is not None and time.monotonic() - self.last_force_s > self.stale_s:
            raise Aborted(f'stale: no force sample for {self.stale_s:g} s')

    def call(self, client, request, timeout_s=10.0):
        if not client.wait_for_service(timeout_sec=timeout_s):
            raise ConnectionError(f'service {client.srv_name} not available')
        future = client.call_async(request)
        if not self.spin_until(future.done, timeout_s):
            raise ConnectionError(f'service {client.srv_name} did not answer')
        return future.result()

    def wait_ready(self, timeout_s):
        """Wait for the controller's services and for force samples."""
        if not self.spin_until(lambda: self.last_force_s is not None, timeout_s):
            raise ConnectionError(f'no force samples on {self.finger} within {timeout_s:g} s')
        for client in (self.set_client, self.get_client, self.enable_client,
                       self.reset_client):
            if not client.wait_for_service(timeout_sec=timeout_s):
                raise ConnectionError(f'service {client.srv_name} not available')
        # A run resumed after an abort finds the finger disabled.
        self.call(self.enable_client, SetBool.Request(data=True))

    def get_parameters(self, keys):
        req = GetParameters.Request(names=list(keys))
        res = self.call(self.get_client, req)
        return {k: parameter_value_to_python(v) for k, v in zip(keys, res.values)}

    def set_parameters(self, values):
        req = SetParameters.Request(parameters=[
            Parameter(k, value=v).to_parameter_msg() for k, v in values.items()])
        res = self.call(self.set_client, req)
        bad = [f'{k}: {r.reason}' for k, r in zip(values, res.results) if not r.successful]
        if bad:
            raise Aborted('parameters refused: ' + '; '.join(bad))

    def next_sample(self):
        """
        Wait for the next force sample.

        A setpoint sent just after a sample is in place for the next one, so every episode
        changes its setpoints at the same phase of the sample clock and the scores of
        candidates are comparable.
        """
        count = self.sample_count
        if not self.spin_until(lambda: self.sample_count > count, self.stale_s):
            raise Aborted(f'stale: no force sample for {self.stale_s:g} s')
        self.check_safety()

    def send_setpoint(self, force_n):
        self.setpoint_n = float(force_n)
        self.setpoint_pub.publish(Float64(data=self.setpoint_n))

    def make_safe(self, disable):
        """Setpoint 0 and, unless the e-stop already zeroed it, disable the finger."""
        self.send_setpoint(0.0)
        if disable:
            try:
                self.call(self.enable_client, SetBool.Request(data=False), 5.0)
            except ConnectionError:
                pass

    # ----------------------------------------------------------------- an episode

    def episode(self, values, steps_n, hold_s, cooldown_s, skip_first=False):
        """Cool down, set the candidate, run the steps; return ``(score, samples, max u)``."""
        # Time outside the loop (the optimiser, the log) is not a stale measurement.
        self.last_force_s = None
        if not self.spin_until(lambda: self.last_force_s is not None, self.stale_s):
            raise Aborted(f'stale: no force sample for {self.stale_s:g} s')
        self.send_setpoint(0.0)
        self.spin_for(cooldown_s)
        self.set_parameters(values)
        # Every candidate starts from a zero integral, not from a bumpless preset that would
        # carry the previous candidate's state (and the cool-down's residual force) into it.
        self.call(self.reset_client, Trigger.Request())
        self.samples = []
        self.max_command_v2 = 0.0
        # The first level brings the muscle to a common start; the others are scored.
        self.send_setpoint(steps_n[0])
        self.spin_for(hold_s)
        self.recording = True
        try:
            for level in steps_n[1:]:
                self.next_sample()
                self.send_setpoint(level)
                # The same number of samples per level, so every score averages alike.
                count = len(self.samples) + max(1, int(round(hold_s / self.period_s)))
                if not self.spin_until(lambda: len(self.samples) >= count or self._unsafe(),
                                       hold_s + 5.0 * self.stale_s):
                    raise Aborted(f'stale: fewer samples than expected in {hold_s:g} s')
                self.check_safety()
        finally:
            self.recording = False
        setpoints = [r for r, _ in self.samples]
        forces = [y for _, y in self.samples]
        return (eq11_score(setpoints, forces, skip_first), len(self.samples),
                self.max_command_v2)


def start_set(args, cfg):
    """Return the start set: ``--start`` (or ``<output-dir>/<finger>.yaml``) over the config."""
    path = Path(args.start) if args.start else Path(args.output_dir) / f'{args.finger}.yaml'
    if not path.is_file():
        return cfg, f'{args.config} (configured set)'
    node = names.controller_node(args.namespace, args.finger)
    start = ParamFile(path)
    # A name the controller would not declare is a warning, as the node would log it.
    check_section(start, node, CONTROLLER_PARAMS)
    raw = dict(ParamFile(args.config).node_params(node))
    raw.update(start.node_params(node))
    raw.setdefault('finger', args.finger)
    return FingerConfig(args.finger, controller_values(raw, node)), str(path)


def live_fragment(finger, start_source, params, anti_windup, tt, start_score, best_score,
                  candidates, finals, command, comparison=None, note=''):
    """Return the ``config/tuned/<finger>.yaml`` text of a live-tuned set, with its live scores."""
    lines = [f'# Live-tuned TSK set of the {finger} finger (CMA-ES on the running hand, '
             'Eq. 11 on the measured force).',
             f'# start: {start_source}; {candidates} candidates scored',
             f'# live Eq. 11 (N^2): start set {start_score:.6g}, this set {best_score:.6g}']
    for name, scores in finals.items():
        if scores:
            lines.append(f'# re-measured, {name}: mean {sum(scores) / len(scores):.6g} over '
                         f'{len(scores)} episodes ({", ".join(f"{s:.4g}" for s in scores)})')
    if comparison is not None:
        lines.append(f'# {comparison.summary()}')
    if note:
        lines.append(f'# {note}')
    lines.append(f'# reproduce: {command}')
    return '\n'.join(lines + fragment_lines(finger, params, anti_windup, tt)) + '\n'


def run(args, argv):
    """Run ``tune --live``; return the exit code."""
    ns = names.check_namespace(args.namespace, relative_ok=False)
    try:
        cfg = load_finger_config(args.config, args.finger, ns)
        start_cfg, source = start_set(args, cfg)
        log = LiveLog.open(args.log or f'tune_live_{args.finger}.jsonl')
    except (ConfigError, LogError) as exc:
        print(f'tune: {exc}', file=sys.stderr)
        return 1
    steps = [float(s) for s in args.steps.split(',')]
    if len(steps) < 2:
        print('tune: --steps needs a starting level and at least one scored step',
              file=sys.stderr)
        return 2
    if args.episodes < 1:
        print('tune: --episodes must be at least 1', file=sys.stderr)
        return 2
    if any(s > cfg.max_force_n for s in steps):
        print(f'tune: a step is above max_force_n = {cfg.max_force_n:g} N', file=sys.stderr)
        return 2
    say = (lambda line: None) if args.quiet else (
        lambda line: print(line, file=sys.stderr, flush=True))
    rclpy.init(args=['--ros-args'])
    node = LiveFinger(ns, args.finger, args.stale_s, cfg.period_s)
    try:
        return _tune(node, args, argv, cfg, start_cfg, source, log, steps, say)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def _tune(node, args, argv, cfg, start_cfg, source, log, steps, say):
    try:
        node.wait_ready(args.wait_s)
        live = node.get_parameters(['tsk.v_max_v'])['tsk.v_max_v']
    except ConnectionError as exc:
        print(f'tune: {exc}', file=sys.stderr)
        return 1
    v_max = min(cfg.tsk.v_max_v, float(live))
    node.u_limit_v2 = v_max ** 2
    start = with_v_max((start_cfg.tsk, start_cfg.values['anti_windup'],
                        start_cfg.values['tracking_time_s']), v_max)
    settings = {'steps_n': steps, 'hold_s': args.hold_s, 'cooldown_s': args.cooldown_s,
                'popsize': args.popsize, 'sigma0': args.sigma0, 'seed': args.seed,
                'episodes': args.episodes, 'skip_first': args.skip_first, 'source': source}
    try:
        if log.start is None:
            log.append(start_record(args.finger, node.ns, start, settings))
        else:
            check_resumable(log.start, args.finger, v_max)
            start = with_v_max(start_from_record(log.start), min(v_max,
                                                                 log.start['v_max_v']))
            settings = {k: log.start.get(k, v) for k, v in settings.items()}
    except LogError as exc:
        print(f'tune: {log.path}: {exc}', file=sys.stderr)
        return 1
    steps, hold_s, cooldown_s = settings['steps_n'], settings['hold_s'], settings['cooldown_s']
    # A log from before these settings existed scored one whole episode per candidate.
    episodes = int(log.start.get('episodes', 1))
    skip_first = bool(log.start.get('skip_first', False))

    def measure(values):
        began = time.monotonic()
        score, count, u_max = node.episode(values, steps, hold_s, cooldown_s, skip_first)
        return score, count, u_max, time.monotonic() - began
    search = LiveSearch(start, settings['sigma0'], settings['popsize'], settings['seed'])
    done = log.candidates()
    search.replay([r for r in done if r['generation'] >= 0])
    start_rec = next((r for r in done if r['generation'] < 0), None)
    say(f'tune --live {args.finger}: V_max {v_max:g} V, start {source}, '
        f'{len(done)} candidates in the log')
    t0 = time.monotonic()

    def evaluate(params, tt):
        values = parameter_values(params, start[1], tt)
        if values['tsk.v_max_v'] > v_max + 1e-12:
            raise Aborted(f'candidate V_max {values["tsk.v_max_v"]:g} V above {v_max:g} V')
        # The candidate's score is the mean of its episodes' scores.
        runs = [measure(values) for _ in range(episodes)]
        scores = [r[0] for r in runs]
        return (values, sum(scores) / len(scores), scores, sum(r[1] for r in runs),
                max(r[2] for r in runs), sum(r[3] for r in runs))

    try:
        if start_rec is None:
            values, score, scores, count, u_max, dur = evaluate(start[0], start[2])
            start_rec = {'type': 'candidate', 'generation': -1, 'index': 0,
                         'x': None, 'params': values, 'score': score, 'scores': scores,
                         'samples': count, 'max_command_v2': u_max, 'duration_s': dur,
                         'set': 'start'}
            log.append(start_rec)
            say(f'start set: Eq. 11 {score:.4g} N^2 over {count} samples')
        while time.monotonic() - t0 < args.budget_s:
            x = search.ask()
            params, tt = search.decode(x)
            gen, index = search.generation, search.index
            values, score, scores, count, u_max, dur = evaluate(params, tt)
            log.append({'type': 'candidate', 'generation': gen, 'index': index,
                        'x': [float(v) for v in x], 'params': values, 'score': score,
                        'scores': scores, 'samples': count, 'max_command_v2': u_max,
                        'duration_s': dur})
            search.tell(x, score)
            say(f'[{time.monotonic() - t0:6.1f} s] gen {gen} #{index}: Eq. 11 {score:.4g} '
                f'(best {search.best[0]:.4g}, start {start_rec["score"]:.4g})')
        best_score, best_values = start_rec['score'], start_rec['params']
        if search.best is not None and search.best[0] < best_score:
            params, tt = search.decode(search.best[1])
            best_score, best_values = search.best[0], parameter_values(params, start[1], tt)
        finals = {'start set': [], 'this set': []}
        kept_start = False
        for _ in range(args.repeat_best):
            for name, values in (('start set', start_rec['params']), ('this set', best_values)):
                score, count, u_max, dur = measure(values)
                log.append({'type': 'final', 'set': name, 'params': values, 'score': score,
                            'samples': count, 'max_command_v2': u_max, 'duration_s': dur})
                finals[name].append(score)
        comparison = None
        if len(finals['this set']) >= 2:
            comparison = compare_scores(finals['start set'], finals['this set'],
                                        args.margin_se)
            log.append({'type': 'comparison', **dataclasses.asdict(comparison),
                        'significant': comparison.significant})
        if finals['this set'] and not (comparison.significant if comparison else (
                sum(finals['this set']) / len(finals['this set'])
                < sum(finals['start set']) / len(finals['start set']))):
            # Re-measured, the best candidate's lead did not hold up: keep the start set.
            kept_start = best_values is not start_rec['params']
            best_score, best_values = start_rec['score'], start_rec['params']
        node.send_setpoint(0.0)
        node.set_parameters(best_values)
        node.spin_for(0.2, check=False)
    except Aborted as exc:
        reason = str(exc)
        log.append({'type': 'abort', 'reason': reason})
        node.make_safe(disable=not node.estop)
        node.spin_for(0.5, check=False)
        print(f'tune: aborted: {reason}; setpoint 0'
              + ('' if node.estop else ', finger disabled')
              + f'; resume with --log {log.path}', file=sys.stderr)
        return EXIT_ABORTED
    params, anti_windup, tt = params_from_values(best_values)
    out = Path(args.output_dir) / f'{args.finger}.yaml'
    out.parent.mkdir(parents=True, exist_ok=True)
    command = 'tune ' + ' '.join(argv)
    text = live_fragment(args.finger, source, params, anti_windup, tt, start_rec['score'],
                         best_score, len(log.candidates()), finals, command, comparison,
                         'the best candidate ("this set" above) did not beat the start set '
                         'when re-measured: the start set is kept' if kept_start else '')
    try:
        # Read back before it is written: it never names a parameter no node declares.
        write_finger_fragment(out, text, args.finger, node.ns)
    except ConfigError as exc:
        print(f'tune: not written: {exc}', file=sys.stderr)
        return 1
    print(f'{args.finger}: live Eq. 11 start {start_rec["score"] * 1e6:.3f}e-6 N^2, best '
          f'{best_score * 1e6:.3f}e-6 N^2 after {len(log.candidates())} candidates; '
          f'wrote {out}')
    for name, scores in finals.items():
        if scores:
            print(f'  re-measured {name}: mean {sum(scores) / len(scores) * 1e6:.3f}e-6 N^2 '
                  f'over {len(scores)} episodes')
    if comparison is not None:
        print(f'  {comparison.summary()}')
    if kept_start:
        print('  the best candidate did not beat the start set when re-measured: the start '
              'set is kept')
    return 0
