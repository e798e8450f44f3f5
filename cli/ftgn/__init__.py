"""``ftgn``: train, evaluate, export and ablate FTGN on ftgn-prep caches."""

from __future__ import annotations

from ftgn.cli.common import add_commands, make_app
from ftgn.cli.ftgn import (
    ablate,
    evaluate,
    import_official,
    info,
    plot,
    predict,
    render,
    repro,
    runs,
    train,
)

app = make_app("ftgn", "Train, evaluate, export and ablate FTGN on ftgn-prep shard caches.")
add_commands(
    app,
    {
        "train": train.train,
        "eval": evaluate.eval_command,
        "predict": predict.predict_command,
        "render": render.render_command,
        "ablate": ablate.ablate,
        "info": info.info,
        "import-official": import_official.import_official,
        "repro": repro.repro_command,
        "plot": plot.plot_command,
        "runs": runs.runs_command,
    },
)


def main() -> None:
    app()
