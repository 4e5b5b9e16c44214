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


def read_yaml(path, error: Type[Exception]):
    """Parse the YAML file at ``path``; unreadable or not YAML raises ``error`` naming it."""
    try:
        return yaml.safe_load(Path(path).read_text())
    except OSError as problem:
        raise error(f'cannot read {path}: {problem.strerror}') from None
    except yaml.YAMLError as problem:
        raise error(f'{path} is not valid YAML: {problem}') from None
