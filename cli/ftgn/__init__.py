"""``ftgn``: train, evaluate, export and ablate FTGN on ftgn-prep caches.

Nothing runs at import: each command's module (and torch with it) is imported when the command
runs, after :func:`~ftgn.cli.ftgn.openmp.apply_thread_defaults` has chosen the OpenMP settings
(they must be set before torch loads); ``ftgn --help`` and ``ftgn --version`` import neither.
"""

from __future__ import annotations

from ftgn.cli.app import LazyCommand, make_app
from ftgn.cli.ftgn.openmp import apply_thread_defaults


def _command(module: str, function: str, summary: str) -> LazyCommand:
    return LazyCommand(f"ftgn.cli.ftgn.{module}", function, summary, apply_thread_defaults)


COMMANDS = {
    "train": _command("train", "train", "Train FTGN (or a Table 1 variant) on a cache split."),
    "eval": _command("evaluate", "eval_command", "Score a checkpoint with minADE/minFDE/MR/brier-minFDE."),
    "predict": _command("predict", "predict_command", "Write the benchmark submission file for a split (AV1 h5 or AV2 parquet)."),
    "render": _command("render", "render_command", "Draw one scene with the K predicted trajectories."),
    "explore": _command("explore", "explore_command", "Write one scene with the K predicted trajectories as a self-contained HTML page to play in a browser."),
    "ablate": _command("ablate", "ablate", "Train each Table 1 row with the same recipe and seeds, score it on val, print the table."),
    "info": _command("info", "info", "Print the parameter count per module and per Table 1 row."),
    "import-official": _command("import_official", "import_official", "Convert official FTGN weights to an ftgn checkpoint."),
    "repro": _command("repro", "repro_command", "Re-run the first steps of RUN from its own config and cache."),
    "plot": _command("plot", "plot_command", "Training losses per step and every validation's minADE/minFDE/MR."),
    "runs": _command("runs", "runs_command", "List the runs under FOLDER."),
}  # fmt: skip
"""Each command, where it lives and the line ``ftgn --help`` lists (the first sentence of its
docstring; a test holds them equal)."""

app = make_app(
    "ftgn", "Train, evaluate, export and ablate FTGN on ftgn-prep shard caches.", lazy=COMMANDS
)


def main() -> None:
    app()
