"""
``macn_bag``: record, replay, inspect, check/repair and convert rosbag2-compatible bags.

  macn_bag record [-o DIR] [TOPIC ...] [--all] [--max-bag-size B] [--max-bag-duration S]
                  [--compression zstd|lz4|none]
  macn_bag replay BAG [--rate R] [--loop] [--start-offset S] [--topics T ...]
                  [--remap FROM:=TO ...] [--clock [HZ]] [--wait-for-subscribers S]
  macn_bag info BAG
  macn_bag check BAG [--repair OUT]
  macn_bag convert SOURCE OUT [--compression ...] [--max-bag-size B] [--max-bag-duration S]

``info``, ``check`` and ``convert`` need no ROS; ``record`` and ``replay`` run an rclpy node
(arguments after ``--ros-args`` go to it, e.g. ``--ros-args -p use_sim_time:=true``).
Exit codes: 0 fine, 1 ``check`` found problems, 2 bad input.
"""

import argparse
from datetime import datetime, timezone
import json
import sys
import time
from typing import List, Optional

from macn_nav.bags import (
    BagError, BagReader, check_bag, COMPRESSIONS, DEFAULT_TOPICS, qos_offers_from_yaml,
    ReplayOptions, rewrite_bag, WriterOptions)


def _writer_options(args) -> WriterOptions:
    return WriterOptions(compression=args.compression, max_bag_size=args.max_bag_size,
                         max_bag_duration_s=args.max_bag_duration,
                         chunk_interval_s=args.chunk_interval)


def _add_writer_arguments(parser):
    parser.add_argument('--compression', choices=COMPRESSIONS, default='zstd',
                        help='chunk compression (default zstd)')
    parser.add_argument('--max-bag-size', type=int, default=0, metavar='BYTES',
                        help='split files at this size (0: never)')
    parser.add_argument('--max-bag-duration', type=float, default=0.0, metavar='SECONDS',
                        help='split files at this duration (0: never)')
    parser.add_argument('--chunk-interval', type=float, default=WriterOptions.chunk_interval_s,
                        metavar='SECONDS', help='close a chunk once it spans this much time '
                        '(bounds what a crash loses)')


def _remap(text: str):
    source, separator, target = text.partition(':=')
    if not separator or not source or not target:
        raise argparse.ArgumentTypeError(f'remap must be FROM:=TO, got {text!r}')
    return source, target


def build_parser() -> argparse.ArgumentParser:
    """Argument parser of every subcommand."""
    parser = argparse.ArgumentParser(prog='macn_bag', description=__doc__.split('\n')[1])
    commands = parser.add_subparsers(dest='command', required=True)

    record = commands.add_parser('record', help='record topics to an MCAP bag')
    record.add_argument('topics', nargs='*', help=f'topics (default: {" ".join(DEFAULT_TOPICS)})')
    record.add_argument('-o', '--output', help='bag directory (default: macn_bag_<time>)')
    record.add_argument('-a', '--all', action='store_true', help='record every topic')
    _add_writer_arguments(record)

    replay = commands.add_parser('replay', help='publish a bag with its original timing')
    replay.add_argument('bag')
    replay.add_argument('-r', '--rate', type=float, default=1.0)
    replay.add_argument('-l', '--loop', action='store_true')
    replay.add_argument('--start-offset', type=float, default=0.0, metavar='SECONDS')
    replay.add_argument('--topics', nargs='+', default=[], help='play only these topics')
    replay.add_argument('--remap', type=_remap, nargs='+', default=[], metavar='FROM:=TO')
    replay.add_argument('--clock', type=float, nargs='?', const=40.0, default=0.0, metavar='HZ',
                        help='publish /clock at HZ (default 40 when given)')
    replay.add_argument(
        '--wait-for-subscribers', type=float, default=ReplayOptions.wait_for_subscribers_s,
        metavar='SECONDS', help='before the first message, wait up to SECONDS until every topic '
        'has a subscriber and every subscribing node has discovered the player (default '
        f'{ReplayOptions.wait_for_subscribers_s:g}; 0: do not wait)')

    info = commands.add_parser('info', help='duration, topics, types, counts, QoS')
    info.add_argument('bag')

    check = commands.add_parser('check', help='find damage; optionally write a repaired copy')
    check.add_argument('bag')
    check.add_argument('--repair', metavar='OUT', help='write every readable message to OUT')
    _add_writer_arguments(check)

    evaluate = commands.add_parser(
        'evaluate', help='open loop: run a checkpoint over recorded scans, compare decisions')
    evaluate.add_argument('bag')
    evaluate.add_argument('--checkpoint', required=True)
    evaluate.add_argument('--scan-topic', default='/scan')

    convert = commands.add_parser('convert', help='copy any bag (e.g. .db3) to MCAP')
    convert.add_argument('source')
    convert.add_argument('output')
    convert.add_argument('--topics', nargs='+', help='copy only these topics')
    _add_writer_arguments(convert)
    return parser


