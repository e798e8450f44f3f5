"""``python -m ftgn.cli.ftgn``: the ``ftgn`` command, for launchers that take a module
(``torchrun --nproc-per-node N -m ftgn.cli.ftgn train ...``)."""

from ftgn.cli.ftgn import main

if __name__ == "__main__":
    main()
