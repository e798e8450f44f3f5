"""``ftgn``: train, evaluate, export and ablate FTGN on ftgn-prep caches."""

from __future__ import annotations

import typer

from ftgn.cli.ftgn import ablate, evaluate, info, predict, render, train

app = typer.Typer(
    name="ftgn",
    help="Train, evaluate, export and ablate FTGN on ftgn-prep shard caches.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
app.command("train")(train.train)
app.command("eval")(evaluate.eval_command)
app.command("predict")(predict.predict_command)
app.command("render")(render.render_command)
app.command("ablate")(ablate.ablate)
app.command("info")(info.info)


def main() -> None:
    app()
