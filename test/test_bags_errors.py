"""Bad bags, metadata and paths: one line naming the file and problem, exit 2, nothing written."""

import shutil

from macn_nav.bags import BagReader, BagWriter, QosOffer, topic_info_for
from macn_nav.cli.bag import main as macn_bag
import pytest
from rclpy.serialization import serialize_message
from std_msgs.msg import String
import yaml

from checkpoints import write_checkpoint  # noqa: I100 - test helper module

SECOND = 1_000_000_000


def _good_bag(directory):
    with BagWriter(directory) as writer:
        writer.add_topic(topic_info_for('/chatter', 'std_msgs/msg/String', [QosOffer()]))
        for i in range(5):
            writer.write('/chatter', serialize_message(String(data=str(i))), i * SECOND)
    return directory


def _edited_metadata(tmp_path, edit):
    """Write a good bag, then rewrite its metadata.yaml with ``edit`` (of the parsed document)."""
    bag = _good_bag(tmp_path / 'bag')
    path = bag / 'metadata.yaml'
    document = yaml.safe_load(path.read_text())
    edit(document['rosbag2_bagfile_information'])
    path.write_text(yaml.safe_dump(document))
    return bag


def _metadata_bytes(tmp_path, data):
    bag = _good_bag(tmp_path / 'bag')
    (bag / 'metadata.yaml').write_bytes(data)
    return bag


def _random_file(tmp_path, name):
    path = tmp_path / name
    path.write_bytes(bytes(range(256)) * 16)
    return path


def _several_bags(tmp_path):
    _good_bag(tmp_path / 'one')
    folder = tmp_path / 'several'
    folder.mkdir()
    shutil.copyfile(tmp_path / 'one' / 'one_0.mcap', folder / 'left.mcap')
    shutil.copyfile(tmp_path / 'one' / 'one_0.mcap', folder / 'right.mcap')
    return folder


def _empty_folder(tmp_path):
    (tmp_path / 'empty').mkdir()
    return tmp_path / 'empty'


def _set(key, value):
    def edit(info):
        info['files'][0][key] = value
    return edit


def _drop(key):
    def edit(info):
        del info['files'][0][key]
    return edit


def _rename_file(info):
    info['files'][0]['path'] = info['relative_file_paths'][0] = 'gone_0.mcap'


# Bad metadata beside intact storage: every command but ``check`` refuses the bag.
BAD_METADATA = {
    'not UTF-8': (lambda tmp: _metadata_bytes(tmp, b'version: 8\n\x00\xff\n'),
                  'metadata.yaml: not UTF-8 text (byte 0xff at offset 12)'),
    'not YAML': (lambda tmp: _metadata_bytes(tmp, b'a: [b\n  c: d: e\n'),
                 "metadata.yaml: not YAML: expected ',' or ']', but got ':' (line 2, column 4)"),
    'string starting_time': (
        lambda tmp: _edited_metadata(tmp, _set('starting_time', 'soon')),
        "rosbag2_bagfile_information.files[0].starting_time must be a mapping, got 'soon'"),
    'starting_time not a number': (
        lambda tmp: _edited_metadata(tmp, _set('starting_time', {'nanoseconds_since_epoch': 'x'})),
        'files[0].starting_time.nanoseconds_since_epoch must be an integer, got'),
    'starting_time missing': (
        lambda tmp: _edited_metadata(tmp, _drop('starting_time')),
        'rosbag2_bagfile_information.files[0].starting_time is missing'),
    'names a missing file': (
        lambda tmp: _edited_metadata(tmp, _rename_file),
        'metadata.yaml: lists gone_0.mcap, not in'),
}
# No bag at all: every command refuses it.
NO_BAG = {
    'random bytes .mcap': (lambda tmp: _random_file(tmp, 'noise.mcap'),
                           'noise.mcap: not an MCAP file'),
    'random bytes .db3': (lambda tmp: _random_file(tmp, 'noise.db3'),
                          'noise.db3: not an sqlite3 database'),
    'missing path': (lambda tmp: tmp / 'nowhere', 'nowhere does not exist'),
    'empty folder': (_empty_folder, 'empty holds no .mcap or .db3 storage file'),
    'several bags': (_several_bags, 'several holds 2 separate bags (left.mcap; right.mcap)'),
}


