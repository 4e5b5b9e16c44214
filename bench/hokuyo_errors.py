"""
Lidar error figures of the real Hokuyo URG log, the numbers behind the ``real_scarab`` preset.

Measures ``scans.npz`` (default the CCNY Hokuyo URG-04LX log in ``../shared``) with
:func:`sim_bridge.lidar_errors.measure`, prints the figures beside the preset's values and ends
with one JSON line of all of them.

Example: ``python bench/hokuyo_errors.py``.
"""

import argparse
import json
from pathlib import Path

from sim_bridge.lidar_errors import load_scans, measure
from sim_bridge.randomization import PRESETS

SCANS = Path(__file__).resolve().parents[2] / 'shared/data/real_scans/ccny_hokuyo_demo/scans.npz'


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--scans', type=Path, default=SCANS, help='a scans.npz LaserScan log')
    args = parser.parse_args(argv)
    errors = measure(*load_scans(args.scans))
    preset = PRESETS['real_scarab']
    print(f'{args.scans}: {errors.scans} scans of {errors.beams} beams over '
          f'{errors.fov_degrees:.2f} degrees')
    print(f'raw readings: too close {errors.too_close_share:.2%}, no return '
          f'{errors.no_return_share:.2%}')
    print(f"model's 100 bins: too close {errors.model_too_close_share:.2%}, again in the next "
          f'scan {errors.model_too_close_persistence:.0%}')
    print('too-close rate of the bins by true range:')
    for start, rate, count in errors.too_close_by_range:
        print(f'  {start:.1f}-{start + 0.5:.1f} m: {rate:6.1%} of {count}')
    print(f'far_range {errors.far_range:g} m: near {errors.near_too_close:.3f} '
          f'(preset too_close {preset.too_close:g}), far {errors.far_too_close:.3f} '
          f'(preset far_too_close {preset.far_too_close:g}, far_range {preset.far_range:g})')
    print(f'range noise over {errors.still_scans} still scans, median spread of a beam:')
    for start, sigma, count in errors.noise_by_range:
        print(f'  {start:.1f}-{start + 0.5:.1f} m: {sigma * 1000:5.1f} mm over {count} beams')
    print(f'fit: {errors.noise * 1000:.1f} mm + {errors.noise_per_metre * 1000:.2f} mm/m '
          f'(preset scan_noise {preset.scan_noise:g} m, scan_noise_per_metre '
          f'{preset.scan_noise_per_metre:g}); dropout: preset {preset.dropout:g}')
    print(json.dumps({'log': str(args.scans), **errors.to_dict()}))


if __name__ == '__main__':
    main()
