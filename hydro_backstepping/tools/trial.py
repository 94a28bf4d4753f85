"""Run one closed-loop trial: plant and controller over DDS, a bag of every trial topic, a report.

    scripts/trial                                  # default configuration, 10 s
    scripts/trial --duration 30 --law backstepping_paper --output trials/paper
    ros2 run hydro_backstepping trial --params-file my.yaml --no-report

Starts the recorder, then the plant node, brings it up (configure, then activate, through its
lifecycle services: its first configure compiles the simulation, which can take a minute),
waits until the plant publishes and the recorder has matched its topics, then the controller
node the same way (in lockstep the controller first), and runs for ``--duration`` seconds of
control counted from when the recorder has matched the controller's topics too.  The nodes
start with ``autostart`` false; a transition a node refuses (configure: its parameters) ends
the trial with the node's reason.  A line per second shows the elapsed time,
the controller's current |e|, its loop rate and state, and the commands the plant received.
Then it stops the controller (which sends a last 0 N) and the plant together, then the
recorder, each by SIGINT to its process group, SIGTERM and SIGKILL after timeouts, also when
the trial itself is interrupted with Ctrl-C, and writes the report.
``--executor`` chooses the rclpy executor both nodes spin in.

Every process runs in the output folder's ROS domain: ROS_AUTOMATIC_DISCOVERY_RANGE is
LOCALHOST unless set, and ROS_DOMAIN_ID, unless set, is one of 20-100 that no other trial or
test session on this machine holds (ROS's ``domain_coordinator`` reserves it).  The output
folder (default ``trials/<timestamp>/``) holds ``params.yaml`` (the parameter file the nodes
ran with, the overrides applied), ``bag/`` (rosbag2, MCAP), ``logs/`` (each process's output
and the ROS logs), ``report.json`` and the PNG plots (not with ``--no-plots``).
"""

import argparse
from concurrent.futures import ThreadPoolExecutor
from contextlib import ExitStack
import itertools
import math
import os
from pathlib import Path
import shutil
import signal
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
import domain_coordinator
import domain_coordinator.impl
from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from std_msgs.msg import Float64MultiArray
import yaml

from hydro_backstepping.core.laws import LAWS
from hydro_backstepping.nodes.diagnostics import decode_values, status_node
from hydro_backstepping.nodes.executors import DEFAULT_EXECUTOR, EXECUTORS, ros_context
from hydro_backstepping.nodes.qos import NEWEST_QOS
from hydro_backstepping.nodes.ros_parameters import LOCKSTEP, TIME_MODES
from hydro_backstepping.nodes.status import decode
from hydro_backstepping.nodes.time_modes.plant_lockstep import END_MESSAGE
from hydro_backstepping.nodes.topics import (
    CONTROLLER_NODE,
    CONTROLLER_STATUS,
    DIAGNOSTICS,
    PLANT_NODE,
    TRIAL_TOPICS,
)
from hydro_backstepping.tools.installed_files import config_file
from hydro_backstepping.tools.lifecycle import LifecycleClient, LifecycleError
from hydro_backstepping.tools.report import samples_lost, summary_lines, write_report
from hydro_backstepping.tools.supervisor import ChildProcess

DEFAULT_DURATION = 10.0  # [s] of control
DOMAIN_IDS = range(20, 101)
# Fast DDS 2.14 (Jazzy's) loads the XML profile this names, e.g. config/fastdds_loopback.xml.
FAST_DDS_PROFILE_VARIABLE = 'FASTRTPS_DEFAULT_PROFILES_FILE'
PLANT_START_TIMEOUT = 180.0  # [s] the first configure compiles the numba simulation
CONTROLLER_START_TIMEOUT = 60.0  # [s] for its transitions; until the first controller/status
BRING_UP = ('configure', 'activate')  # the lifecycle transitions the trial drives
RECORDER_START_TIMEOUT = 30.0  # [s]
RECORDER_MATCH_TIMEOUT = 30.0  # [s] until the recorder matched a node's publishers
NODE_STOP_TIMEOUTS = (10.0, 3.0)  # [s] after SIGINT (a lockstep node waits up to 3 s for a
# lagging recorder's acknowledgements), after SIGTERM; then SIGKILL
RECORDER_NICENESS = 10  # wall mode: the recorder yields to the plant and the controller
RECORDER_STOP_TIMEOUTS = (20.0, 5.0)  # [s] the recorder drains and closes the bag
PROGRESS_PERIOD = 1.0  # [s]
END_POLL = 0.05  # [s] how often a lockstep trial reads the plant's log for its end
LOCKSTEP_STALL_LIMIT = 120.0  # [s] of wall time without a control step: the trial stops (a
# recorder stopped that long holds the plant, which waits for it instead of losing samples)
MAX_DOMAIN_ID = 232  # the highest whose DDS ports fit in 16 bits
EXIT_INTERRUPTED = 130
EXIT_INPUT = 2  # bad input to the trial itself
EXIT_LOST = 3  # the trial ran to its end, but its bag lacks samples