@pytest.fixture(scope='module')
def checkpoint(tmp_path_factory):
    return write_checkpoint(tmp_path_factory.mktemp('weights') / 'w.safetensors', 'errors')


def _commands(bag, out, checkpoint):
    return {
        'info': ['info', str(bag)],
        'check': ['check', str(bag)],
        'check --repair': ['check', str(bag), '--repair', str(out)],
        'replay': ['replay', str(bag), '--wait-for-subscribers', '0'],
        'evaluate': ['evaluate', str(bag), '--checkpoint', str(checkpoint)],
        'convert': ['convert', str(bag), str(out)],
    }


def _one_line_error(capsys, argv, expected):
    code = macn_bag(argv)
    captured = capsys.readouterr()
    lines = (captured.out + captured.err).splitlines()
    assert code == 2 and len(lines) == 1, lines
    assert expected in lines[0] and 'Traceback' not in lines[0]
    return lines[0]


COMMANDS = ('info', 'check', 'check --repair', 'replay', 'evaluate', 'convert')


@pytest.mark.parametrize('command', COMMANDS)
@pytest.mark.parametrize('case', sorted(NO_BAG))
def test_no_bag_is_one_line_exit_2_and_nothing_written(
        tmp_path, capsys, checkpoint, case, command):
    make, expected = NO_BAG[case]
    bag = make(tmp_path)
    out = tmp_path / 'out'
    line = _one_line_error(capsys, _commands(bag, out, checkpoint)[command], expected)
    assert line.startswith(f'macn_bag {command.split()[0]}: ')
    assert not out.exists()


@pytest.mark.parametrize('command', [c for c in COMMANDS if not c.startswith('check')])
@pytest.mark.parametrize('case', sorted(BAD_METADATA))
def test_bad_metadata_is_one_line_exit_2_and_nothing_written(
        tmp_path, capsys, checkpoint, case, command):
    make, expected = BAD_METADATA[case]
    bag = make(tmp_path)
    out = tmp_path / 'out'
    line = _one_line_error(capsys, _commands(bag, out, checkpoint)[command], expected)
    assert str(bag / 'metadata.yaml') in line
    assert not out.exists()


@pytest.mark.parametrize('case', sorted(BAD_METADATA))
def test_check_reports_bad_metadata_and_repair_rebuilds_it_from_the_storage(
        tmp_path, capsys, case):
    make, expected = BAD_METADATA[case]
    bag = make(tmp_path)
    assert macn_bag(['check', str(bag)]) == 1
    report = capsys.readouterr().out
    assert expected in report and f'macn_bag check {bag} --repair OUT' in report
    assert macn_bag(['check', str(bag), '--repair', str(tmp_path / 'fixed')]) == 1
    fixed = BagReader(tmp_path / 'fixed')
    assert fixed.metadata is not None and fixed.index().all_problems == []
    assert [m.log_time for m in fixed.messages()] == [i * SECOND for i in range(5)]
    assert macn_bag(['check', str(tmp_path / 'fixed')]) == 0


def test_a_folder_of_separate_rosbag2_bags_is_refused_naming_them(shared_dir, capsys):
    folder = shared_dir / 'data' / 'bags' / 'rosbag2_cpp_bags'
    _one_line_error(capsys, ['info', str(folder)],
                    'holds 3 separate bags (only_topics.mcap; topics_and_services.db3; '
                    'topics_and_services.mcap)')


def test_replay_of_a_bag_with_no_playable_topic_is_refused(tmp_path, capsys):
    with BagWriter(tmp_path / 'alien') as writer:
        writer.add_topic(topic_info_for('/alien', 'alien_msgs/msg/Thing', [QosOffer()]),
                         definition='int32 x')
        writer.write('/alien', b'\x00\x01\x00\x00\x07\x00\x00\x00', 0)
    _one_line_error(capsys, ['replay', str(tmp_path / 'alien')],
                    'alien: no topic can be played (/alien: alien_msgs/msg/Thing is not installed')
