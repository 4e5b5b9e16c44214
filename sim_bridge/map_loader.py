"""
ROS map_server maps (YAML + PGM/PNG/BMP) -> occupancy grids -> a few wall boxes.

The YAML keys and their meaning follow map_server (nav2_map_server ``map_io``):

* ``image`` (path relative to the YAML), ``resolution`` (m/cell), ``origin`` ``[x, y, yaw]``: the
  pose of the lower-left pixel's outer corner in the world frame, rotated by ``yaw``;
* ``mode``: ``trinary`` (default), ``scale`` or ``raw``;
* ``negate`` (0/1), ``occupied_thresh`` and ``free_thresh`` in [0, 1].

A pixel's shade is the mean of its colour channels; its occupancy probability is
``p = (255 - shade) / 255`` (``shade / 255`` when negated). ``trinary``: ``p > occupied_thresh``
-> 100, ``p < free_thresh`` -> 0, else unknown (-1). ``scale``: same ends, in between
``99 * (p - free) / (occupied - free)``; a pixel with alpha < 255 is unknown. ``raw``: the pixel
value is the occupancy (0..100), anything above 100 unknown; ``negate`` does not apply.

Cells with occupancy ``>= 100 * occupied_thresh`` become walls (unknown cells too when asked), so
in trinary mode exactly the occupied cells do. Occupied cells are merged into axis-aligned (in the
map frame) rectangles: horizontal runs per row, then equal runs stacked over consecutive rows,
which turns a typical floor plan of 10^5 occupied cells into a few thousand boxes.

Two optional keys that map_server ignores give a map world its task: ``start: [x, y, yaw]`` and
``goal: [x, y, radius]``.
"""

from dataclasses import dataclass
import math
from pathlib import Path
from typing import List, Optional, Tuple

from macn_nav.params_files import read_yaml
import numpy as np
from PIL import Image, UnidentifiedImageError
from sim_bridge.geometry import Box, SimError

UNKNOWN = -1
MODES = ('trinary', 'scale', 'raw')
UNIT_SQUARE = np.array([[0, 0], [1, 0], [1, 1], [0, 1]])


@dataclass(frozen=True)
class MapInfo:
    """The map_server metadata of one map."""

    image: Path
    """Absolute path of the image file."""

    resolution: float
    """Cell size in metres."""

    origin: Tuple[float, float, float]
    """``(x, y, yaw)`` of the lower-left corner of the image in the world frame."""

    mode: str = 'trinary'
    """``trinary``, ``scale`` or ``raw``."""

    negate: bool = False
    """Whether white means occupied."""

    occupied_thresh: float = 0.65
    """Occupancy probability above which a cell is occupied."""

    free_thresh: float = 0.196
    """Occupancy probability below which a cell is free."""

    start: Optional[Tuple[float, float, float]] = None
    """Optional ``(x, y, yaw)`` start pose from the YAML's ``start`` key."""

    goal: Optional[Tuple[float, float, float]] = None
    """Optional ``(x, y, radius)`` goal disc from the YAML's ``goal`` key."""


def _numbers(name, value, count):
    try:
        numbers = tuple(float(item) for item in value)
    except (TypeError, ValueError) as error:
        raise SimError(f'map key {name!r} must be a list of {count} numbers, got {value!r}') \
            from error
    if len(numbers) != count or not all(math.isfinite(item) for item in numbers):
        raise SimError(f'map key {name!r} must be {count} finite numbers, got {value!r}')
    return numbers


def read_map_yaml(path) -> MapInfo:
    """Parse a map_server YAML file; anything missing or malformed raises :class:`SimError`."""
    path = Path(path)
    data = read_yaml(path, SimError, 'map YAML')
    if not isinstance(data, dict):
        raise SimError(f'map YAML {path} must be a mapping')
    for key in ('image', 'resolution', 'origin'):
        if key not in data:
            raise SimError(f'map YAML {path} lacks the key {key!r}')
    mode = str(data.get('mode', 'trinary')).lower()
    if mode not in MODES:
        raise SimError(f'map mode must be one of {MODES}, got {mode!r}')
    try:
        resolution = float(data['resolution'])
        occupied = float(data.get('occupied_thresh', 0.65))
        free = float(data.get('free_thresh', 0.196))
        negate = bool(int(data.get('negate', 0)))
    except (TypeError, ValueError) as error:
        raise SimError(f'map YAML {path}: resolution, thresholds and negate must be numbers') \
            from error
    if not (math.isfinite(resolution) and resolution > 0.0):
        raise SimError(f'map resolution must be > 0, got {resolution}')
    if not 0.0 <= free <= occupied <= 1.0:
        raise SimError(f'need 0 <= free_thresh <= occupied_thresh <= 1, got {free}, {occupied}')
    image = (path.parent / str(data['image'])).resolve()
    return MapInfo(image=image, resolution=resolution,
                   origin=_numbers('origin', data['origin'], 3),
                   mode=mode, negate=negate, occupied_thresh=occupied, free_thresh=free,
                   start=_numbers('start', data['start'], 3) if 'start' in data else None,
                   goal=_numbers('goal', data['goal'], 3) if 'goal' in data else None)


