"""Weights shipped with the package: sim-trained checkpoints, one per world (see BENCHMARKS.md)."""

from pathlib import Path

WEIGHTS_DIR = Path(__file__).resolve().parent


def default_checkpoint(world: str) -> Path:
    """Locate the shipped checkpoint for ``world`` (circuit, circuit2, levine_world)."""
    return WEIGHTS_DIR / f'{world}.safetensors'