def _time(nanoseconds: int) -> str:
    stamp = datetime.fromtimestamp(nanoseconds / 1e9, tz=timezone.utc)
    seconds, fraction = divmod(nanoseconds, 1_000_000_000)
    return f'{stamp:%b %d %Y %H:%M:%S}.{fraction // 1_000_000:03d} UTC ({seconds}.{fraction:09d})'


def format_info(reader: BagReader) -> str:
    """Text like ``ros2 bag info``, plus any damage and what cannot be decoded."""
    index = reader.index()
    size = sum(path.stat().st_size for path in reader.files)
    storage = sorted({scan.storage_identifier for scan in index.files})
    lines = [
        f'Files:             {", ".join(path.name for path in reader.files)}',
        f'Bag size:          {size / 1024:.1f} KiB',
        f'Storage id:        {", ".join(storage)}',
        f'Duration:          {(index.end_time - index.starting_time) / 1e9:.3f} s',
        f'Start:             {_time(index.starting_time)}',
        f'End:               {_time(index.end_time)}',
        f'Messages:          {index.message_count}',
        'Topic information:',
    ]
    counts = index.counts
    for name, topic in index.topics.items():
        try:
            offers = qos_offers_from_yaml(topic.offered_qos_profiles)
            qos = '; '.join(offer.describe() for offer in offers) or 'unknown'
        except BagError as error:
            qos = str(error)
        lines.append(f'  Topic: {name} | Type: {topic.type_name} | Count: {counts[name]} | '
                     f'Serialization Format: {topic.serialization_format} | QoS: {qos}')
    _, undecodable = reader.decoders()
    lines += [f'Not decodable:     {name} ({reason})' for name, reason in undecodable.items()]
    lines += [f'Problem:           {problem}' for problem in index.all_problems]
    return '\n'.join(lines)


def _check(args) -> int:
    index = check_bag(args.bag)
    problems = index.all_problems
    for scan in index.files:
        state = 'complete' if scan.complete else 'UNFINISHED'
        print(f'{scan.path.name}: {state}, {scan.message_count} readable messages')
    for problem in problems:
        print(f'problem: {problem}')
    if args.repair:
        metadata = rewrite_bag(args.bag, args.repair, _writer_options(args), repairing=True)
        print(f'repaired copy {args.repair}: {metadata.message_count} messages')
    elif problems:
        print(f'to repair: macn_bag check {args.bag} --repair OUT')
    if not problems:
        print('OK')
    return 1 if problems else 0


def main(argv: Optional[List[str]] = None) -> int:
    """Entry point of ``macn_bag``; anything from ``--ros-args`` on goes to rclpy."""
    argv = list(sys.argv[1:] if argv is None else argv)
    split = argv.index('--ros-args') if '--ros-args' in argv else len(argv)
    # rclpy must not parse our own arguments (FROM:=TO would become a global remap).
    ros_args = ['macn_bag'] + argv[split:]
    args = build_parser().parse_args(argv[:split])
    try:
        if args.command == 'info':
            print(format_info(BagReader(args.bag)))
            return 0
        if args.command == 'check':
            return _check(args)
        if args.command == 'convert':
            metadata = rewrite_bag(args.source, args.output, _writer_options(args), args.topics)
            print(f'wrote {args.output}: {metadata.message_count} messages in '
                  f'{len(metadata.files)} file(s)')
            return 0
        if args.command == 'evaluate':
            from macn_nav.checkpoint_file import CheckpointError
            from macn_nav.finetune.config import LearningError
            from macn_nav.finetune.open_loop import open_loop_agreement
            try:
                print(json.dumps(open_loop_agreement(args.bag, args.checkpoint,
                                                     args.scan_topic)))
            except (CheckpointError, LearningError) as error:
                print(f'macn_bag evaluate: {error}', file=sys.stderr)
                return 2
            return 0
        if args.command == 'record':
            from macn_nav.nodes.bag_recorder import RecordConfig, record
            output = args.output or time.strftime('macn_bag_%Y_%m_%d-%H_%M_%S')
            config = RecordConfig(output=output, topics=tuple(args.topics or DEFAULT_TOPICS),
                                  all_topics=args.all, writer=_writer_options(args))
            return record(config, ros_args)
        from macn_nav.nodes.bag_player import play
        options = ReplayOptions(rate=args.rate, loop=args.loop, start_offset_s=args.start_offset,
                                clock_hz=args.clock, topics=tuple(args.topics),
                                remap=dict(args.remap),
                                wait_for_subscribers_s=args.wait_for_subscribers)
        return play(args.bag, options, args=ros_args)
    except BagError as error:
        print(f'macn_bag {args.command}: {error}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