def reserve_domain_id(domain_ids=DOMAIN_IDS):
    """Reserve a free ROS domain id in ``domain_ids`` for as long as this process lives.

    The id comes from ROS's ``domain_coordinator``, as ROS's own test tools take theirs: it
    holds the TCP port 32768 + id, which only one process can bind, and the kernel frees it
    when the process ends however it ends.  Trials and test sessions all take their ids here,
    so none of them hears another.

    Returns
    -------
    (int, contextlib.ExitStack)
        The domain id and its reservation; closing the reservation releases the id.

    Raises
    ------
    RuntimeError
        When every id in ``domain_ids`` is reserved.
    """
    reservation = ExitStack()
    try:
        # The coordinator tries 100 ids from the selector: each candidate at least once.
        domain_id = reservation.enter_context(
            domain_coordinator.domain_id(itertools.cycle(domain_ids).__next__))
    except RuntimeError:
        raise RuntimeError(
            f'every ROS domain id in {domain_ids.start}..{domain_ids.stop - 1} is reserved by '
            f'another trial or test session (domain_coordinator ports '
            f'{domain_coordinator.impl.PORT_BASE + domain_ids.start}..'
            f'{domain_coordinator.impl.PORT_BASE + domain_ids.stop - 1}); wait for one to end, '
            f'or set ROS_DOMAIN_ID') from None
    return domain_id, reservation


class InputError(ValueError):
    """Bad input to the trial itself: one line on stderr, exit code 2, nothing left behind."""


def load_parameters(params_file):
    """Return the parameter file's document (a dict); InputError when it is not one."""
    try:
        document = yaml.safe_load(Path(params_file).read_text())
    except yaml.YAMLError as error:
        mark = getattr(error, 'problem_mark', None)
        where = f' at line {mark.line + 1}, column {mark.column + 1}' if mark else ''
        raise InputError(f'--params-file {params_file} is not valid YAML'
                         f'{where}: {getattr(error, "problem", None) or error}') from None
    except (OSError, UnicodeDecodeError) as error:
        raise InputError(f'--params-file {params_file} cannot be read: {error}') from None
    if document is None:
        return {}
    if not isinstance(document, dict):
        raise InputError(f'--params-file {params_file} holds a {type(document).__name__}, not '
                         f'sections of ros__parameters (see config/default.yaml)')
    return document


def file_time_modes(document):
    """Return ``{section: time_mode}`` of the sections of ``document`` that set one."""
    return {name: section['ros__parameters']['time_mode'] for name, section in document.items()
            if isinstance(section, dict) and isinstance(section.get('ros__parameters'), dict)
            and 'time_mode' in section['ros__parameters']}


def trial_time_mode(document, params_file, given=None):
    """Return the time mode of the trial: ``given`` (``--time-mode``), else the file's.

    The file's is the ``time_mode`` of its shared section (``/**``), else lockstep.
    InputError when the file sets a value that is not a time mode, or a node's section sets
    another than the trial's (the trial sets the mode in ``/**``, which a node's own section
    would override for that node alone).
    """
    modes = file_time_modes(document)
    for name, value in modes.items():
        if value not in TIME_MODES:
            raise InputError(f'--params-file {params_file}: time_mode {value!r} (section '
                             f'{name}) is not a time mode: use one of {", ".join(TIME_MODES)}')
    mode = given or modes.get('/**', LOCKSTEP)
    origin = ('--time-mode' if given else 'its /** section' if '/**' in modes
              else 'the default')
    for name, value in modes.items():
        if name != '/**' and value != mode:
            raise InputError(f'--params-file {params_file} sets time_mode: {value} in the {name} '
                             f"section, which contradicts the trial's {mode} (from {origin}): "
                             f'set time_mode once, in /**')
    return mode


