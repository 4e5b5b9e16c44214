"""Top-down pictures: the world, its goal, the start and a trajectory, as a PIL image or PNG."""

import math
from pathlib import Path

from macn_nav.goal import CircleRegion
import numpy as np
from PIL import Image, ImageDraw

from sim_bridge.geometry import bounds
from sim_bridge.worlds import WorldSpec

WALL, BLOCKER, GOAL, START, PATH = (60, 60, 60), (150, 90, 40), (40, 170, 60), (40, 90, 220), \
    (220, 40, 40)


def draw_world(world: WorldSpec, trajectory=(), blocker: bool = True,
               max_pixels: int = 800, margin: float = 0.3) -> Image.Image:
    """
    RGB image of ``world`` at most ``max_pixels`` wide or tall, y pointing up.

    ``trajectory``: sequence of poses (x, y[, yaw]) drawn as a red line; ``blocker``: draw the
    optional obstacles (circuit2's bookshelf) as present.
    """
    x_min, y_min, x_max, y_max = bounds(world.walls + world.blocker)
    x_min, y_min, x_max, y_max = x_min - margin, y_min - margin, x_max + margin, y_max + margin
    scale = max_pixels / max(x_max - x_min, y_max - y_min)
    size = (max(1, round((x_max - x_min) * scale)), max(1, round((y_max - y_min) * scale)))
    image = Image.new('RGB', size, (255, 255, 255))
    pen = ImageDraw.Draw(image)

    def pixel(x, y):
        return (x - x_min) * scale, (y_max - y) * scale

    for boxes, colour in ((world.walls, WALL), (world.blocker if blocker else (), BLOCKER)):
        for box in boxes:
            pen.polygon([pixel(x, y) for x, y in box.corners()], fill=colour)
    goal = world.goal
    if isinstance(goal, CircleRegion):
        (left, top), (right, bottom) = pixel(goal.x - goal.radius, goal.y + goal.radius), \
            pixel(goal.x + goal.radius, goal.y - goal.radius)
        pen.ellipse([left, top, right, bottom], outline=GOAL, width=3)
        pen.ellipse([left + (right - left) / 3, top + (bottom - top) / 3,
                     right - (right - left) / 3, bottom - (bottom - top) / 3], fill=GOAL)
    else:
        (left, top), (right, bottom) = pixel(goal.x_min, goal.y_max), pixel(goal.x_max, goal.y_min)
        pen.rectangle([left, top, right, bottom], outline=GOAL, width=3)
    x, y, yaw = world.start
    tip = pixel(x + 0.35 * math.cos(yaw), y + 0.35 * math.sin(yaw))
    pen.line([pixel(x, y), tip], fill=START, width=3)
    radius = 0.12 * scale
    cx, cy = pixel(x, y)
    pen.ellipse([cx - radius, cy - radius, cx + radius, cy + radius], fill=START)
    points = [pixel(float(pose[0]), float(pose[1])) for pose in trajectory]
    if len(points) > 1:
        pen.line(points, fill=PATH, width=2)
    return image


def save_png(path, world: WorldSpec, trajectory=(), blocker: bool = True, **options) -> Path:
    """Draw as :func:`draw_world` and save a palette PNG (small files); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    image = draw_world(world, trajectory, blocker, **options)
    image.quantize(colors=16).save(path, optimize=True)
    return path


def as_array(image: Image.Image) -> np.ndarray:
    """``(H, W, 3)`` uint8 copy of an RGB image."""
    return np.array(image, dtype=np.uint8)
