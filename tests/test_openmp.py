"""The ftgn CLI sets its OpenMP defaults before torch loads, and never overrides the user's."""

from __future__ import annotations

import os
import subprocess
import sys

from ftgn.cli.ftgn.openmp import DEFAULTS, apply_thread_defaults

PROBE = (
    "import sys\n"
    "import ftgn.cli.ftgn.openmp as o\n"
    "before = dict(o.DEFAULTS)\n"
    "import ftgn.cli.ftgn, os\n"
    "import torch\n"
    "print(os.environ.get('OMP_WAIT_POLICY'), os.environ.get('KMP_BLOCKTIME'))\n"
)


def _run(env: dict[str, str]) -> str:
    clean = {k: v for k, v in os.environ.items() if k not in DEFAULTS}
    res = subprocess.run([sys.executable, "-c", PROBE], env={**clean, **env},
                         capture_output=True, text=True, check=True)  # fmt: skip
    return res.stdout.strip()


def test_cli_sets_passive_wait_before_torch() -> None:
    assert _run({}) == "PASSIVE 0"


def test_user_settings_win() -> None:
    assert _run({"OMP_WAIT_POLICY": "ACTIVE"}) == "ACTIVE 0"


def test_apply_sets_only_what_is_unset() -> None:
    env = {"KMP_BLOCKTIME": "200"}
    assert apply_thread_defaults(env) == {"OMP_WAIT_POLICY": "PASSIVE"}
    assert env == {"KMP_BLOCKTIME": "200", "OMP_WAIT_POLICY": "PASSIVE"}


def test_defaults_are_set_when_torch_is_first_imported() -> None:
    """OpenMP reads its settings when torch loads it: the entry must set them before that."""
    code = (
        "import os, sys\n"
        "seen = []\n"
        "class Spy:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name == 'torch' and not seen:\n"
        "            seen.append(os.environ.get('OMP_WAIT_POLICY'))\n"
        "sys.meta_path.insert(0, Spy())\n"
        "import ftgn.cli.ftgn\n"
        "print(seen)\n"
    )
    clean = {k: v for k, v in os.environ.items() if k not in DEFAULTS}
    res = subprocess.run([sys.executable, "-c", code], env=clean, capture_output=True, text=True,
                         check=True)  # fmt: skip
    assert res.stdout.strip() == "['PASSIVE']"
