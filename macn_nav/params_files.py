"""The ``params/`` folders: ROS parameter YAML of the nodes and the training presets."""

from pathlib import Path
from typing import List, Type

import yaml

SOURCE_PARAMS_DIR = Path(__file__).resolve().parents[1] / 'params'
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


def read_yaml(path, error: Type[Exception], what: str = ''):
    """
    Parse the YAML file at ``path``; unreadable, not text or not YAML raises ``error``.

    The message is one line naming the file, after ``what`` (e.g. ``'map YAML'``) where given.
    """
    name = f'{what} {path}' if what else str(path)
    try:
        return yaml.safe_load(Path(path).read_text())
    except OSError as problem:
        raise error(f'cannot read {name}: {problem.strerror}') from None
    except UnicodeDecodeError:
        raise error(f'cannot read {name}: not UTF-8 text') from None
    except yaml.YAMLError as problem:
        # one line: YAML's own message spans several (its context and a caret)
        raise error(f'{name} is not valid YAML: {" ".join(str(problem).split())}') from None
