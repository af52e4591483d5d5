"""``celltwin dataset ...``: generating training data in the twin and comparing it with real data.

The sub-commands live beside their generators and register themselves on :data:`dataset_app`.
"""

from __future__ import annotations

import typer

__all__ = ["dataset_app"]

dataset_app = typer.Typer(no_args_is_help=True, rich_markup_mode=None, help="Generate training datasets in the twin; compare them with real data.")
