"""
Where and how a node's process runs: its CPUs (``taskset``) and its scheduling class (``chrt``).

Both wrap a command line and exec it, so the process keeps the pid it was started with and every
thread it creates inherits the placement. ``macn_robot`` (``control_cpus``, ``learner_cpus``,
``control_priority``) and ``bench/control_latency.py`` place their nodes with these. A process
started real-time locks its memory once it is built (:func:`lock_memory`, from
:mod:`macn_nav.nodes.runner`).
"""

import ctypes
import os
from pathlib import Path
import re
import resource
import shutil
import subprocess
from typing import Optional, Tuple

from macn_nav.params_files import params_dirs

MAX_PRIORITY = 99
"""The highest ``SCHED_FIFO`` priority Linux gives (``chrt --max``)."""


def parse_cpus(text: str) -> Tuple[int, ...]:
    """
    Read a ``taskset -c`` CPU list (``'0'``, ``'0,2'``, ``'1-3'``) into sorted CPU numbers.

    :raises ValueError: not such a list, or it names a CPU this process may not use.
    """
    cpus = set()
    for part in text.split(','):
        match = re.fullmatch(r'(\d+)(?:-(\d+))?', part.strip())
        if match is None:
            raise ValueError(f'{text!r} is not a CPU list such as 0, 0,2 or 0-1')
        low, high = int(match.group(1)), int(match.group(2) or match.group(1))
        if high < low:
            raise ValueError(f'{text!r}: the range {part.strip()} is empty')
        cpus.update(range(low, high + 1))
    available = os.sched_getaffinity(0)
    if not cpus <= available:
        raise ValueError(f'{text!r} names CPUs {sorted(cpus - available)} that this machine '
                         f'does not give this process (it may use {sorted(available)})')
    return tuple(sorted(cpus))


def pinned(cpus: str, argv: list) -> list:
    """``argv`` run on ``cpus`` (through ``taskset``, which execs it: the same pid); '': as is."""
    return ['taskset', '-c', cpus] + argv if cpus else argv


def pinning_refusal(cpus: str) -> str:
    """Why a command cannot be :func:`pinned` to ``cpus`` (bad list, no taskset); '': it can."""
    try:
        parse_cpus(cpus)
    except ValueError as error:
        return str(error)
    if shutil.which('taskset') is None:
        return 'needs taskset (util-linux), which is not on the PATH'
    return ''


UDP_ONLY_PROFILE = 'fastdds_udp_only.xml'
"""Fast DDS profile (``params/``) of a :func:`real_time` process: UDP only, any interface."""

LOOPBACK_PROFILE = 'fastdds_loopback_udp.xml'
"""The same under LOCALHOST discovery: UDP on 127.0.0.1 only, its peers sought there."""

PROFILE_VARIABLES = ('FASTDDS_DEFAULT_PROFILES_FILE', 'FASTRTPS_DEFAULT_PROFILES_FILE')
"""Where Fast DDS 3 and 2 (Jazzy's 2.14) read a profiles file of the user's from."""

SENDER_THREAD_SETTING = 'builtin_controllers_sender_thread'
"""The profile element that places Fast DDS's asynchronous sender thread."""


def user_profiles_file() -> Optional[Tuple[str, str]]:
    """``(variable, path)`` of the Fast DDS profiles file the environment names; None: none."""
    for name in PROFILE_VARIABLES:
        if os.environ.get(name):
            return name, os.environ[name]
    return None


def shipped_profile(name: str = UDP_ONLY_PROFILE) -> str:
    """Return the shipped profile ``name``: the source tree's or the installed one."""
    for folder in params_dirs():
        if (folder / name).is_file():
            return str(folder / name)
    raise FileNotFoundError(f'{name} is in no params folder of macn_nav')


def localhost_discovery() -> bool:
    """Whether ROS discovery is LOCALHOST (``ROS_AUTOMATIC_DISCOVERY_RANGE``, else Humble's)."""
    discovery_range = os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE', '')
    if discovery_range:
        return discovery_range.upper() == 'LOCALHOST'
    return os.environ.get('ROS_LOCALHOST_ONLY') == '1'


def real_time_environment() -> list:
    """
    ``env`` arguments that give a :func:`real_time` process its DDS set-up: UDP only.

    Under LOCALHOST rmw_fastrtps 8.4 adds its shared-memory transport whatever a profile says,
    so there the process runs ``SYSTEM_DEFAULT`` discovery with :data:`LOOPBACK_PROFILE`, which
    keeps it on 127.0.0.1 itself; elsewhere the range stays and :data:`UDP_ONLY_PROFILE` applies.
    """
    if localhost_discovery():
        return ['-u', 'ROS_LOCALHOST_ONLY',
                f'{PROFILE_VARIABLES[1]}={shipped_profile(LOOPBACK_PROFILE)}',
                'ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT']
    return [f'{PROFILE_VARIABLES[1]}={shipped_profile(UDP_ONLY_PROFILE)}']


