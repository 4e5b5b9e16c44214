"""
The one atomic file replacement of the package (checkpoints, the learner's files).

:func:`write_atomically` writes a temporary file in the target's directory, flushes and fsyncs
it, renames it over the target (atomic on POSIX) and fsyncs the directory, so that a reader, or
the file system after a power cut, sees the old file or the new one, never half of one. The
new file gets the permissions of any newly created file (``0o666`` less the umask).
"""

import os
from pathlib import Path
import tempfile
from typing import BinaryIO, Callable, Union

_UMASK = os.umask(0o022)
os.umask(_UMASK)  # read once at import: changing it later would race with other threads

Content = Union[bytes, str, Callable[[BinaryIO], None]]
"""Bytes, text (written as UTF-8), or a function that writes to the binary file it is given."""


def write_atomically(path, content: Content) -> Path:
    """
    Replace ``path`` by ``content`` atomically and durably; returns the path.

    On an ``OSError`` (or anything a writing function raises) the temporary file is removed and
    the target is left as it was.
    """
    target = Path(path)
    handle = tempfile.NamedTemporaryFile(dir=target.parent, prefix=f'.{target.name}.',
                                         suffix='.tmp', delete=False)
    try:
        with handle:
            if callable(content):
                content(handle)
            else:
                handle.write(content.encode() if isinstance(content, str) else content)
            handle.flush()
            # NamedTemporaryFile is private (0600); the result is as readable as any new file.
            os.fchmod(handle.fileno(), 0o666 & ~_UMASK)
            os.fsync(handle.fileno())
        os.replace(handle.name, target)
    except BaseException:
        Path(handle.name).unlink(missing_ok=True)
        raise
    directory = os.open(target.parent, os.O_RDONLY)
    try:
        os.fsync(directory)  # the rename itself survives a crash only once the folder is synced
    finally:
        os.close(directory)
    return target
