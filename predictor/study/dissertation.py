"""The figures the dissertation reports for its neural-network study, as far as celltwin holds
them. Where no per-cell number is held, there is none here: the report says so."""

from __future__ import annotations

__all__ = [
    "ALGORITHMS",
    "ALGORITHM_LABELS",
    "ARCHITECTURES",
    "BEST_RATE",
    "BPNET_OVERALL_RATE",
    "ELMAN_ARCHITECTURES",
    "ELMAN_BEST_MSE",
    "MEAN_RATE",
]

ARCHITECTURES: tuple[tuple[int, ...], ...] = (
    (1,), (2,), (3,), (5,), (8,), (10,),
    (1, 1), (2, 2), (3, 2), (5, 2), (8, 4), (10, 4),
    (2, 2, 2), (3, 2, 2), (4, 3, 2), (5, 3, 2), (8, 3, 2), (8, 4, 2),
    (3, 3, 3, 3), (4, 3, 3, 3), (5, 4, 3, 3), (8, 5, 4, 3), (10, 8, 4, 3), (10, 8, 5, 4),
)
"""The 24 hidden-layer lists of Tables 7–10."""

ALGORITHMS: tuple[str, ...] = ("lm", "br", "rp", "scg", "bfg", "gdx")
"""The six MATLAB training functions of Tables 7–10, by trainer name."""

ALGORITHM_LABELS = {"lm": "LM", "br": "BR", "rp": "RP", "scg": "SCG", "bfg": "BFG", "gdx": "GDX",
                    "bpnet": "BPnet", "elman": "Elman"}

MEAN_RATE: dict[str, float] = {"lm": 68.95, "br": 74.14, "rp": 70.37, "scg": 66.52, "bfg": 58.59, "gdx": 62.02}
"""Table 10: prediction rate (%) averaged over the 24 architectures, per algorithm."""

BEST_RATE = ("br", (10, 8, 5, 4), 95.45)
"""Table 10's best cell: algorithm, architecture, prediction rate (%)."""

BPNET_OVERALL_RATE = 70.83
"""Table 11: the BPnet tool's overall prediction rate (%)."""

ELMAN_ARCHITECTURES: tuple[tuple[int, ...], ...] = ((1,), (2,), (3,), (5,), (8,), (10,))
"""Single hidden layers tried for the Elman network (the dissertation names only the best, [10])."""

ELMAN_BEST_MSE = ((10,), 0.0539)
"""The Elman network's best test MSE and its architecture."""