def occupancy_grid(info: MapInfo) -> np.ndarray:
    """
    Occupancy in percent per cell (``-1`` unknown), int8, shape ``(rows, cols)``.

    Row 0 is the *bottom* row of the image (the row at the map origin), as in
    ``nav_msgs/OccupancyGrid``.
    """
    try:
        with Image.open(info.image) as image:
            image.load()
            has_alpha = image.mode in ('RGBA', 'LA', 'PA') or 'transparency' in image.info
            rgba = np.asarray(image.convert('RGBA'), dtype=np.float64)
            if info.mode == 'raw':
                # Grey levels as stored; colour or palette images as their luminance.
                raw = np.asarray(image if image.mode in ('L', 'I', 'I;16') else
                                 image.convert('L'), dtype=np.int64)
    except (OSError, UnidentifiedImageError) as error:
        raise SimError(f'cannot read map image {info.image}: {error}') from error
    if info.mode == 'raw':
        grid = np.where((raw >= 0) & (raw <= 100), raw, UNKNOWN)
    else:
        # Channels averaged, as map_server does for colour images; alpha is not part of the shade.
        shade = rgba[..., :3].mean(axis=2)
        occupancy = shade / 255.0 if info.negate else (255.0 - shade) / 255.0
        grid = np.full(shade.shape, UNKNOWN, dtype=np.int64)
        grid[occupancy > info.occupied_thresh] = 100
        grid[occupancy < info.free_thresh] = 0
        if info.mode == 'scale':
            between = (occupancy >= info.free_thresh) & (occupancy <= info.occupied_thresh)
            span = max(info.occupied_thresh - info.free_thresh, 1e-12)
            grid[between] = np.rint(99.0 * (occupancy[between] - info.free_thresh) / span)
            if has_alpha:
                grid[rgba[..., 3] < 255.0] = UNKNOWN
    return np.ascontiguousarray(grid[::-1]).astype(np.int8)


def obstacle_mask(grid: np.ndarray, info: MapInfo, unknown_is_obstacle: bool = False):
    """Boolean ``(rows, cols)``: the cells that become walls."""
    mask = grid.astype(np.int64) >= 100.0 * info.occupied_thresh
    if unknown_is_obstacle:
        mask |= grid == UNKNOWN
    return mask


def merge_cells(mask: np.ndarray) -> List[Tuple[int, int, int, int]]:
    """
    Cover the true cells of ``mask`` exactly with ``(row, col, rows, cols)`` rectangles.

    Each row is split into maximal runs; a run extends the rectangle above it when that rectangle
    has exactly the same columns, so a straight wall of any thickness is one rectangle.
    """
    mask = np.asarray(mask, dtype=bool)
    rectangles = []
    open_runs = {}  # (col_start, col_end) -> index into rectangles, for runs in the previous row
    for row in range(mask.shape[0]):
        padded = np.concatenate(([False], mask[row], [False]))
        edges = np.flatnonzero(padded[1:] != padded[:-1])
        runs = list(zip(edges[0::2], edges[1::2]))
        still_open = {}
        for start, end in runs:
            key = (int(start), int(end))
            if key in open_runs:
                index = open_runs[key]
                row0, col0, rows, cols = rectangles[index]
                rectangles[index] = (row0, col0, rows + 1, cols)
            else:
                index = len(rectangles)
                rectangles.append((row, key[0], 1, key[1] - key[0]))
            still_open[key] = index
        open_runs = still_open
    return rectangles


def cells_to_boxes(rectangles, info: MapInfo) -> List[Box]:
    """World-frame boxes of merged cell rectangles (rotated by the origin's yaw)."""
    ox, oy, yaw = info.origin
    cos, sin = math.cos(yaw), math.sin(yaw)
    res = info.resolution
    boxes = []
    for row, col, rows, cols in rectangles:
        local_x, local_y = (col + 0.5 * cols) * res, (row + 0.5 * rows) * res
        boxes.append(Box(ox + cos * local_x - sin * local_y, oy + sin * local_x + cos * local_y,
                         cols * res, rows * res, yaw))
    return boxes


def world_to_cell(info: MapInfo, x: float, y: float) -> Tuple[int, int]:
    """``(row, col)`` of the cell containing world point ``(x, y)`` (row 0 at the origin)."""
    ox, oy, yaw = info.origin
    dx, dy = x - ox, y - oy
    local_x = math.cos(yaw) * dx + math.sin(yaw) * dy
    local_y = -math.sin(yaw) * dx + math.cos(yaw) * dy
    return math.floor(local_y / info.resolution), math.floor(local_x / info.resolution)


