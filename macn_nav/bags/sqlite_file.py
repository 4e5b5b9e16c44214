"""One rosbag2 sqlite3 ``.db3`` storage file, read without ever writing beside it."""

from pathlib import Path
import shutil
import sqlite3
import tempfile
from typing import Iterator, Optional, Tuple

from macn_nav.bags.format import BagError
from macn_nav.bags.metadata import TopicInfo
from macn_nav.bags.records import BagMessage, FileScan


class Sqlite3File:
    """Read-only reader of a rosbag2 sqlite3 ``.db3`` file that never writes beside it."""

    def __init__(self, path: Path):
        self.path = path

    def _connect(self) -> Tuple[sqlite3.Connection, Optional[tempfile.TemporaryDirectory]]:
        beside = [Path(f'{self.path}{suffix}') for suffix in ('-wal', '-shm', '-journal')]
        if not any(p.exists() for p in beside):
            # immutable=1: no locking, no -wal/-shm files, nothing written anywhere.
            uri = f'file:{self.path.resolve().as_posix()}?immutable=1'
            return sqlite3.connect(uri, uri=True), None
        # Pending WAL content must be applied, which writes: do that on a private copy.
        scratch = tempfile.TemporaryDirectory(prefix='macn_bag_db3_')
        copy = Path(scratch.name) / self.path.name
        shutil.copyfile(self.path, copy)
        for extra in beside:
            if extra.exists():
                shutil.copyfile(extra, Path(scratch.name) / extra.name)
        return sqlite3.connect(copy), scratch

    def read(self, scan: FileScan, want_data: bool, topics=None) -> Iterator[BagMessage]:
        """One pass over the messages table in timestamp order; fills ``scan``."""
        scan.storage_identifier = 'sqlite3'
        try:
            connection, scratch = self._connect()
        except sqlite3.Error as error:
            raise BagError(f'{self.path}: cannot open sqlite3 bag: {error}') from error
        try:
            try:
                tables = {row[0] for row in connection.execute(
                    "SELECT name FROM sqlite_master WHERE type = 'table'")}
            except sqlite3.DatabaseError as error:
                raise BagError(f'{self.path}: not an sqlite3 database ({error})') from None
            if not {'topics', 'messages'} <= tables:
                raise BagError(f'{self.path}: not a rosbag2 sqlite3 bag (tables {sorted(tables)})')
            columns = {row[1] for row in connection.execute('PRAGMA table_info(topics)')}
            hash_column = ('type_description_hash' if 'type_description_hash' in columns
                           else "''")
            qos_column = 'offered_qos_profiles' if 'offered_qos_profiles' in columns else "''"
            topic_names = {}
            for topic_id, name, type_name, fmt, qos, type_hash in connection.execute(
                    f'SELECT id, name, type, serialization_format, {qos_column}, {hash_column} '
                    'FROM topics ORDER BY id'):
                topic_names[topic_id] = name
                scan.topics[name] = TopicInfo(name, type_name, qos or '', type_hash or '', fmt)
                scan.counts[name] = 0
            if 'message_definitions' in tables:
                for type_name, encoding, text in connection.execute(
                        'SELECT topic_type, encoding, encoded_message_definition '
                        'FROM message_definitions'):
                    scan.definitions[type_name] = (encoding, text)
            cursor = connection.execute(
                'SELECT topic_id, timestamp, data FROM messages ORDER BY timestamp, id')
            for topic_id, timestamp, data in cursor:
                topic = topic_names.get(topic_id)
                if topic is None:
                    scan.problems.append(f'{self.path.name}: message on unknown topic id '
                                         f'{topic_id} skipped')
                    continue
                scan.add(topic, timestamp)
                if want_data and (topics is None or topic in topics):
                    yield BagMessage(topic, timestamp, timestamp, bytes(data))
        except sqlite3.DatabaseError as error:
            scan.complete = False
            scan.problems.append(f'{self.path.name}: sqlite3 error, rest unreadable ({error})')
        finally:
            connection.close()
            if scratch is not None:
                scratch.cleanup()