def trial_parameters(params_file, law=None, time_mode=None, realtime_priority=None,
                     lockstep_duration=None):
    """Return the parameter file text the nodes run with: ``params_file``, overrides applied.

    ``law`` goes into the controller's section (its estimator options then default to the
    law's own), ``time_mode`` into the shared section (``/**``), ``realtime_priority`` into both
    nodes' (``realtime.priority``), ``lockstep_duration`` into the plant's (where the trial
    ends in lockstep).  InputError when the file is not a parameter file.
    """
    document = load_parameters(params_file)
    if law is None and time_mode is None and realtime_priority is None \
            and lockstep_duration is None:
        return Path(params_file).read_text()

    def section(name):
        return document.setdefault(name, {}).setdefault('ros__parameters', {})

    if law is not None:
        controller = section(CONTROLLER_NODE)
        controller['law'] = law
    if time_mode is not None:
        section('/**')['time_mode'] = time_mode
    if realtime_priority is not None:
        for node in (PLANT_NODE, CONTROLLER_NODE):
            section(node).setdefault('realtime', {})['priority'] = realtime_priority
    if lockstep_duration is not None:
        section(PLANT_NODE)['lockstep_duration'] = lockstep_duration
    return yaml.safe_dump(document, sort_keys=False)


# Both nodes start unconfigured and the trial drives their transitions; given after the trial's
# parameter file, this holds even where that file's node sections set autostart.
DRIVEN = yaml.safe_dump({node: {'ros__parameters': {'autostart': False}}
                         for node in (PLANT_NODE, CONTROLLER_NODE)})
DRIVEN_FILE = 'driven.yaml'


def create_output(output, params_text):
    """Create the output folder: ``logs/``, ``params.yaml`` and ``driven.yaml`` (``DRIVEN``).

    InputError when it cannot.
    What it created is removed again when a later step fails.
    """
    created = output
    while not created.parent.exists() and created.parent != created:
        created = created.parent
    try:
        output.mkdir(parents=True)
    except FileExistsError:
        raise InputError(f'--output {output} exists already; choose a new folder') from None
    except OSError as error:
        raise InputError(f'--output {output} cannot be created: {error.strerror}; choose a '
                         f'folder you can write') from None
    try:
        (output / 'logs').mkdir()
        (output / 'params.yaml').write_text(params_text)
        (output / DRIVEN_FILE).write_text(DRIVEN)
    except OSError as error:
        shutil.rmtree(created, ignore_errors=True)
        raise InputError(f'--output {output} cannot be written: {error.strerror}; choose a '
                         f'folder you can write') from None


def exit_code(returncode):
    """Return a process's exit code as a shell gives it: 128 + N for death by signal N."""
    return 128 - returncode if returncode < 0 else returncode


class ChildExitError(RuntimeError):
    """A process of the trial ended before the trial did."""

    def __init__(self, child, during):
        self.child = child
        code = child.process.returncode
        how = (f'was killed by {signal.Signals(-code).name}' if code < 0
               else f'exited with code {code}')
        super().__init__(f'{child.name} {how} {during}: {child.last_error()} '
                         f'(log {child.log_path})')
        self.exit_code = exit_code(code) or 1


class TransitionError(RuntimeError):
    """A node of the trial refused a lifecycle transition (configure: its parameters)."""

    def __init__(self, child, transition, during):
        super().__init__(f'{child.name} failed to {transition} {during}: {child.last_error()} '
                         f'(log {child.log_path})')
        self.exit_code = EXIT_INPUT if transition == 'configure' else 1


class StopRequestedError(Exception):
    """The trial was asked to stop (SIGINT, SIGTERM) while it waited."""


