"""
Shared test fixtures.

Every ROS process a test starts stays on this host (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST,
ROS_LOCALHOST_ONLY=1) and gets a ROS_DOMAIN_ID of its own test, so parallel runs and
consecutive tests never see each other's nodes.
"""

import importlib
import json
import os
from pathlib import Path
import random
import signal
import subprocess
import sys
import time

import pytest

from tcp_muscle_control.bench.procs import reserve_domain_id
from tcp_muscle_control.tools import phases

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / 'config' / 'hbs2_hand.yaml'
#: The paper's controllers: config/paper_table6.yaml as a second params file over CONFIG.
PAPER = [str(CONFIG), str(REPO / 'config' / 'paper_table6.yaml')]

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ['ROS_LOCALHOST_ONLY'] = '1'
_rng = random.Random(os.getpid() ^ time.time_ns())
# Valid ROS_DOMAIN_IDs on Linux are 0-101; 0 is the default everyone else uses.
_DOMAINS = range(1, 102)


def _reserve_domain_id():
    """Reserve a ROS_DOMAIN_ID no other test run or bench on this host holds: (id, lock)."""
    return reserve_domain_id(_DOMAINS, _rng)


# A domain for anything in this process that does not take a per-test one.
_SESSION_DOMAIN, _SESSION_LOCK = _reserve_domain_id()
os.environ['ROS_DOMAIN_ID'] = str(_SESSION_DOMAIN)


@pytest.fixture
def domain_id(monkeypatch):
    """A ROS_DOMAIN_ID for this test alone, set in this process's environment too."""
    value, lock = _reserve_domain_id()
    monkeypatch.setenv('ROS_DOMAIN_ID', str(value))
    yield value
    lock.close()


@pytest.fixture
def ros_env(domain_id):
    """Environment for child ROS processes: localhost-only DDS on this test's domain."""
    env = dict(os.environ)
    env.update({'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST', 'ROS_LOCALHOST_ONLY': '1',
                'ROS_DOMAIN_ID': str(domain_id), 'PYTHONUNBUFFERED': '1',
                'RCUTILS_LOGGING_BUFFERED_STREAM': '0'})
    return env


@pytest.fixture
def bus(domain_id, request):
    """A fresh sim bus of this test alone (removed afterwards); pass ``bus.name`` to nodes."""
    from tcp_muscle_control.sim.sim_bus import SimBus
    tag = request.module.__name__.rsplit('.', 1)[-1].removeprefix('test_')[:12]
    with SimBus.for_test(f'{tag}{domain_id}') as handle:
        yield handle


@pytest.fixture
def rclpy_context(domain_id):
    """A fresh, initialised rclpy Context on this test's domain; shut down afterwards."""
    import rclpy
    from rclpy.context import Context
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    yield context
    rclpy.try_shutdown(context=context)


