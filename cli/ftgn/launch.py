"""``ftgn train --nproc N``: re-run the same command under ``torch.distributed.run`` (torchrun).

The relaunched command is ``python -m torch.distributed.run --standalone --nproc-per-node N
-m ftgn.cli.ftgn <the same arguments without --nproc>``; torchrun starts N ranks on this machine
and sets the environment that :func:`ftgn.modeling.distributed.setup_distributed` reads. For several
machines, call torchrun yourself (README, "Scaling out").
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Sequence


def under_torchrun() -> bool:
    return "LOCAL_RANK" in os.environ


def launched_rank() -> int:
    """This process's global rank as torchrun set it (0 when torchrun did not start it)."""
    return int(os.environ.get("RANK", "0"))


def local_ranks(default: int) -> int:
    """How many ranks torchrun started when it started them all on this machine (a relaunch by
    ``--nproc``, whose argv has lost the option), else ``default``."""
    if under_torchrun() and os.environ.get("WORLD_SIZE") == os.environ.get("LOCAL_WORLD_SIZE"):
        return int(os.environ.get("LOCAL_WORLD_SIZE", default))
    return default


def without_option(argv: Sequence[str], name: str) -> list[str]:
    """``argv`` without ``name VALUE`` and ``name=VALUE``."""
    out, skip = [], False
    for arg in argv:
        if skip:
            skip = False
        elif arg == name:
            skip = True
        elif not arg.startswith(f"{name}="):
            out.append(arg)
    return out


def torchrun_command(nproc: int, argv: Sequence[str]) -> list[str]:
    return [sys.executable, "-m", "torch.distributed.run", "--standalone",
            f"--nproc-per-node={nproc}", "-m", "ftgn.cli.ftgn",
            *without_option(argv, "--nproc")]  # fmt: skip


def relaunch(nproc: int, argv: Sequence[str] | None = None) -> int:
    """Run this command again on ``nproc`` local ranks; torchrun's exit code."""
    args = sys.argv[1:] if argv is None else argv
    return subprocess.call(torchrun_command(nproc, args))