class Child(ChildProcess):
    """A ``python -m module`` process in its own process group, output in a log file.

    It gets SIGTERM if the trial dies without stopping it (Linux parent-death signal).
    """

    def __init__(self, name, module, args, log_dir):
        self.name = name
        self.log_path = log_dir / f'{name}.log'
        super().__init__(module, args, self.log_path,
                         env=dict(os.environ, PYTHONUNBUFFERED='1'))
        self.start()
        print(f'started {name} (pid {self.process.pid}), log {self.log_path}', flush=True)

    def log_has(self, text):
        """Whether ``text`` appears in the process's output so far."""
        return text in self.log_path.read_text(errors='replace')

    def last_error(self):
        """Return the process's last line that names an error, else its last line."""
        lines = [line.strip() for line in
                 self.log_path.read_text(errors='replace').splitlines() if line.strip()]
        errors = [line for line in lines if 'error' in line.lower()]
        return (errors or lines or ['(no output)'])[-1]

    def log_tail(self, lines=15):
        """Return the last lines of the process's output."""
        return '\n'.join(self.log_path.read_text(errors='replace').splitlines()[-lines:])

    def stop(self, timeouts=NODE_STOP_TIMEOUTS):
        """SIGINT the process group, then SIGTERM, then SIGKILL; return how it ended."""
        killed = super().stop(
            zip((signal.SIGINT, signal.SIGTERM), timeouts, strict=True),
            lambda sig, timeout: print(f'{self.name} did not stop within {timeout:g} s of '
                                       f'{sig.name}', flush=True))
        return 'killed' if killed else f'exit {self.process.returncode}'

    def cpu_time(self):
        """CPU time [s] the process has used so far (user + system), from /proc."""
        try:
            fields = Path(f'/proc/{self.process.pid}/stat').read_text().rsplit(')', 1)[1].split()
        except FileNotFoundError:
            return float('nan')
        return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def recorder_matched(recorder, node_names):
    """Whether the recorder matched every trial topic of the nodes ``node_names`` started.

    A topic counts as matched once the recorder's log reports as many publishers as those
    nodes have of it: ``diagnostics`` has one in each node.
    """
    for topic in TRIAL_TOPICS:
        publishers = sum(name in node_names for name in topic.publishers)
        if publishers and not recorder.log_has(f'matched {topic.path()}: {publishers} publisher'):
            return False
    return True


class TrialMonitor(Node):
    """Watches the trial: the newest controller status and diagnostics of each node.

    The status comes every control period and the monitor wants only the newest, so it reads
    the status through a reader that keeps one, in a node of its own whose executor is spun
    only when the status is asked for: taking each status at 1 kHz cost the trial process a
    share of a core the loops need (docs/trials.md).
    """

    def __init__(self):
        super().__init__('trial_monitor')
        self._status_bytes = None
        self._status = None  # the newest status decoded, once it was asked for
        self.diagnostics = {}
        self.create_subscription(DiagnosticArray, DIAGNOSTICS.name, self._on_diagnostics, 10)
        self._status_reader = Node('trial_monitor_status')
        self._status_reader.create_subscription(
            Float64MultiArray, CONTROLLER_STATUS.name, self._on_status, NEWEST_QOS, raw=True)
        self._status_executor = SingleThreadedExecutor()
        self._status_executor.add_node(self._status_reader)

    def _on_status(self, data):
        self._status_bytes, self._status = data, None

    def destroy_node(self):
        """Destroy the status reader and its executor, then this node."""
        self._status_executor.shutdown(timeout_sec=1.0)
        self._status_reader.destroy_node()
        return super().destroy_node()

    def _on_diagnostics(self, msg):
        for status in msg.status:
            self.diagnostics[status_node(status.name)] = (
                status.message, decode_values(status))

    def latest_status(self, wait=0.0):
        """Return the newest controller status as {field: value}, or None before the first.

        ``wait`` [s]: how long to wait for a status when none came since the last call.
        """
        self._status_executor.spin_once(timeout_sec=wait)
        if self._status is None and self._status_bytes is not None:
            self._status = decode(deserialize_message(self._status_bytes, Float64MultiArray))
        return self._status

    def overload(self):
        """Return the controller's message that this machine does not hold its rate, or ''."""
        return self.diagnostics.get(CONTROLLER_NODE, ('', {}))[1].get('overload', '')

    def simulated_time(self):
        """Return the reference time [s] of the newest controller status (0 before any)."""
        status = self.latest_status()
        return 0.0 if status is None else status['time']

    def progress(self, elapsed, lockstep=False):
        """One line: time, |e|, controller rate and state, plant counters (or speed)."""
        status = self.latest_status()
        error = f'|e| {1e6 * abs(status["tracking_error"]):8.1f} µm' if status else '|e| n/a'
        message, controller = self.diagnostics.get(CONTROLLER_NODE, ('no diagnostics', {}))
        _, plant = self.diagnostics.get(PLANT_NODE, ('', {}))
        if lockstep:
            factor = plant.get('real_time_factor')
            return (f'{self.simulated_time():6.1f} s simulated in {elapsed:5.1f} s  {error}  '
                    f'controller: {message}  plant: '
                    f'{"?" if factor is None else f"{float(factor):.2f}"} x real time, '
                    f'{plant.get("lockstep_timeouts", "?")} lockstep timeouts')
        rate = controller.get('achieved_rate [Hz]')
        return (f'{elapsed:6.1f} s  {error}  controller: '
                f'{"?" if rate is None else f"{float(rate):.0f}"} Hz, {message}  plant: '
                f'{plant.get("commands_received", "?")} commands, '
                f'{plant.get("watchdog_trips", "?")} watchdog trips')


