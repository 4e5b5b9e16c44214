"""
Running a sweep's trials: one after another in this process, or each as a Ray task.

On Ray every unfinished trial is one task that reserves one CPU and runs in a fresh worker
process (``max_calls=1``: nothing of one trial's torch or pybullet state reaches the next);
a worker that dies (a killed process, a lost node) is retried once, a trial that fails is
reported with its error and the others go on. Finished trials (``trial.json`` of the same
settings) are read back, not rerun, so a killed sweep restarted with the same ``--out`` runs
only what did not finish. Trial directories must be on a file system every node sees.

Networking: with no address a local Ray is started on 127.0.0.1 only. Ray takes the machine's
first non-loopback address as the node's unless told otherwise, and ``ray.init`` turns an
asked-for 127.0.0.1 back into that address unless ``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER`` is 0
(its switch for single-machine platforms), so both are set before Ray is imported; an
address on loopback (a cluster started on this machine) is joined the same way.
"""

import ipaddress
import os
from pathlib import Path
import socket
import sys
from typing import Callable, Dict, List, Optional

from macn_nav.sweep.grid import SweepGrid, Trial
from macn_nav.sweep.trial import finished_result, run_trial, trial_spec

LOOPBACK = '127.0.0.1'
"""The address a local sweep binds and connects on."""

SINGLE_MACHINE = 'RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER'
"""Ray's switch that keeps a node's address on loopback (see the module docstring)."""


WORKER_NICENESS = 'RAY_worker_niceness'
"""Ray's setting of its workers' niceness (15 unless set)."""

GCS_REQUEST_TIMEOUT = 'RAY_gcs_server_request_timeout_seconds'
"""Ray's timeout of a request to its GCS in seconds (60 unless set)."""


class SweepError(RuntimeError):
    """A sweep that cannot start: no Ray, no cluster at the address."""


def on_loopback(address: Optional[str]) -> bool:
    """Whether ``address`` (``HOST:PORT``, None: a local Ray) is on this machine's loopback."""
    if address is None:
        return True
    if address == 'auto':
        return False
    host = address.rpartition(':')[0].strip('[]') or address
    if host == 'localhost':
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _reachable(address: str, timeout: float = 5.0) -> None:
    """Refuse an address where nothing listens (``ray.init`` would retry it for minutes)."""
    host, colon, port = address.rpartition(':')
    if not colon or not port.isdigit():
        raise SweepError(f'--address wants auto or HOST:PORT, got {address!r}')
    try:
        socket.create_connection((host.strip('[]'), int(port)), timeout=timeout).close()
    except OSError as error:
        raise SweepError(f'no Ray cluster at {address}: {error.strerror or error}') from None


def start_ray(address: Optional[str], num_cpus: Optional[int]):
    """Start a local Ray on loopback (``address`` None) or join a cluster; returns ``ray``."""
    local = on_loopback(address)
    if local:
        os.environ[SINGLE_MACHINE] = '0'  # read when ray is first imported, and by its children
    if address is None:
        # Ray starts its workers at niceness 15, behind any other work on the machine; a
        # trial is the machine's work here.
        os.environ[WORKER_NICENESS] = '0'
        # When the driver is SIGKILLed its agents outlive it by this long, trying to tell
        # the dead GCS (60 s unless set); on one machine 15 s is ample for a live one.
        os.environ[GCS_REQUEST_TIMEOUT] = '15'
    if address not in (None, 'auto'):
        _reachable(address)
    try:
        import ray
    except ImportError:
        raise SweepError('macn_sweep needs Ray: pip install -r requirements-sweep.txt '
                         '(or run the trials in this process with --sequential)') from None
    options = {'log_to_driver': False}
    if address is None:
        options['include_dashboard'] = False
    if local:
        options['_node_ip_address'] = LOOPBACK
    try:
        if address is None:
            ray.init(num_cpus=num_cpus or os.cpu_count(), **options)
        else:
            ray.init(address=address, **options)
    except (ConnectionError, RuntimeError, ValueError) as error:
        raise SweepError(f'cannot start or join Ray at {address or "a new local node"}: '
                         f'{error}') from None
    return ray


def _remote_trial(ray):
    @ray.remote(num_cpus=1, max_calls=1, max_retries=1)
    def trial_task(trial: Trial, grid: SweepGrid, out: str) -> dict:
        return run_trial(trial, grid, Path(out), node=ray.get_runtime_context().get_node_id())
    return trial_task


def run_sweep(grid: SweepGrid, out: Path, address: Optional[str] = None,
              num_cpus: Optional[int] = None, sequential: bool = False,
              say: Callable[[str], None] = lambda line: print(line, file=sys.stderr)
              ) -> List[dict]:
    """
    Run every trial of ``grid`` that has not finished into ``out``; returns all results.

    ``sequential``: in this process, one after another (no Ray); otherwise on the Ray at
    ``address`` (None: a local one on loopback with ``num_cpus`` CPUs, default all).
    """
    trials = grid.trials()
    results: Dict[Trial, dict] = {}
    for trial in trials:
        done = finished_result(trial.directory(out), trial_spec(trial, grid))
        if done is not None:
            results[trial] = {**done, 'read_back': True}
    todo = [trial for trial in trials if trial not in results]
    say(f'macn_sweep: {len(trials)} trials, {len(results)} finished earlier, '
        f'{len(todo)} to run')
    if sequential:
        for trial in todo:
            results[trial] = _reported(trial, run_trial(trial, grid, out), say)
    elif todo:
        ray = start_ray(address, num_cpus)
        try:
            task = _remote_trial(ray)
            pending = {task.remote(trial, grid, str(out)): trial for trial in todo}
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1)
                trial = pending.pop(ready[0])
                try:
                    result = ray.get(ready[0])
                except ray.exceptions.RayError as error:  # the worker or its node died
                    result = {'status': 'failed', 'spec': trial_spec(trial, grid),
                              'error': f'{type(error).__name__}: {error}'}
                results[trial] = _reported(trial, result, say)
        finally:
            ray.shutdown()
    return [results[trial] for trial in trials]


def _reported(trial: Trial, result: dict, say) -> dict:
    if result['status'] == 'ok':
        say(f'{trial.world} {trial.learner} seed {trial.seed}: ok in {result["wall_s"]:.0f} s, '
            f'final rolling success {result["final_rolling_success"]:.2f}')
    else:
        say(f'{trial.world} {trial.learner} seed {trial.seed}: FAILED: {result["error"]}')
    return result
