"""
Where and how a node's process runs: its CPUs (``taskset``) and its scheduling class (``chrt``).

Both wrap a command line and exec it, so the process keeps the pid it was started with and every
thread it creates inherits the placement. ``macn_robot`` (``control_cpus``, ``learner_cpus``,
``control_priority``) and ``bench/control_latency.py`` place their nodes with these.
"""

import os
import re
import resource
from typing import Tuple

MAX_PRIORITY = 99
"""The highest ``SCHED_FIFO`` priority Linux gives (``chrt --max``)."""

CAP_SYS_NICE = 23
"""The capability bit that lets a process raise any thread to real time (capabilities(7))."""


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


def real_time(priority: int, argv: list) -> list:
    """``argv`` run in ``SCHED_FIFO`` at ``priority`` (``chrt``, which execs it); 0: as is."""
    return ['chrt', '--fifo', str(priority)] + argv if priority else argv


def real_time_refusal(priority: int) -> str:
    """
    Why this process could not start a child at ``SCHED_FIFO`` ``priority``; '' when it can.

    sched(7): a thread may take a real-time priority with ``CAP_SYS_NICE`` (root, usually) or
    up to its ``RLIMIT_RTPRIO`` soft limit (``rtprio`` in ``/etc/security/limits.conf``).
    """
    if not 1 <= priority <= MAX_PRIORITY:
        return f'{priority} is not a real-time priority (1 to {MAX_PRIORITY}; 0: none)'
    with open('/proc/self/status') as status:
        effective = next(int(line.split()[1], 16) for line in status
                         if line.startswith('CapEff:'))
    limit = resource.getrlimit(resource.RLIMIT_RTPRIO)[0]
    if effective >> CAP_SYS_NICE & 1 or limit == resource.RLIM_INFINITY or limit >= priority:
        return ''
    return (f'priority {priority} needs CAP_SYS_NICE or an rtprio limit of at least {priority} '
            f'(this process has {limit}: set rtprio in /etc/security/limits.conf, log in again)')
