"""
Real ROS 2 in tests: per-test DDS domains on loopback, node subprocesses, an in-process node.

Every process that touches DDS gets ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and a domain id
leased exclusively through a lock file, so parallel pytest workers (and parallel pytest runs on the
same machine) never see each other's traffic, and nothing leaves the loopback interface.
"""

import fcntl
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time

from macn_nav.bringup import interrupted_with_this_thread

REPO_ROOT = Path(__file__).resolve().parents[1]
SHARED_DIR = REPO_ROOT.parent / 'shared'
LOCK_DIR = Path(tempfile.gettempdir()) / 'macn_nav_ros_domains'
# FastDDS derives ports from the domain id; 0..101 is the range ROS documents as safe everywhere.
DOMAIN_IDS = range(1, 102)


def policy_values(array) -> dict:
    """Return the key/value pairs of the policy's status in a ``DiagnosticArray`` ({}: none)."""
    from macn_nav.nodes.policy_loop import STATUS_NAME  # imports rclpy: not before the domain
    return {pair.key: pair.value for status in array.status if status.name == STATUS_NAME
            for pair in status.values}


def start_episode(ros_node, client, events, timeout=10.0) -> bool:
    """
    Call a ``start_episode`` Trigger; whether the episode's ``start`` event crossed the wire.

    ``events`` is the list a latched ``macn/episode`` subscription fills. The event is the
    evidence, not the response: rmw_fastrtps drops a response when the client's response reader
    has not matched the server within 100 ms (under load; the request was served all the same,
    ros2/rmw_fastrtps#704), a latched event is not lost. A response that came must say success.
    """
    starts = sum(event.event == 'start' for event in events)
    future = client.call_async(client.srv_type.Request())
    started = ros_node.spin_until(
        lambda: sum(event.event == 'start' for event in events) > starts, timeout=timeout)
    assert not future.done() or future.result().success
    return started


class DomainLease:
    """An exclusively held ROS_DOMAIN_ID; released when closed or when the process exits."""

    def __init__(self):
        LOCK_DIR.mkdir(exist_ok=True)
        start = os.getpid() % len(DOMAIN_IDS)
        for offset in range(len(DOMAIN_IDS)):
            domain_id = DOMAIN_IDS[(start + offset) % len(DOMAIN_IDS)]
            handle = open(LOCK_DIR / f'{domain_id}.lock', 'w')
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                handle.close()
                continue
            self.domain_id = domain_id
            self._handle = handle
            return
        raise RuntimeError('every ROS domain id is leased by another test process')

    def close(self):
        """Give the domain id back."""
        if self._handle is not None:
            self._handle.close()
            self._handle = None


def shared_memory_files(pid: int) -> set:
    """Return the Fast DDS shared-memory files (``/dev/shm/fastrtps*``) process ``pid`` maps."""
    maps = Path(f'/proc/{pid}/maps').read_text().splitlines()
    return {line.split()[-1] for line in maps if '/dev/shm/fastrtps' in line}


def ros_environment(domain_id: int, extra=None) -> dict:
    """Environment for a subprocess: loopback-only discovery in ``domain_id``."""
    env = dict(os.environ)
    env.update({
        'ROS_DOMAIN_ID': str(domain_id),
        'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
        'AMENT_PREFIX_PATH': os.environ.get('AMENT_PREFIX_PATH', sys.prefix),
        'PYTHONUNBUFFERED': '1',
        'RCUTILS_LOGGING_BUFFERED_STREAM': '0',
        'RCUTILS_COLORIZED_OUTPUT': '0',
    })
    env.pop('ROS_STATIC_PEERS', None)
    env.update(extra or {})
    return env


class NodeProcess:
    """An executable started in its own process group, with its combined output captured."""

    def __init__(self, argv, domain_id, name=None, env=None, cwd=None):
        self.argv = [str(arg) for arg in argv]
        self.name = name or Path(self.argv[0]).name
        self._lines = []
        self._lock = threading.Lock()
        self.process = subprocess.Popen(
            self.argv, env=ros_environment(domain_id, env), cwd=cwd or REPO_ROOT,
            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            text=True, start_new_session=True,
            # A test process that is killed (a CI timeout) leaves no node behind in its domain.
            preexec_fn=interrupted_with_this_thread())
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        for line in self.process.stdout:
            with self._lock:
                self._lines.append(line)

    def log(self) -> str:
        """Everything the process printed so far."""
        with self._lock:
            return ''.join(self._lines)

    def search(self, pattern) -> re.Match:
        """Return the first output line matching ``pattern`` so far, or None."""
        regex = re.compile(pattern)
        with self._lock:
            for line in self._lines:
                match = regex.search(line)
                if match:
                    return match
        return None

    def wait_for_line(self, pattern, timeout=20.0) -> re.Match:
        """Wait until a line matches ``pattern``; fail with the log if it never does."""
        regex = re.compile(pattern)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            match = self.search(regex)
            if match:
                return match
            if self.process.poll() is not None:
                self._reader.join(timeout=2.0)
                match = self.search(regex)
                if match:
                    return match
                raise AssertionError(f'{self.name} exited ({self.process.returncode}) before '
                                     f'printing {pattern!r}:\n{self.log()}')
            time.sleep(0.05)
        raise AssertionError(f'{self.name} did not print {pattern!r} within {timeout} s:\n'
                             f'{self.log()}')

    def running(self) -> bool:
        """Whether the process is still alive."""
        return self.process.poll() is None

    def send(self, sig) -> None:
        """Send ``sig`` to the process group without waiting (``stop`` reaps it later)."""
        try:
            os.killpg(self.process.pid, sig)
        except ProcessLookupError:
            pass

    def stop(self, sig=signal.SIGINT, timeout=10.0) -> int:
        """Send ``sig``; SIGKILL the group after ``timeout`` s. Returns the exit code."""
        if self.process.poll() is None:
            try:
                os.killpg(self.process.pid, sig)
            except ProcessLookupError:
                pass
            try:
                self.process.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self.process.pid, signal.SIGKILL)
                self.process.wait(timeout=5.0)
        self._reader.join(timeout=2.0)
        return self.process.returncode


class RosNode:
    """An in-process rclpy node in its own context and domain, spun by the test."""

    def __init__(self, domain_id, name='test_probe'):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_for(self, seconds):
        """Process callbacks for ``seconds``."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=min(0.02, max(0.0, deadline - time.monotonic())))

    def spin_until(self, predicate, timeout=10.0) -> bool:
        """Process callbacks until ``predicate()`` is true or ``timeout`` s pass."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.02)
        return bool(predicate())

    def close(self):
        """Destroy the node and shut its context down."""
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()