class Trial:
    """The processes of one trial and the monitor that watches them."""

    def __init__(self, output, params_path, stop, executor=DEFAULT_EXECUTOR,
                 time_mode=LOCKSTEP):
        self.output = output
        self.time_mode = time_mode
        self.params_path = params_path
        self.node_executor = executor
        self.bag = output / 'bag'
        self.log_dir = output / 'logs'
        self.stop_requested = stop
        self.children = []
        self.nodes = set()  # the ROS nodes started
        self.monitor = TrialMonitor()
        self.executor = EventsExecutor()
        self.executor.add_node(self.monitor)

    def start(self, name, module, *args):
        """Start a child process; returns it."""
        child = Child(name, module, args, self.log_dir)
        self.children.append(child)
        return child

    def check_children(self, during):
        """Raise ChildExitError when a process of the trial has ended."""
        for child in self.children:
            if not child.running():
                raise ChildExitError(child, during)

    def wait_for(self, what, condition, timeout, child):
        """Spin until ``condition()``; False when interrupted.

        RuntimeError on timeout (with ``child``'s log), ChildExitError when any process ended.
        """
        deadline = time.monotonic() + timeout
        while not condition():
            if self.stop_requested.is_set():
                return False
            self.check_children(f'while the trial waited for {what}')
            if time.monotonic() > deadline:
                raise RuntimeError(f'timed out after {timeout:g} s waiting for {what}; '
                                   f'{child.name} log ends with:\n{child.log_tail()}')
            self.executor.spin_once(timeout_sec=0.05)
        return True

    def bring_up(self, child, node_name, timeout):
        """Configure and activate ``node_name`` (of ``child``) through its lifecycle services.

        Raises TransitionError when the node refuses a transition, ChildExitError when a
        process ends, StopRequestedError when the trial is asked to stop, RuntimeError on timeout.
        """
        during = f'while the trial waited for {node_name} to {" and ".join(BRING_UP)}'

        def check():
            if self.stop_requested.is_set():
                raise StopRequestedError
            self.check_children(during)

        client = LifecycleClient(f'/{node_name}', check=check)
        try:
            for transition in BRING_UP:
                if not client.change(transition, timeout):
                    raise TransitionError(child, transition, during)
        except LifecycleError as error:
            raise RuntimeError(f'{error}; {child.name} log ends with:\n{child.log_tail()}') \
                from None
        finally:
            client.close()

    def run(self, duration):
        """Start everything and run ``duration`` s of control; False when interrupted."""
        try:
            return self._run(duration)
        except StopRequestedError:
            return False

    def _run(self, duration):
        """Start everything and run ``duration`` s of control; False when interrupted.

        In lockstep the controller starts before the plant (the plant is the clock: nothing
        happens until it starts) and the duration is simulated time; in wall mode the plant
        starts first and the duration is wall time from when the recorder matched the
        controller.
        """
        lockstep = self.time_mode == LOCKSTEP
        plant = self._bring_up(lockstep)
        if plant is None:
            return False
        started = time.monotonic()
        cpu_at_start = [child.cpu_time() for child in self.children]
        if not self._control(duration, lockstep, plant, started):
            return False
        elapsed = time.monotonic() - started
        print('CPU during the run: ' + ', '.join(
            f'{child.name} {100 * (child.cpu_time() - before) / elapsed:.0f} %'
            for child, before in zip(self.children, cpu_at_start, strict=True))
            + f' (100 % = one core) over {elapsed:.1f} s', flush=True)
        return True

    def _bring_up(self, lockstep):
        """Start the recorder, the plant and the controller in the mode's order.

        Returns the plant's child process, or None when one did not come up in time.
        """
        recorder = self.start('recorder', 'hydro_backstepping.tools.recorder',
                              '--output', self.bag,
                              '--params-file', self.params_path,
                              *(('--simulated-time',) if lockstep else ()))
        if not self.wait_for('recorder start', lambda: recorder.log_has('recording'),
                             RECORDER_START_TIMEOUT, recorder):
            return None
        if not lockstep:
            # On the wall clock the nodes' loops come first: the recorder only has to keep up
            # on average (raising a niceness needs no privilege).
            os.setpriority(os.PRIO_PROCESS, recorder.process.pid, RECORDER_NICENESS)
        if lockstep and not self._start_controller(recorder):
            return None
        plant = self.start('plant', 'hydro_backstepping.nodes.plant_node', *self._node_args())
        self.nodes.add(PLANT_NODE)
        print('bringing the plant up (its first configure compiles the simulation)', flush=True)
        self.bring_up(plant, PLANT_NODE, PLANT_START_TIMEOUT)
        if not self.wait_for('plant diagnostics', lambda: PLANT_NODE in self.monitor.diagnostics,
                             PLANT_START_TIMEOUT, plant):
            return None
        if not self.wait_for("the recorder to match the plant's topics",
                             lambda: recorder_matched(recorder, self.nodes),
                             RECORDER_MATCH_TIMEOUT, recorder):
            return None
        if not lockstep and not self._start_controller(recorder):
            return None
        controller = next(child for child in self.children if child.name == 'controller')
        if not self.wait_for('controller/status message',
                             lambda: self.monitor.latest_status() is not None,
                             CONTROLLER_START_TIMEOUT, controller):
            return None
        return plant

    def _control(self, duration, lockstep, plant, started):
        """Watch ``duration`` s of control from ``started``; False when interrupted."""
        next_report = started + PROGRESS_PERIOD
        overload_said = False
        end_check = started

        def done():
            nonlocal end_check
            now = time.monotonic()
            if not lockstep:
                return now - started >= duration
            if now < end_check:
                return False
            end_check = now + END_POLL
            return plant.log_has(END_MESSAGE)  # it stops at the duration (lockstep_duration)
        stepped_at, stepped_to = started, None
        while not done():
            if self.stop_requested.is_set():
                return False
            self.check_children('during the trial')
            if lockstep:
                now, simulated = time.monotonic(), self.monitor.simulated_time()
                if simulated != stepped_to:
                    stepped_at, stepped_to = now, simulated
                elif now - stepped_at > LOCKSTEP_STALL_LIMIT:
                    raise RuntimeError(
                        f'lockstep stalled: no control step for {LOCKSTEP_STALL_LIMIT:g} s at '
                        f't = {simulated:.3f} s; the plant says: {plant.log_tail(1)}')
            # Woken by diagnostics, not by each status: the plant ends a lockstep trial at its
            # tick, and this process must not take a share of the loop's cores.
            self.executor.spin_once(timeout_sec=0.05)
            if time.monotonic() >= next_report:
                print(self.monitor.progress(time.monotonic() - started, lockstep), flush=True)
                next_report += PROGRESS_PERIOD
                overload = self.monitor.overload()
                if overload and not overload_said:
                    print(f'controller: {overload}', flush=True)
                overload_said = overload_said or bool(overload)
        return True

    def _node_args(self):
        return ('--executor', self.node_executor, '--ros-args', '--params-file',
                self.params_path, '--params-file', self.params_path.with_name(DRIVEN_FILE))

    def _start_controller(self, recorder):
        """Start and bring up the controller; wait until the recorder matched its topics."""
        controller = self.start('controller', 'hydro_backstepping.nodes.controller_node',
                                *self._node_args())
        self.nodes.add(CONTROLLER_NODE)
        self.bring_up(controller, CONTROLLER_NODE, CONTROLLER_START_TIMEOUT)
        # Each participant discovers a new one in its own time: the recorder may match the
        # controller after this monitor does, and what the controller publishes before that
        # is not in the bag.
        return self.wait_for("the recorder to match the controller's topics",
                             lambda: recorder_matched(recorder, self.nodes),
                             RECORDER_MATCH_TIMEOUT, recorder)

    def close(self):
        """Stop the nodes together, then the recorder, then the monitor.

        Each node ends with a bounded wait for its subscribers' acknowledgements (of the
        controller's last 0 N; in lockstep, of what a lagging recorder has not taken yet),
        which can last a Fast DDS heartbeat period: together, the two waits overlap.  The
        recorder, stopped last, has the nodes' last messages when it drains and closes the bag.
        """
        nodes = [child for child in self.children if child.name != 'recorder']
        with ThreadPoolExecutor(max_workers=max(1, len(nodes))) as pool:
            endings = list(pool.map(Child.stop, nodes))
        for child, ending in zip(nodes, endings, strict=True):
            print(f'stopped {child.name}: {ending}', flush=True)
        for child in self.children:
            if child.name == 'recorder':
                print(f'stopped recorder: {child.stop(RECORDER_STOP_TIMEOUTS)}', flush=True)
        self.executor.shutdown(timeout_sec=1.0)
        self.monitor.destroy_node()


class ArgumentParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (and exit code 2)."""

    def error(self, message):
        """Print ``message`` in one line with a pointer to --help; exit 2."""
        self.exit(EXIT_INPUT, f'{self.prog}: error: {message} (see --help)\n')


def parse_arguments(args=None):
    """Command line of the trial runner."""
    parser = ArgumentParser(prog='trial', description=__doc__.splitlines()[0])
    parser.add_argument('--duration', type=float, default=DEFAULT_DURATION,
                        help=f'seconds of control, simulated in lockstep (default '
                             f'{DEFAULT_DURATION:g})')
    parser.add_argument('--params-file', type=Path,
                        help='ROS 2 parameter file for both nodes (default: config/default.yaml '
                             'of the installed package, else of the source tree)')
    parser.add_argument('--output', type=Path,
                        help='output folder, must not exist (default: trials/<timestamp>)')
    parser.add_argument('--law', choices=LAWS, help='control law (overrides the parameter file)')
    parser.add_argument('--time-mode', choices=TIME_MODES,
                        help='lockstep: simulated time, the plant waits for every command (the '
                             'result does not depend on the machine); wall: steady-clock '
                             'timers, as hardware.  Overrides the time_mode of --params-file '
                             f'(default: that time_mode, else {LOCKSTEP})')
    parser.add_argument('--no-report', action='store_true', help='record only')
    parser.add_argument('--no-plots', action='store_true',
                        help='report.json without the plots (they take most of the report)')
    parser.add_argument('--realtime', type=int, metavar='PRIORITY',
                        help='run the plant and controller loops on SCHED_FIFO at this '
                             'priority (1-99) where the system permits; the nodes say if not')
    parser.add_argument('--executor', choices=EXECUTORS, default=DEFAULT_EXECUTOR,
                        help=f'rclpy executor of the plant and the controller (default '
                             f'{DEFAULT_EXECUTOR})')
    options = parser.parse_args(args)
    if not options.duration > 0.0 or not math.isfinite(options.duration):
        parser.error(f'--duration must be positive and finite, got {options.duration:g}')
    if options.realtime is not None and not 1 <= options.realtime <= 99:
        parser.error(f'--realtime takes a SCHED_FIFO priority from 1 to 99, got '
                     f'{options.realtime}')
    if options.params_file is not None and not options.params_file.is_file():
        parser.error(f'--params-file {options.params_file} is not a file')
    if options.output is None:
        options.output = Path('trials') / time.strftime('%Y%m%d-%H%M%S')
    if options.output.exists():
        parser.error(f'--output {options.output} exists already; choose a new folder')
    domain_id = os.environ.get('ROS_DOMAIN_ID', '')
    if domain_id and not (domain_id.isdigit() and int(domain_id) <= MAX_DOMAIN_ID):
        parser.error(f'ROS_DOMAIN_ID={domain_id} is not a domain id DDS can use: set an integer '
                     f'in 0-{MAX_DOMAIN_ID} (0-101 is safe on Linux), or unset it and the trial '
                     f'picks a free one')
    return options


def prepare(options):
    """Check the trial's input and create its output folder; return (folder, time mode).

    Raises InputError, having created nothing, when the input is bad.
    """
    params_file = options.params_file or config_file()
    document = load_parameters(params_file)
    time_mode = trial_time_mode(document, params_file, options.time_mode)
    in_file = file_time_modes(document).get('/**')
    output = options.output.resolve()
    create_output(output, trial_parameters(
        params_file, options.law, None if time_mode == in_file else time_mode,
        options.realtime, options.duration if time_mode == LOCKSTEP else None))
    return output, time_mode


def report_on(output, plots, duration, incomplete=None):
    """Write and print the report of the trial's bag; return its results (None: no report)."""
    try:
        results = write_report(output / 'bag', output, plots=plots, incomplete=incomplete,
                               duration=duration)
    except ValueError as error:
        # After a failure the reason is the trial's last line: here only what the bag lacks.
        reason = str(error) if incomplete is None else str(error).split(';')[0]
        print(f'no report: {reason}; the logs are in {output / "logs"}', file=sys.stderr,
              flush=True)
        return None
    print('\n'.join(summary_lines(results)))
    plots = ', '.join(Path(path).name for path in results['plots']) or 'none'
    print(f'report: {output / "report.json"}, plots: {plots}', flush=True)
    return results


