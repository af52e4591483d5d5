"""Model files shipped with the package.

:data:`DEFAULT_GRASP_MODEL` is the grasp classifier every run with an arm uses unless it names
another: a window classifier fitted from twin data only, written by ``celltwin grasp-model``
(:mod:`missions.grasp_model` holds its recipe).
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["DEFAULT_GRASP_MODEL"]

DEFAULT_GRASP_MODEL = Path(__file__).with_name("grasp_twin_forest.npz")
"""The default grasp classifier's model file."""
