"""
macn_sweep: the grid file, trials equal to plain macn_train runs, failures, resume, Ray.

The Ray tests start real Ray processes (a local one from the driver, and a two-node cluster
on loopback) and check, from /proc, that none of them holds a socket on a non-loopback
address and that none is left when the test ends. Every process is tagged through its
environment (inherited by all of Ray's children), so that the test finds exactly its own.
"""

import csv
import ipaddress
import json
import os
from pathlib import Path
import signal
import socket
import subprocess
import sys
import time
import uuid

from macn_nav.cli import sweep, train
from macn_nav.sweep.engine import on_loopback, SINGLE_MACHINE, WORKER_NICENESS
from macn_nav.sweep.grid import grid_from_dict, GridError, load_grid, Trial
import pytest
import yaml

pytestmark = pytest.mark.long  # two Ray sweeps, ~50 s each

SWEEP = [sys.executable, '-m', 'macn_nav.cli.sweep']
# Two variants x two seeds of 240 env steps (2 envs, 30-step episodes): seconds each.
TINY = {'worlds': ['circuit'], 'variants': ['ma_ac_ar', 'ac'], 'seeds': [0, 1], 'steps': 240,
        'num_envs': 2, 'set': {'episode_steps': 30}, 'eval_episodes': 1}
TAG = 'MACN_SWEEP_TEST_TAG'


def _grid_file(tmp_path, grid) -> Path:
    path = tmp_path / 'grid.yaml'
    path.write_text(yaml.safe_dump(grid))
    return path


def _rows(path):
    with Path(path).open(newline='') as handle:
        return [{key: value for key, value in row.items() if key != 'wall_time'}
                for row in csv.DictReader(handle)]


def test_a_grid_lists_every_world_learner_and_seed_once():
    grid = grid_from_dict({**TINY, 'peers': ['ppo']})
    assert grid.trials() == [Trial('circuit', learner, seed)
                             for learner in ('ma_ac_ar', 'ac', 'peer_ppo') for seed in (0, 1)]
    assert grid.trials()[-1].peer == 'ppo' and grid.trials()[0].peer is None
    assert grid.set_arguments() == ['--set', 'episode_steps=30']
    assert Trial('map:maps/a b.yaml', 'ac', 3).directory(Path('o')) == Path(
        'o/map_maps_a_b.yaml/ac/seed_3')


@pytest.mark.parametrize('change, message', [
    ({'worlds': []}, 'at least one world'),
    ({'variants': ['dqn']}, 'dqn'),
    ({'variants': [], 'peers': []}, 'variants or peers'),
    ({'peers': ['dreamer']}, 'unknown peers'),
    ({'seeds': [0, 0]}, 'distinct'),
    ({'seeds': [-1]}, 'integers >= 0'),
    ({'episodes': 5}, 'not both'),
    ({'steps': None, 'peers': ['ppo']}, 'give steps'),
    ({'steps': 0}, 'steps must be an integer >= 1'),
    ({'set': ['a2c.epochs=2']}, 'set must map'),
    ({'colour': 'red'}, 'unknown grid keys'),
])
def test_a_grid_that_cannot_run_is_refused_with_the_reason(change, message):
    with pytest.raises(GridError, match=message):
        grid_from_dict({key: value for key, value in {**TINY, **change}.items()
                        if value is not None})


def test_a_bad_override_or_grid_file_fails_before_any_trial(tmp_path, capsys):
    path = _grid_file(tmp_path, {**TINY, 'set': {'a2c.nothing': 1}})
    assert sweep.main([str(path), '--out', str(tmp_path / 'out'), '--sequential']) == 2
    assert 'no such preset key' in capsys.readouterr().err
    (tmp_path / 'broken.yaml').write_text('worlds: [circuit\n')
    assert sweep.main([str(tmp_path / 'broken.yaml'), '--out', str(tmp_path / 'out')]) == 2
    assert 'not valid YAML' in capsys.readouterr().err
    assert not (tmp_path / 'out').exists()


PARAMS = Path(__file__).parents[1] / 'params'
"""The package's shipped presets and grids."""

SHIPPED_GRID_TRIALS = {'sweep_table1.yaml': 60, 'sweep_peers.yaml': 27,
                       'sweep_circuit2_peers.yaml': 6, 'sweep_circuit2_reuse.yaml': 3,
                       'sweep_circuit2_reuse_n64.yaml': 3, 'sweep_levine_reuse_n64.yaml': 3}
