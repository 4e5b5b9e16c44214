"""Command-line entry points (console scripts) and the world flags they share."""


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