def main(args=None):
    """Run a trial from the command line; return the exit code.

    0 after a complete trial; 2 for bad input; 3 when the bag lacks samples
    (``report.samples_lost``); 130 when interrupted; the exit code of a process that ended
    early (128 + N for signal N); 1 for any other failure.
    """
    options = parse_arguments(args)
    try:
        output, time_mode = prepare(options)
    except InputError as error:
        print(f'trial: {error}', file=sys.stderr, flush=True)
        return EXIT_INPUT
    params_path = output / 'params.yaml'
    try:
        domain_reservation = _ros_environment(output)
    except RuntimeError as error:
        print(error, file=sys.stderr)
        return 1
    print(f'trial in {output}: ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]}, discovery '
          f'{os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"]}, Fast DDS profile '
          f'{os.environ.get(FAST_DDS_PROFILE_VARIABLE) or "none"}, {options.duration:g} s '
          f'({time_mode})',
          flush=True)

    failure, failed_with = None, 1
    try:
        with ros_context() as stop:
            trial = None
            try:
                trial = Trial(output, params_path, stop, options.executor, time_mode)
                completed = trial.run(options.duration)
            except (ChildExitError, TransitionError) as error:
                failure, failed_with, completed = str(error), error.exit_code, None
                print(f'{failure}: stopping the trial', file=sys.stderr, flush=True)
            except RuntimeError as error:
                failure, completed = str(error), None
            finally:
                if trial is not None:
                    trial.close()
    finally:
        domain_reservation.close()
    return _ended(output, options, completed, failure, failed_with)


