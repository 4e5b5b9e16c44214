"""
Benchmark: how long loading a weights update holds another Python thread off.

``policy_node`` loads updates in a background thread while its control thread must run on
time; both need the GIL. This puts a ticker thread beside a loader: the ticker sleeps 1 ms at a
time and records how late each wake-up is, while the loader calls
:func:`macn_nav.control.load_weights` ``--loads`` times, 20 ms apart (as the node's loader
would, on the same checkpoint). Prints one JSON object: the load's wall time, and the ticker's
lateness during the loads and before them (idle)::

    .venv/bin/python bench/load_stall.py [--loads 100] [--checkpoint PATH]

Run it with another checkout's ``macn_nav`` first on ``PYTHONPATH`` to measure that one (the
script needs nothing else of the package).
"""

import argparse
import json
from pathlib import Path
import sys
import threading
import time

from macn_nav.control import load_weights
import numpy as np


def percentiles(values_ms):
    values = np.asarray(values_ms)
    return {'p50': round(float(np.median(values)), 3),
            'p99': round(float(np.percentile(values, 99)), 3),
            'max': round(float(values.max()), 3)}


def main():
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--loads', type=int, default=100)
    parser.add_argument('--checkpoint', type=Path, default=Path(__file__).resolve().parents[1]
                        / 'macn_nav' / 'weights' / 'circuit.safetensors')
    args = parser.parse_args()
    for _ in range(5):  # warm: imports, caches, the step's compiled kernels
        load_weights(args.checkpoint)
    stop = threading.Event()
    lateness = []

    def tick():
        while not stop.is_set():
            started = time.perf_counter()
            time.sleep(0.001)
            lateness.append((time.perf_counter() - started - 0.001) * 1e3)

    ticker = threading.Thread(target=tick)
    ticker.start()
    time.sleep(0.5)
    idle = len(lateness)
    loads = []
    for _ in range(args.loads):
        started = time.perf_counter()
        load_weights(args.checkpoint)
        loads.append((time.perf_counter() - started) * 1e3)
        time.sleep(0.02)
    stop.set()
    ticker.join()
    print(json.dumps({
        'macn_nav': str(Path(sys.modules['macn_nav'].__file__).parent),
        'loads': args.loads, 'load_ms': percentiles(loads),
        'ticker_late_ms_loading': percentiles(lateness[idle:]),
        'ticker_late_ms_idle': percentiles(lateness[:idle]),
        'torch_imported': 'torch' in sys.modules}))


if __name__ == '__main__':
    main()
