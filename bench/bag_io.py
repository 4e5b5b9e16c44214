"""
Write and read rates (msgs/s) of 100-beam LaserScan bags: ours against the mcap libraries.

In one run, on the same ``--count`` scans (seeded ranges, 10 Hz log times), it times:

- writing: ``macn_nav.bags.BagWriter`` (rclpy CDR serialization + our MCAP/rosbag2 layout, with
  ``metadata.yaml``), the plain ``mcap`` writer fed the same rclpy bytes, and the
  ``mcap_ros2`` writer encoding message dicts itself;
- reading: ``BagReader.messages()`` raw bytes against plain ``mcap`` ``iter_messages``, and
  decoded messages (ours into rclpy objects via ``deserialize_message``, ours through
  ``BagReader.decoders()``) against ``mcap_ros2`` ``iter_decoded_messages``.

Every writer uses the same chunk compression. Each figure is the best of ``--repeats`` runs (the
least disturbed by other load on the machine). Ratios above 1 mean ours takes longer. The last
output line is one JSON object.

Run from the repository root::

    AMENT_PREFIX_PATH=$PWD/.venv .venv/bin/python bench/bag_io.py [--count 20000] [--seed 0]
"""

import argparse
import json
import math
from pathlib import Path
import platform
import shutil
import tempfile
import time

from macn_nav.bags import (
    BagReader, BagWriter, COMPRESSIONS, message_definition, QosOffer, topic_info_for,
    WriterOptions)
from macn_nav.scan import ScanSpec
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from mcap_ros2.decoder import DecoderFactory
from mcap_ros2.writer import Writer as Ros2Writer
import numpy as np
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import LaserScan

SCAN_TYPE = 'sensor_msgs/msg/LaserScan'
TOPIC = '/scan'
SCAN_PERIOD_NS = 100_000_000  # a 10 Hz lidar
MCAP_COMPRESSION = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
                    'none': CompressionType.NONE}


def float32(value) -> float:
    """Round to float32, as the message stores it, so read-back scans compare equal."""
    return float(np.float32(value))


def make_scans(count: int, seed: int) -> list:
    """Build ``count`` LaserScans shaped like the model's scanner, ranges drawn from ``seed``."""
    spec = ScanSpec()
    angles = spec.angles()
    rng = np.random.default_rng(seed)
    ranges = rng.uniform(spec.range_min, spec.range_max, size=(count, spec.beams))
    ranges[rng.random((count, spec.beams)) < 0.05] = math.inf  # no return
    scans = []
    for index, row in enumerate(ranges):
        scan = LaserScan(angle_min=float32(angles[0]), angle_max=float32(angles[-1]),
                         angle_increment=float32(angles[1] - angles[0]),
                         range_min=float32(spec.range_min), range_max=float32(spec.range_max),
                         ranges=row.astype(np.float32).tolist())
        scan.header.frame_id = 'laser'
        scan.header.stamp.sec, scan.header.stamp.nanosec = divmod(index * SCAN_PERIOD_NS,
                                                                  1_000_000_000)
        scans.append(scan)
    return scans


def as_dict(scan: LaserScan) -> dict:
    """Return the scan as the nested dict ``mcap_ros2``'s writer encodes."""
    return {'header': {'stamp': {'sec': scan.header.stamp.sec,
                                 'nanosec': scan.header.stamp.nanosec},
                       'frame_id': scan.header.frame_id},
            'angle_min': scan.angle_min, 'angle_max': scan.angle_max,
            'angle_increment': scan.angle_increment, 'time_increment': scan.time_increment,
            'scan_time': scan.scan_time, 'range_min': scan.range_min,
            'range_max': scan.range_max, 'ranges': list(scan.ranges),
            'intensities': list(scan.intensities)}