"""The trial count of every grid in ``params/``."""


@pytest.mark.parametrize('path', sorted(PARAMS.glob('sweep_*.yaml')), ids=lambda path: path.name)
def test_the_shipped_grids_are_runnable(path):
    grid = load_grid(path)
    sweep.check_recipes(grid)
    assert path.name in SHIPPED_GRID_TRIALS, f'add {path.name} and its trial count above'
    assert len(grid.trials()) == SHIPPED_GRID_TRIALS[path.name]


def test_an_address_where_no_cluster_listens_is_refused_at_once(tmp_path, capsys):
    with socket.socket() as free:  # a port nothing listens on
        free.bind(('127.0.0.1', 0))
        port = free.getsockname()[1]
    path = _grid_file(tmp_path, TINY)
    for address, message in ((f'127.0.0.1:{port}', 'no Ray cluster at'),
                             ('127.0.0.1', 'HOST:PORT')):
        assert sweep.main([str(path), '--out', str(tmp_path / 'out'), '--address',
                           address]) == 2
        assert message in capsys.readouterr().err
    assert not (tmp_path / 'out').exists()


@pytest.mark.parametrize('address, local', [
    (None, True), ('127.0.0.1:6379', True), ('localhost:1', True), ('[::1]:6379', True),
    ('auto', False), ('10.0.0.5:6379', False), ('head.cluster:6379', False)])
def test_only_a_loopback_address_counts_as_this_machine(address, local):
    assert on_loopback(address) is local


def test_a_failed_trial_is_reported_the_others_finish_and_resume_reruns_only_it(
        tmp_path, capsys):
    grid = {**TINY, 'worlds': ['circuit', f'map:{tmp_path / "missing.yaml"}'],
            'variants': ['ac'], 'seeds': [0]}
    path, out = _grid_file(tmp_path, grid), tmp_path / 'out'
    assert sweep.main([str(path), '--out', str(out), '--sequential']) == 1
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    ok, failed = summary['results']
    assert (ok['status'], failed['status'], summary['failed']) == ('ok', 'failed', 1)
    assert 'macn_train exited 2' in failed['error'] and 'missing.yaml' in failed['error']
    assert 'failed' in (out / 'sweep.md').read_text()
    assert (out / 'curves_circuit.png').stat().st_size > 1000
    finished = out / 'circuit' / 'ac' / 'seed_0' / 'trial.json'
    stamp = finished.stat().st_mtime_ns
    assert sweep.main([str(path), '--out', str(out), '--sequential']) == 1
    again = json.loads(capsys.readouterr().out.strip().splitlines()[-1])['results']
    assert again[0]['read_back'] and 'read_back' not in again[1]
    assert finished.stat().st_mtime_ns == stamp  # not rerun
    # Another grid into the same directory is refused rather than mixed in.
    other = _grid_file(tmp_path, {**grid, 'steps': 90})
    assert sweep.main([str(other), '--out', str(out), '--sequential']) == 2
    assert 'another grid' in capsys.readouterr().err


# Ray: real processes.

def _tagged(tag):
    """List the live processes (pids) whose environment carries ``tag``."""
    pids = []
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit():
            continue
        try:
            environ = (entry / 'environ').read_bytes()
        except OSError:
            continue
        if f'{TAG}={tag}'.encode() in environ.split(b'\0'):
            pids.append(int(entry.name))
    return pids


def _address(hex_address: str) -> ipaddress._BaseAddress:
    packed = bytes.fromhex(hex_address)
    # /proc/net/tcp{,6} prints each 32-bit word of the address in host (little-endian) order.
    words = b''.join(packed[index:index + 4][::-1] for index in range(0, len(packed), 4))
    return ipaddress.ip_address(words)