def _ros_environment(output):
    """Set the trial's ROS environment; return the domain reservation to close at its end.

    Discovery stays on this host and the logs go to ``output``; without a ``ROS_DOMAIN_ID``
    the trial reserves a free one.

    Raises
    ------
    RuntimeError
        When no domain id is free.
    """
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ.setdefault('ROS_LOG_DIR', str(output / 'logs'))
    if os.environ.get('ROS_DOMAIN_ID'):
        return ExitStack()
    domain_id, domain_reservation = reserve_domain_id()
    os.environ['ROS_DOMAIN_ID'] = str(domain_id)
    return domain_reservation


def _ended(output, options, completed, failure, failed_with):
    """Say how the trial ended, report on its bag; return the exit code (see :func:`main`).

    ``completed`` is True, False (interrupted) or None (failed with ``failure``, exit code
    ``failed_with``).
    """
    if completed is False:
        print('interrupted: every process stopped', flush=True)
    print(f'bag: {output / "bag"}', flush=True)
    code = 0 if completed else EXIT_INTERRUPTED if completed is False else failed_with
    if completed and options.no_report:
        return code
    incomplete = None if completed else failure or 'interrupted'
    if not (output / 'bag' / 'metadata.yaml').is_file() and not completed:
        print(f'no report: the bag has no metadata.yaml; the logs are in {output / "logs"}',
              file=sys.stderr, flush=True)
    else:
        results = report_on(output, not options.no_plots, options.duration, incomplete)
        lost = results and samples_lost(results)
        if results is None and completed:
            code = 1
        elif lost and completed:
            print(f'trial lost samples: {lost}', file=sys.stderr, flush=True)
            code = EXIT_LOST
    if failure is not None:
        print(f'trial failed: {failure}', file=sys.stderr, flush=True)
    return code


if __name__ == '__main__':
    sys.exit(main())
