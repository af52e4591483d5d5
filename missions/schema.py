"""The mission: what the cell should do, under which seed, for how long at most.

A mission file is YAML; every key is validated (unknown keys rejected) and every error names
the file and the key path. Example (the bundled ``default``)::

    name: default
    seed: 7
    world: {physics: {rate_hz: 240}}
    arm: {parts: [block1, block2]}
    agv: {sequence: m_shaped}
"""

from __future__ import annotations

from typing import Optional

from pydantic import Field

from cell.config import WorldConfig
from cell.units import AgvSpec, ArmSpec
from robots.config import Strict

__all__ = ["Mission"]


class Mission(Strict):
    name: str = "unnamed"
    """Shown in the summary and recorded in the log."""
    description: str = ""
    seed: int = Field(0, ge=0)
    """The mission seed: every component's generator is derived from it by name."""
    world: WorldConfig = WorldConfig()
    arm: Optional[ArmSpec] = None
    """The arm's grasp approaches; null for no arm."""
    agv: Optional[AgvSpec] = None
    """The AGV's path; null for no AGV."""
    max_duration_s: float = Field(300.0, gt=0)
    """Simulated time after which the run stops even if a unit is not done (s)."""