def _non_loopback_sockets(pids):
    """``(pid, address)`` of every inet socket of ``pids`` bound or connected off loopback."""
    inodes = {}
    for pid in pids:
        try:
            for fd in Path(f'/proc/{pid}/fd').iterdir():
                target = os.readlink(fd)
                if target.startswith('socket:['):
                    inodes[target[8:-1]] = pid
        except OSError:
            continue
    found = []
    for table in ('tcp', 'tcp6', 'udp', 'udp6'):
        for line in Path(f'/proc/net/{table}').read_text().splitlines()[1:]:
            fields = line.split()
            if fields[9] not in inodes:
                continue
            for endpoint in fields[1:3]:
                address = _address(endpoint.split(':')[0])
                mapped = getattr(address, 'ipv4_mapped', None)
                if not (address.is_loopback or address.is_unspecified and endpoint == fields[2]
                        or mapped is not None and mapped.is_loopback):
                    found.append((inodes[fields[9]], table, str(address)))
    return found


def test_the_socket_check_flags_a_socket_on_every_interface_and_passes_loopback():
    with socket.socket() as anywhere, socket.socket() as loopback, \
            socket.socket(socket.AF_INET6) as anywhere6:
        anywhere.bind(('0.0.0.0', 0))
        loopback.bind(('127.0.0.1', 0))
        anywhere6.bind(('::', 0))
        for listening in (anywhere, loopback, anywhere6):
            listening.listen()
        found = _non_loopback_sockets([os.getpid()])
    assert sorted(address for _, _, address in found) == ['0.0.0.0', '::']


def _running_trials(tag):
    """List the tagged processes that are running a trial (Ray's ``ray::trial_task`` title)."""
    running = []
    for pid in _tagged(tag):
        try:
            title = Path(f'/proc/{pid}/cmdline').read_bytes()
        except OSError:
            continue
        if title.startswith(b'ray::trial_task'):
            running.append(pid)
    return running


def _wait_gone(tag, timeout=120.0):
    deadline = time.monotonic() + timeout
    while _tagged(tag) and time.monotonic() < deadline:
        time.sleep(0.2)
    left = _tagged(tag)
    for pid in left:  # stop what is left, then fail: nothing may outlive its sweep
        os.kill(pid, signal.SIGKILL)
    return left


def _watch_sockets(process, tag):
    """Poll the tagged processes' sockets until ``process`` exits; return those off loopback."""
    seen, sampled = [], 0
    while process.poll() is None:
        pids = _tagged(tag)
        seen += _non_loopback_sockets(pids)
        sampled += bool(pids)
        time.sleep(0.3)
    return seen, sampled


@pytest.fixture
def tag():
    """Tag this test's processes; at the end, assert that none of them is left."""
    value = uuid.uuid4().hex
    yield value
    assert _wait_gone(value) == []


def _env(tag):
    return {**os.environ, TAG: tag}


