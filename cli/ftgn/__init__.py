"""``ftgn``: train, evaluate, export and ablate FTGN on ftgn-prep caches."""

from __future__ import annotations

from ftgn.cli.ftgn.openmp import apply_thread_defaults

apply_thread_defaults()  # before any command module imports torch (cli/ftgn/openmp.py says why)

from ftgn.cli.common import add_commands, make_app  # noqa: E402
from ftgn.cli.ftgn import (  # noqa: E402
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
