"""Weights shipped with the package: sim-trained checkpoints, one per world (see BENCHMARKS.md)."""

from pathlib import Path

WEIGHTS_DIR = Path(__file__).resolve().parent

SIM_WEIGHTS = {'lab': 'circuit'}
"""Worlds without weights of their own and the world whose weights they start from: the ``lab``
stands in for the paper's real arena, where the robot starts from the circuit-trained weights."""


def default_checkpoint(world: str) -> Path:
    """Locate the shipped checkpoint for ``world`` (lab: circuit's, see :data:`SIM_WEIGHTS`)."""
    return WEIGHTS_DIR / f'{SIM_WEIGHTS.get(world, world)}.safetensors'
