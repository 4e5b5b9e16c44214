r"""
Run one command several times while CPU hogs load the cores; count passes and time each run.

A flaky test shows itself under load: this is how the suite's "passes N times in a row with two
``yes > /dev/null`` hogs" and the SIGKILLed-learner figures in BENCHMARKS.md are measured::

    python bench/repeat_under_load.py --times 20 --hogs 2 -- .venv/bin/python -m pytest -q \
        test/test_learner_node.py -k sigkill
    python bench/repeat_under_load.py --times 5 --hogs 2 --cwd /tmp/fresh_clone -- make test

Each run's output goes to ``--logs/run_<i>.log``. The hogs are stopped however the loop ends.
The last line is one JSON object.
"""

import argparse
import json
from pathlib import Path
import subprocess
import sys
import time


def start_hogs(count: int):
    """Start ``count`` busy loops (``yes`` into /dev/null), one core each."""
    return [subprocess.Popen(['yes'], stdout=subprocess.DEVNULL) for _ in range(count)]


def repeat(command, times: int, cwd: Path, logs: Path, stop_on_failure: bool) -> list:
    """Run ``command`` ``times`` times in ``cwd``; returns one result dict per run."""
    logs.mkdir(parents=True, exist_ok=True)
    results = []
    for index in range(1, times + 1):
        log = logs / f'run_{index}.log'
        started = time.monotonic()
        with open(log, 'w') as output:
            code = subprocess.run(command, cwd=cwd, stdout=output, stderr=subprocess.STDOUT,
                                  stdin=subprocess.DEVNULL).returncode
        seconds = time.monotonic() - started
        results.append({'run': index, 'returncode': code, 'seconds': round(seconds, 1),
                        'log': str(log)})
        print(f'run {index}: {"pass" if code == 0 else f"FAIL ({code})"} in {seconds:.0f} s, '
              f'log {log}', flush=True)
        if code != 0 and stop_on_failure:
            break
    return results


def main(argv=None) -> int:
    """Parse the arguments, run the loop under load, print the summary."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--times', type=int, default=5, help='runs of the command (>= 1)')
    parser.add_argument('--hogs', type=int, default=2, help='CPU hogs beside it (>= 0)')
    parser.add_argument('--cwd', type=Path, default=Path.cwd(), help='where to run it')
    parser.add_argument('--logs', type=Path, default=Path('runs/repeat_under_load'),
                        help='folder for one log per run')
    parser.add_argument('--stop-on-failure', action='store_true',
                        help='end the loop at the first failing run')
    parser.add_argument('command', nargs=argparse.REMAINDER,
                        help='the command, after --')
    args = parser.parse_args(argv)
    command = args.command[1:] if args.command[:1] == ['--'] else args.command
    if not command or args.times < 1 or args.hogs < 0:
        parser.error('need a command after --, --times >= 1 and --hogs >= 0')
    hogs = start_hogs(args.hogs)
    try:
        results = repeat(command, args.times, args.cwd, args.logs.resolve(),
                         args.stop_on_failure)
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()
    passed = sum(result['returncode'] == 0 for result in results)
    print(f'{passed} of {len(results)} runs passed with {args.hogs} CPU hogs', flush=True)
    print(json.dumps({'command': command, 'hogs': args.hogs, 'runs': len(results),
                      'passed': passed, 'seconds': [r['seconds'] for r in results]}))
    return 0 if passed == len(results) else 1


if __name__ == '__main__':
    sys.exit(main())