@pytest.fixture
def ros(rclpy_context, request):
    """A test node (named after the test module) and a single-threaded executor spinning it."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    module = request.module.__name__.rsplit('.', 1)[-1]
    node = rclpy.create_node(f'{module.removeprefix("test_")}_test', context=rclpy_context)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    yield node, executor
    executor.shutdown()
    node.destroy_node()


class ProcessGroup:
    """Starts real executables as child processes and stops them at the end of a test."""

    def __init__(self, env, log_dir):
        self.env = env
        self.log_dir = Path(log_dir)
        self.procs = []

    def start(self, module, *ros_args, name=None, env=None, args=()):
        """
        Run ``python -m module *args --ros-args *ros_args`` and return the Popen.

        Output goes to a log file named after the process, shown when a test fails.
        """
        name = name or module.rsplit('.', 1)[-1]
        log = open(self.log_dir / f'{name}.log', 'w+b')
        cmd = [sys.executable, '-m', module, *map(str, args)]
        if ros_args:
            cmd += ['--ros-args', *ros_args]
        proc = subprocess.Popen(cmd, env=env or self.env, stdout=log, stderr=subprocess.STDOUT,
                                cwd=str(REPO))
        proc.log = log
        proc.name = name
        self.procs.append(proc)
        return proc

    def output(self, proc):
        proc.log.flush()
        proc.log.seek(0)
        return proc.log.read().decode(errors='replace')

    def stop(self, proc, sig=signal.SIGINT, timeout=10.0):
        """Send ``sig`` and wait; kill after ``timeout``. Returns the exit code."""
        from tcp_muscle_control.bench.procs import stop
        return stop(proc, sig, timeout)

    def stop_all(self, sig=signal.SIGINT, timeout=10.0):
        """Signal every running process at once, then wait for each (kill after ``timeout``)."""
        running = [proc for proc in reversed(self.procs) if proc.poll() is None]
        for proc in running:
            proc.send_signal(sig)
        deadline = time.monotonic() + timeout
        for proc in running:
            try:
                proc.wait(max(deadline - time.monotonic(), 0.1))
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5.0)
        for proc in self.procs:
            proc.log.close()


@pytest.fixture
def processes(ros_env, tmp_path, request):
    """A :class:`ProcessGroup` whose logs are printed when the test fails."""
    group = ProcessGroup(ros_env, tmp_path)
    yield group
    group.stop_all()
    failed = getattr(request.node, 'rep_call', None)
    if failed is not None and failed.failed:
        for proc in group.procs:
            text = (tmp_path / f'{proc.name}.log').read_text(errors='replace')
            print(f'----- {proc.name} (exit {proc.returncode}) -----\n{text[-4000:]}')


#: The test layers (setup.cfg registers them); every test carries exactly one.
LAYERS = ('unit', 'dds', 'system')


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    """
    Refuse the run when a collected test has no layer marker, or more than one.

    Runs before ``-m`` deselects anything, so a test without a layer cannot hide from a run
    of one layer. A module marks its tests with ``pytestmark = pytest.mark.unit``; a module
    that mixes layers marks each test.
    """
    wrong = []
    for item in items:
        layers = sorted({mark.name for mark in item.iter_markers() if mark.name in LAYERS})
        if len(layers) != 1:
            wrong.append(f'{item.nodeid}: {", ".join(layers) or "no layer"}')
    if wrong:
        raise pytest.UsageError(
            f'every test needs exactly one layer marker ({", ".join(LAYERS)}; see '
            'setup.cfg):\n  ' + '\n  '.join(wrong))
    _heaviest_files_first(items)


#: Rough cost of one test of each layer, for ordering the files only.
_LAYER_WEIGHT = {'unit': 1, 'dds': 10, 'system': 100}


def _heaviest_files_first(items):
    """
    Order the files by their tests' layers, heaviest first; keep each file's own order.

    ``make test`` hands whole files to two processes (``--dist loadfile``) in this order, so
    the long runs start first and the short unit files fill the end, instead of one long file
    starting last while the other process idles. A random order (``make test-random``) is
    drawn after this.
    """
    weight = {}
    for item in items:
        layer = next(mark.name for mark in item.iter_markers() if mark.name in LAYERS)
        weight[item.path] = weight.get(item.path, 0) + _LAYER_WEIGHT[layer]
    first_seen = {path: i for i, path in enumerate(dict.fromkeys(i.path for i in items))}
    items.sort(key=lambda item: (-weight[item.path], first_seen[item.path]))


_SUITE_START_S = time.monotonic()


@pytest.hookimpl(trylast=True)
def pytest_terminal_summary(terminalreporter, config):
    """``make test``: the install's phases and the suite's own time (TCP_PHASES, the Makefile)."""
    path = os.environ.get('TCP_PHASES')
    if not path or hasattr(config, 'workerinput'):
        return
    lines = phases.report(path, float(os.environ.get('TCP_PHASES_SINCE', '0')), 'suite',
                          time.monotonic() - _SUITE_START_S)
    terminalreporter.write_sep('-', lines[0])
    for line in lines[1:]:
        terminalreporter.write_line(line)


def pytest_sessionfinish(session, exitstatus):
    """
    At the end of the run (``make test``), remove the Fast DDS files of dead processes.

    Killed test processes leave their shared-memory segments in /dev/shm; a live process's
    (another run's) are never touched (``nodes/dds_shm.py``). Once, in the run's main process
    (xdist workers skip it); the exit status is the suite's.
    """
    if hasattr(session.config, 'workerinput'):
        return
    from tcp_muscle_control.nodes.dds_shm import remove_stale
    removed = remove_stale()
    if removed:
        print(f'\nremoved {len(removed)} Fast DDS shared-memory files of dead processes')


@pytest.hookimpl(hookwrapper=True, tryfirst=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    rep = outcome.get_result()
    setattr(item, 'rep_' + rep.when, rep)


def spin_until(executor, predicate, timeout_s=10.0, step_s=0.05):
    """Spin ``executor`` until ``predicate()`` is true or the timeout passes; return it."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        executor.spin_once(timeout_sec=step_s)
    return bool(predicate())


def wait_until(predicate, timeout_s=10.0, step_s=0.01):
    """Poll ``predicate()`` (nothing to spin: another thread or rmw updates it) until true."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(step_s)
    return bool(predicate())


def built_type_hash(package, name):
    """
    The RIHS01 type hash of ``package``'s ``name`` (``msg/X``, ``action/X``) as it was built.

    Read from the type description of the package that Python imports (the venv's on the pip
    path, the distribution's on a ROS install); returns its type name and hash string.
    """
    module = importlib.import_module(package)
    # <prefix>/lib/pythonX.Y/site-packages/<package>/__init__.py
    share = Path(module.__file__).resolve().parents[4] / 'share' / package
    own = json.loads((share / f'{name}.json').read_text())['type_hashes'][0]
    return own['type_name'], own['hash_string']


def call_service(node, spin, srv_type, name, request, timeout_s=15.0, resend_s=3.0):
    """
    Call service ``name`` from ``node`` and return the response; ``spin(predicate, s)`` spins.

    The request is sent again every ``resend_s`` until answered: ``wait_for_service`` sees the
    server's request reader, and a response sent before the server has matched this client's
    response reader is lost (a DDS discovery race, not a fault of the node). The tests' calls
    are idempotent: parameter sets, tare, e-stop.
    """
    client = node.create_client(srv_type, name)
    try:
        assert client.wait_for_service(timeout_sec=timeout_s), f'{name} not available'
        deadline = time.monotonic() + timeout_s
        while True:
            future = client.call_async(request)
            wait_s = min(resend_s, deadline - time.monotonic())
            if spin(future.done, max(wait_s, 0.0)):
                return future.result()
            client.remove_pending_request(future)
            assert time.monotonic() < deadline, f'{name} did not answer'
    finally:
        node.destroy_client(client)