def cell_centre(info: MapInfo, row: int, col: int) -> Tuple[float, float]:
    """World coordinates of the centre of cell ``(row, col)``."""
    ox, oy, yaw = info.origin
    local_x, local_y = (col + 0.5) * info.resolution, (row + 0.5) * info.resolution
    return (ox + math.cos(yaw) * local_x - math.sin(yaw) * local_y,
            oy + math.sin(yaw) * local_x + math.cos(yaw) * local_y)


def _to_cells(info: MapInfo, points) -> np.ndarray:
    """World points ``(N, 2)`` in map cell units ``(col, row)``, fractional (0 at the origin)."""
    ox, oy, yaw = info.origin
    cos, sin = math.cos(yaw), math.sin(yaw)
    offsets = np.asarray(points, dtype=np.float64) - (ox, oy)
    return offsets @ np.array([[cos, -sin], [sin, cos]]) / info.resolution


def map_corners(info: MapInfo, shape) -> np.ndarray:
    """World corners ``(4, 2)`` of the area of a map of ``shape`` ``(rows, cols)``."""
    rows, cols = shape
    ox, oy, yaw = info.origin
    cos, sin = math.cos(yaw), math.sin(yaw)
    local = np.array([[0, 0], [cols, 0], [cols, rows], [0, rows]]) * info.resolution
    return local @ np.array([[cos, sin], [-sin, cos]]) + (ox, oy)


def footprint_cells(info: MapInfo, shape, corners):
    """
    Cells under a convex footprint given by its world ``corners`` ``(K, 2)`` in order.

    Returns ``(within, rows, cols)``: whether the footprint lies within the area of a map of
    ``shape`` ``(rows, cols)``, and the indices of the cells it overlaps (touching is not
    overlapping).
    """
    polygon = _to_cells(info, corners)
    low, high = polygon.min(axis=0), polygon.max(axis=0)
    within = bool((low >= 0.0).all() and high[0] <= shape[1] and high[1] <= shape[0])
    cols, rows = (grid.ravel() for grid in np.meshgrid(
        np.arange(max(math.floor(low[0]), 0), min(math.ceil(high[0]), shape[1])),
        np.arange(max(math.floor(low[1]), 0), min(math.ceil(high[1]), shape[0]))))
    squares = np.stack([cols, rows], axis=1)[:, None, :] + UNIT_SQUARE
    # Separating axes: the cell sides (the index ranges above) and the footprint's edge normals.
    edges = np.roll(polygon, -1, axis=0) - polygon
    overlap = np.ones(cols.size, dtype=bool)
    for normal in np.stack([-edges[:, 1], edges[:, 0]], axis=1):
        cell, footprint = squares @ normal, polygon @ normal
        overlap &= (cell.max(axis=1) > footprint.min()) & (cell.min(axis=1) < footprint.max())
    return within, rows[overlap], cols[overlap]


def clear_of(mask: np.ndarray, info: MapInfo, points, clearance: float) -> np.ndarray:
    """
    ``(N,)`` bool: world ``points`` on a map cell farther than ``clearance`` from any true cell.

    Distances are from the centre of the point's cell to the nearest edge of each ``mask`` cell;
    points off the map are never clear.
    """
    cells = np.floor(_to_cells(info, points)).astype(np.int64)
    cols, rows = cells[:, 0], cells[:, 1]
    clear = (rows >= 0) & (rows < mask.shape[0]) & (cols >= 0) & (cols < mask.shape[1])
    reach = clearance / info.resolution
    span = math.ceil(reach + 0.5)
    for row_step in range(-span, span + 1):
        for col_step in range(-span, span + 1):
            if math.hypot(max(abs(row_step) - 0.5, 0.0), max(abs(col_step) - 0.5, 0.0)) > reach:
                continue
            row, col = rows + row_step, cols + col_step
            on_map = clear & (row >= 0) & (row < mask.shape[0]) & (col >= 0) & \
                (col < mask.shape[1])
            clear[on_map] &= ~mask[row[on_map], col[on_map]]
    return clear


def map_boxes(path, unknown_is_obstacle: bool = False) -> Tuple[MapInfo, np.ndarray, List[Box]]:
    """Read a map YAML and return its metadata, its occupancy grid and its wall boxes."""
    info = read_map_yaml(path)
    grid = occupancy_grid(info)
    boxes = cells_to_boxes(merge_cells(obstacle_mask(grid, info, unknown_is_obstacle)), info)
    if not boxes:
        raise SimError(f'map {path} has no occupied cells: nothing to collide with')
    return info, grid, boxes