def real_time(priority: int, argv: list) -> list:
    """
    ``argv`` run in ``SCHED_FIFO`` at ``priority`` (``chrt``, which execs it); 0: as is.

    Its DDS participant gets a shipped profile (:func:`real_time_environment`) unless the
    environment names a profiles file of the user's own (:func:`profile_warning`), for two
    faults of Fast DDS 2.14 that a real-time control loop cannot live with:

    - Every thread the process creates inherits the class, Fast DDS's asynchronous sender too,
      which waits for a writer's mutex by retrying ``try_lock`` without sleeping
      (ros2/rmw_fastrtps#666). Held by another thread of the same priority on the same CPU, that
      mutex is never released and the process livelocks (seen here: a policy pinned to one CPU
      that never finished starting, its sender at 100 % of the CPU). The profiles start that
      thread in ``SCHED_OTHER``, which any real-time thread preempts.
    - Over shared memory, opening the port of a peer that has just subscribed to one of the
      process's topics runs a port health check that can wait a third of a second or more while
      it blocks the process's sends (eProsima/Fast-DDS#6535): the policy's ``cmd_vel`` stopped for
      0.34-0.44 s when a node subscribed (``bench/peer_joins.py``). The profiles use UDP only.
    """
    if not priority:
        return argv
    command = ['chrt', '--fifo', str(priority)] + argv
    if user_profiles_file() is not None:
        return command
    return ['env', *real_time_environment()] + command


def profile_warning() -> str:
    """
    Why the user's own Fast DDS profiles file may livelock a :func:`real_time` process; ''.

    '' when the environment names none, or the one it names places the sender thread.
    """
    named = user_profiles_file()
    if named is None:
        return ''
    name, path = named
    try:
        if SENDER_THREAD_SETTING in Path(path).read_text():
            return ''
    except (OSError, UnicodeDecodeError):
        pass
    return (f'{name}={path} is used as it is and does not set <{SENDER_THREAD_SETTING}>: '
            'a real-time process can livelock in Fast DDS unless that thread is '
            f'SCHED_OTHER (copy it from {shipped_profile()})')


def real_time_refusal(priority: int) -> str:
    """
    Why a child of this process could not run at ``SCHED_FIFO`` ``priority``; '' when it can.

    Asked of ``chrt`` itself, in a child: sched(7) lets a thread take a real-time priority with
    ``CAP_SYS_NICE`` (root, usually) or up to its ``RLIMIT_RTPRIO`` soft limit (``rtprio`` in
    ``/etc/security/limits.conf``), and a container's control group may hold no real-time
    budget at all, which no capability shows.
    """
    if not 1 <= priority <= MAX_PRIORITY:
        return f'{priority} is not a real-time priority (1 to {MAX_PRIORITY}; 0: none)'
    if shutil.which('chrt') is None:
        return 'needs chrt (util-linux), which is not on the PATH'
    try:
        real_time_environment()
    except FileNotFoundError as error:
        return f'{error} (reinstall the package)'
    trial = subprocess.run(real_time(priority, ['true']), capture_output=True, text=True)
    if trial.returncode == 0:
        return ''
    limit = resource.getrlimit(resource.RLIMIT_RTPRIO)[0]
    return (f'priority {priority} refused ({trial.stderr.strip()}): it needs CAP_SYS_NICE or an '
            f'rtprio limit of at least {priority} (this process has {limit}: set rtprio in '
            '/etc/security/limits.conf, log in again) and, in a container, a real-time budget')


def runs_real_time() -> bool:
    """Whether the calling thread runs in a real-time class (``SCHED_FIFO``, ``SCHED_RR``)."""
    return os.sched_getscheduler(0) in (os.SCHED_FIFO, os.SCHED_RR)  # 0: this thread


MCL_CURRENT, MCL_FUTURE, MCL_ONFAULT = 1, 2, 4
"""``mlockall(2)`` flags (Linux values; Python's ``os`` has no ``mlockall``)."""


def lock_memory() -> Optional[Tuple[bool, str]]:
    """
    Keep this process's pages in RAM if it runs real-time: (whether they are locked, and why).

    A real-time thread that touches a page the kernel has reclaimed waits for the disk: a
    major page fault. Proactive reclaim (DAMON's ``pageout`` on this machine: any page not
    touched for 60 s) or swap take the pages of code a loop runs rarely, and a weights load,
    the first decision to a new subscriber or a thread holding the GIL then pays for it
    (measured: 21 major faults and a tick 10 ms late right after the policy's file-backed
    pages were paged out; none with the lock; BENCHMARKS.md, "Control loop over DDS").
    Pages are locked as they are touched (``MCL_ONFAULT``: the 1.2 GB of mappings are not
    read in), new mappings too where ``RLIMIT_MEMLOCK`` is unlimited or the process is root
    (under a finite limit, a locked future mapping past it would fail to map). None when the
    process does not run real-time.
    """
    if not runs_real_time():
        return None
    unlimited = resource.getrlimit(resource.RLIMIT_MEMLOCK)[0] == resource.RLIM_INFINITY
    future = unlimited or os.geteuid() == 0
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.mlockall(MCL_CURRENT | MCL_ONFAULT | (MCL_FUTURE if future else 0)) != 0:
        error = os.strerror(ctypes.get_errno())
        return False, (f'memory not locked ({error}): pages of this real-time process can be '
                       'reclaimed and cost a disk read when touched; it needs CAP_IPC_LOCK or '
                       'a memlock limit above its mappings (memlock in limits.conf)')
    return True, ('memory locked as it is touched' +
                  ('' if future else ', not new mappings (RLIMIT_MEMLOCK is finite)'))