def test_a_local_ray_sweep_stays_on_loopback_equals_plain_runs_and_resumes_after_sigkill(
        tmp_path, tag):
    path, out = _grid_file(tmp_path, TINY), tmp_path / 'out'
    first = subprocess.Popen([*SWEEP, str(path), '--out', str(out), '--num-cpus', '1'],
                             env=_env(tag), stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                             text=True)
    # One CPU: trials one at a time; the driver is killed once the first has finished.
    results = [Trial('circuit', learner, seed).directory(out) / 'trial.json'
               for learner in TINY['variants'] for seed in TINY['seeds']]
    deadline = time.monotonic() + 300
    while not any(result.exists() for result in results) and time.monotonic() < deadline:
        assert first.poll() is None, 'the sweep ended before it was killed'
        time.sleep(0.2)
    first.send_signal(signal.SIGKILL)
    first.wait()
    # The trial that was running dies with its raylet, so nothing races the rerun into its
    # directory; Ray's agents may linger a few seconds more (the fixture waits for them).
    deadline = time.monotonic() + 60
    while _running_trials(tag) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert _running_trials(tag) == []
    finished = {result: result.stat().st_mtime_ns for result in results if result.exists()}
    assert 1 <= len(finished) < len(results)

    second = subprocess.Popen([*SWEEP, str(path), '--out', str(out)], env=_env(tag),
                              stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    off_loopback, sampled = _watch_sockets(second, tag)
    summary = json.loads(second.stdout.read().strip().splitlines()[-1])
    assert second.returncode == 0 and sampled > 0
    assert off_loopback == []
    assert [bool(result.get('read_back')) for result in summary['results']] == [
        result in finished for result in results]
    assert all(result.stat().st_mtime_ns == stamp for result, stamp in finished.items())
    # Each trial is the plain macn_train run with its flags, row for row.
    for trial in [Trial('circuit', learner, seed) for learner in TINY['variants']
                  for seed in TINY['seeds']]:
        plain = tmp_path / 'plain' / trial.learner / str(trial.seed)
        assert train.main(['--world', 'circuit', '--variant', trial.learner, '--seed',
                           str(trial.seed), '--steps', '240', '--num-envs', '2', '--set',
                           'episode_steps=30', '--out', str(plain), '--no-progress']) == 0
        assert _rows(trial.directory(out) / 'episodes.csv') == _rows(plain / 'episodes.csv')


def test_a_sweep_on_a_two_node_loopback_cluster_uses_both_nodes(tmp_path, tag, monkeypatch):
    monkeypatch.setenv(TAG, tag)  # the cluster's processes are this process's children
    monkeypatch.setenv(SINGLE_MACHINE, '0')
    monkeypatch.setenv(WORKER_NICENESS, '0')
    from ray.cluster_utils import Cluster
    cluster = Cluster(initialize_head=True, head_node_args={
        'num_cpus': 1, 'node_ip_address': '127.0.0.1', 'include_dashboard': False})
    try:
        cluster.add_node(num_cpus=1, node_ip_address='127.0.0.1')
        cluster.wait_for_nodes()
        grid = {**TINY, 'variants': ['ac'], 'seeds': [0, 1]}
        path, out = _grid_file(tmp_path, grid), tmp_path / 'out'
        driver = subprocess.Popen([*SWEEP, str(path), '--out', str(out), '--address',
                                   cluster.address], env=_env(tag), stdout=subprocess.PIPE,
                                  stderr=subprocess.DEVNULL, text=True)
        off_loopback, sampled = _watch_sockets(driver, tag)
        summary = json.loads(driver.stdout.read().strip().splitlines()[-1])
        assert driver.returncode == 0 and sampled > 0
        assert off_loopback == []
        assert off_loopback + _non_loopback_sockets(_tagged(tag)) == []
        assert len({result['node'] for result in summary['results']}) == 2
        plain = tmp_path / 'plain'
        assert train.main(['--world', 'circuit', '--variant', 'ac', '--seed', '1', '--steps',
                           '240', '--num-envs', '2', '--set', 'episode_steps=30', '--out',
                           str(plain), '--no-progress']) == 0
        lost = Trial('circuit', 'ac', 1).directory(out)
        assert _rows(lost / 'episodes.csv') == _rows(plain / 'episodes.csv')
        # Resume on the cluster: a trial whose result is gone runs again, the other is read.
        (lost / 'trial.json').unlink()
        again = subprocess.run([*SWEEP, str(path), '--out', str(out), '--address',
                                cluster.address], env=_env(tag), capture_output=True, text=True)
        results = json.loads(again.stdout.strip().splitlines()[-1])['results']
        assert again.returncode == 0
        assert [bool(result.get('read_back')) for result in results] == [True, False]
        assert _rows(lost / 'episodes.csv') == _rows(plain / 'episodes.csv')
    finally:
        cluster.shutdown()


def test_a_peer_trial_runs_bench_peers_on_the_grid_env_settings(tmp_path, capsys):
    pytest.importorskip('stable_baselines3', reason='the peers are optional '
                        '(requirements-peers.txt)')
    grid = {'worlds': ['circuit2'], 'peers': ['ppo'], 'seeds': [0], 'steps': 256,
            'num_envs': 2, 'set': {'collision_reward': -50}, 'eval_episodes': 4}
    out = tmp_path / 'out'
    assert sweep.main([str(_grid_file(tmp_path, grid)), '--out', str(out), '--sequential']) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])['results'][0]
    assert result['status'] == 'ok' and result['episodes'] > 0
    # circuit2's evaluation with the bookshelf and without, as a macn_train trial's
    assert {'eval_sampled_blocked', 'eval_greedy_open'} <= set(result)
    directory = Trial('circuit2', 'peer_ppo', 0).directory(out)
    cell = json.loads((directory / 'peers' / 'circuit2' / 'ppo' / 'seed_0' / 'cell.json')
                      .read_text())
    assert cell['settings']['collision_reward'] == -50  # the env setting reached the peer
    assert len(_rows(directory / 'episodes.csv')) == result['episodes']
