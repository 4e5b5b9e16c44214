"""Command-line entry points (console scripts), the world flags they share, their params/."""

from pathlib import Path
from typing import List

SOURCE_PARAMS_DIR = Path(__file__).resolve().parents[2] / 'params'
"""``params/`` of the source tree (absent in an installed package)."""


def params_dirs() -> List[Path]:
    """Return the ``params/`` folders that exist: the source tree's, then the share directory's."""
    candidates = [SOURCE_PARAMS_DIR]
    try:
        from ament_index_python.packages import get_package_share_directory
        candidates.append(Path(get_package_share_directory('macn_nav')) / 'params')
    except (ImportError, LookupError, OSError, ValueError):
        pass
    return [path for path in candidates if path.is_dir()]


def add_world_arguments(parser, default: str = 'circuit') -> None:
    """Add ``--world`` and the ``--start`` / ``--goal`` of a map world to ``parser``."""
    parser.add_argument('--world', default=default,
                        help='circuit, circuit2, levine_world or map:<map_server yaml>; a map '
                        'world needs --start and --goal unless its YAML has start: [x, y, yaw] '
                        f'and goal: [x, y, radius] keys (default: {default})')
    parser.add_argument('--start', type=float, nargs=3, metavar=('X', 'Y', 'YAW'),
                        help='map worlds: the start pose in metres and radians, which must leave '
                        'the 0.30 x 0.28 m robot on free cells of the map and outside the goal')
    parser.add_argument('--goal', type=float, nargs=3, metavar=('X', 'Y', 'R'),
                        help='map worlds: the goal disc, centre and radius in metres, with room '
                        'for the robot on free cells')


def world_options(source) -> dict:
    """Return the map-world options (``start``, ``goal``) that ``source`` (flags, preset) sets."""
    return {key: getattr(source, key) for key in ('start', 'goal')
            if getattr(source, key, None) is not None}
