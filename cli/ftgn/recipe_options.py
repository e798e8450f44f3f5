"""The recipe options that ``ftgn train`` and ``ftgn ablate`` share, declared once: each is an
``Annotated`` type whose default shows what it falls back to (``TrainConfig``'s or
``ModelConfig``'s value, after the ``--config`` file)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ftgn.modeling.model import ModelConfig
from ftgn.modeling.train_config import TrainConfig

TC, MC = TrainConfig(), ModelConfig()
"""What an option falls back to (after the --config file): its defaults show in --help."""

ConfigFile = Annotated[
    Path | None,
    typer.Option(
        "--config",
        help='JSON {"model": {...}, "train": {...}}; the options given override it.',
        show_default="none",
    ),
]
Epochs = Annotated[
    int | None,
    typer.Option("--epochs", min=1, help="Epochs (of each run).", show_default=str(TC.epochs)),
]
BatchSize = Annotated[
    int | None,
    typer.Option("--batch-size", min=1, help="Global batch (scenes).",
                 show_default=str(TC.batch_size)),
]  # fmt: skip
Hidden = Annotated[
    int | None, typer.Option("--hidden", min=1, help="Model width H.", show_default=str(MC.hidden))
]
Workers = Annotated[
    int | None,
    typer.Option("--workers", min=0, help="DataLoader worker processes; 0 = in this process.",
                 show_default=str(TC.num_workers)),
]  # fmt: skip
MaxMinutes = Annotated[
    float | None,
    typer.Option("--max-minutes", min=0.0, help="Stop (resumably) after this long (each run).",
                 show_default="no limit"),
]  # fmt: skip
MaxSteps = Annotated[
    int | None,
    typer.Option("--max-steps", min=1,
                 help="Stop (resumably) after this many steps in all (each run).",
                 show_default="no limit"),
]  # fmt: skip
ValMaxScenes = Annotated[
    int | None,
    typer.Option("--val-max-scenes", min=1, help="Validate and score on the first N scenes only.",
                 show_default="all"),
]  # fmt: skip
