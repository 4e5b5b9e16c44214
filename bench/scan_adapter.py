"""
Benchmark the lidar adapter: time to turn one LaserScan into model input.

Prints one line per scanner shape and, last, one JSON object with the figures (microseconds).
Run: ``.venv/bin/python bench/scan_adapter.py [--repeats N]``.
"""

import argparse
import json
import math
import time

from macn_nav.scan import scan_to_input, ScanSpec
import numpy as np

# (name, beams, field of view in degrees): common lidars the adapter is used with.
SCANNERS = [('model-native 100 @ 240', 100, 240.0), ('URG-04LX 682 @ 240', 682, 240.0),
            ('UST-10LX 1081 @ 270', 1081, 270.0), ('LDS-01 360 @ 360', 360, 360.0),
            ('4000 @ 360', 4000, 360.0)]


def time_scanner(beams, fov_degrees, repeats, rng):
    """Return p50 and p99 in microseconds of adapting random scans of one shape."""
    fov = math.radians(fov_degrees)
    increment = fov / beams if fov_degrees >= 360.0 else fov / (beams - 1)
    spec = ScanSpec()
    scans = rng.uniform(0.0, 8.0, size=(16, beams))
    scans[:, ::17] = np.inf
    samples = []
    for index in range(repeats):
        start = time.perf_counter()
        scan_to_input(scans[index % 16], -fov / 2, increment, 0.02, 5.6, spec)
        samples.append(time.perf_counter() - start)
    return np.percentile(samples, 50) * 1e6, np.percentile(samples, 99) * 1e6


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--repeats', type=int, default=2000)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    figures = {}
    for name, beams, fov in SCANNERS:
        p50, p99 = time_scanner(beams, fov, args.repeats, rng)
        figures[name] = {'p50_us': round(p50, 1), 'p99_us': round(p99, 1)}
        print(f'{name:>24}: p50 {p50:8.1f} us  p99 {p99:8.1f} us')
    print(json.dumps({'benchmark': 'scan_adapter', 'repeats': args.repeats, 'scanners': figures}))


if __name__ == '__main__':
    main()