class Cases:
    """The timed write and read cases over one set of scans, in one scratch directory."""

    def __init__(self, scans, root: Path, compression: str, chunk_interval_s: float):
        self.scans = scans
        self.dicts = [as_dict(scan) for scan in scans]
        self.root = root
        self.compression = compression
        self.options = WriterOptions(compression=compression, chunk_interval_s=chunk_interval_s)
        self.definition = message_definition(SCAN_TYPE)

    def ours_write(self):
        """Write with our BagWriter."""
        with BagWriter(self.root / 'ours', self.options) as writer:
            writer.add_topic(topic_info_for(TOPIC, SCAN_TYPE, [QosOffer()]))
            for index, scan in enumerate(self.scans):
                writer.write(TOPIC, serialize_message(scan), index * SCAN_PERIOD_NS)
        return len(self.scans)

    def plain_mcap_write(self):
        """Write the same rclpy bytes with the plain mcap writer."""
        with open(self.root / 'plain.mcap', 'wb') as stream:
            writer = Writer(stream, compression=MCAP_COMPRESSION[self.compression])
            writer.start(profile='ros2', library='bench')
            schema = writer.register_schema(SCAN_TYPE, 'ros2msg', self.definition.encode())
            channel = writer.register_channel(TOPIC, 'cdr', schema)
            for index, scan in enumerate(self.scans):
                log_time = index * SCAN_PERIOD_NS
                writer.add_message(channel, log_time, serialize_message(scan), log_time)
            writer.finish()
        return len(self.scans)

    def mcap_ros2_write(self):
        """Write the dicts with the mcap_ros2 writer (it encodes CDR itself)."""
        with open(self.root / 'ros2.mcap', 'wb') as stream:
            writer = Ros2Writer(stream, compression=MCAP_COMPRESSION[self.compression])
            schema = writer.register_msgdef(SCAN_TYPE, self.definition)
            for index, message in enumerate(self.dicts):
                writer.write_message(TOPIC, schema, message, index * SCAN_PERIOD_NS)
            writer.finish()
        return len(self.dicts)

    def ours_read_raw(self):
        """Read our bag as raw bytes."""
        return sum(1 for _ in BagReader(self.root / 'ours').messages())

    def ours_read_rclpy(self):
        """Read our bag into rclpy LaserScan objects."""
        return sum(1 for message in BagReader(self.root / 'ours').messages()
                   if deserialize_message(message.data, LaserScan) is not None)

    def ours_read_dynamic(self):
        """Read our bag through its own schema (ROS-free decoder)."""
        reader = BagReader(self.root / 'ours')
        decode = reader.decoders()[0][TOPIC]
        return sum(1 for message in reader.messages() if decode(message.data) is not None)

    def plain_mcap_read_raw(self):
        """Read the plain mcap file as raw bytes."""
        with open(self.root / 'plain.mcap', 'rb') as stream:
            return sum(1 for _ in make_reader(stream).iter_messages(log_time_order=True))

    def mcap_ros2_read_decoded(self):
        """Read the mcap_ros2 file as decoded messages."""
        with open(self.root / 'ros2.mcap', 'rb') as stream:
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            return sum(1 for _ in reader.iter_decoded_messages(log_time_order=True))

    def clear(self):
        """Remove what the writers wrote, so the next repeat writes afresh (BagWriter insists)."""
        shutil.rmtree(self.root / 'ours', ignore_errors=True)
        for name in ('plain.mcap', 'ros2.mcap'):
            (self.root / name).unlink(missing_ok=True)

    # Writers first: the readers read what they wrote.
    ORDER = ('ours_write', 'plain_mcap_write', 'mcap_ros2_write', 'ours_read_raw',
             'ours_read_rclpy', 'ours_read_dynamic', 'plain_mcap_read_raw',
             'mcap_ros2_read_decoded')


def check_round_trip(cases: Cases):
    """Fail unless our bag gives back every scan, equal once deserialized."""
    messages = list(BagReader(cases.root / 'ours').messages())
    if len(messages) != len(cases.scans):
        raise SystemExit(f'our bag holds {len(messages)} of {len(cases.scans)} scans')
    for index, (message, scan) in enumerate(zip(messages, cases.scans)):
        # Compared as messages: rclpy leaves CDR padding bytes uninitialized.
        if (message.log_time != index * SCAN_PERIOD_NS
                or deserialize_message(message.data, LaserScan) != scan):
            raise SystemExit(f'scan {index} did not come back as written')


def main():
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('--count', type=int, default=20_000, help='scans per case')
    parser.add_argument('--seed', type=int, default=0, help='seed of the scan ranges')
    parser.add_argument('--repeats', type=int, default=3, help='best of this many runs')
    parser.add_argument('--compression', choices=COMPRESSIONS, default='zstd')
    parser.add_argument('--chunk-interval', type=float, default=WriterOptions.chunk_interval_s,
                        metavar='SECONDS', help="our writer's chunk span in log time")
    args = parser.parse_args()
    if args.count < 2 or args.repeats < 1:
        parser.error('--count must be >= 2 and --repeats >= 1')

    with tempfile.TemporaryDirectory(prefix='bag_io_') as scratch:
        cases = Cases(make_scans(args.count, args.seed), Path(scratch), args.compression,
                      args.chunk_interval)
        best = {name: math.inf for name in Cases.ORDER}
        for _ in range(args.repeats):
            cases.clear()
            for name in Cases.ORDER:
                begin = time.perf_counter()
                handled = getattr(cases, name)()
                best[name] = min(best[name], time.perf_counter() - begin)
                if handled != args.count:
                    raise SystemExit(f'{name} handled {handled} of {args.count} scans')
        check_round_trip(cases)
        sizes = {'ours_bytes': sum(path.stat().st_size
                                   for path in (cases.root / 'ours').glob('*.mcap')),
                 'plain_mcap_bytes': (cases.root / 'plain.mcap').stat().st_size,
                 'mcap_ros2_bytes': (cases.root / 'ros2.mcap').stat().st_size}

    figures = {f'{name}_msgs_per_s': round(args.count / best[name]) for name in Cases.ORDER}
    ratios = {
        'write_ours_vs_plain_mcap_x': best['ours_write'] / best['plain_mcap_write'],
        'write_ours_vs_mcap_ros2_x': best['ours_write'] / best['mcap_ros2_write'],
        'read_raw_ours_vs_plain_mcap_x': best['ours_read_raw'] / best['plain_mcap_read_raw'],
        'read_rclpy_ours_vs_mcap_ros2_x':
            best['ours_read_rclpy'] / best['mcap_ros2_read_decoded'],
        'read_dynamic_ours_vs_mcap_ros2_x':
            best['ours_read_dynamic'] / best['mcap_ros2_read_decoded'],
    }
    figures.update({name: round(ratio, 3) for name, ratio in ratios.items()})
    figures.update(sizes)
    for name, value in figures.items():
        print(f'{name:36s} {value:>12,}')
    figures.update(messages=args.count, seed=args.seed, repeats=args.repeats,
                   compression=args.compression, chunk_interval_s=args.chunk_interval,
                   python=platform.python_version())
    print(json.dumps(figures))


if __name__ == '__main__':
    main()
