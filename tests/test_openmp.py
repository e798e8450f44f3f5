"""The ftgn CLI picks its OpenMP wait policy before torch loads, by how busy the machine is, and
never overrides the user's."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager

import pytest

from ftgn.cli.ftgn.openmp import PASSIVE, apply_thread_defaults, busy_cores

PROBE = (
    "import ftgn.cli.ftgn, os\n"
    "ftgn.cli.ftgn.COMMANDS['train'].load()\n"  # what running `ftgn train` does first
    "import torch\n"
    "print(os.environ.get('OMP_WAIT_POLICY'), os.environ.get('KMP_BLOCKTIME'))\n"
)
CLEAN = {k: v for k, v in os.environ.items() if k not in (*PASSIVE, "GOMP_SPINCOUNT")}

needs_proc = pytest.mark.skipif(not os.path.exists("/proc/stat"), reason="no /proc/stat here")


@contextmanager
def competitor() -> Iterator[None]:
    """One pure-Python CPU loop running beside the test."""
    loop = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        time.sleep(0.3)
        yield
    finally:
        loop.kill()
        loop.wait()


def _run(code: str, env: dict[str, str]) -> str:
    res = subprocess.run([sys.executable, "-c", code], env={**CLEAN, **env},
                         capture_output=True, text=True, check=True)  # fmt: skip
    return res.stdout.strip()


def test_quiet_machine_keeps_torch_spin_wait() -> None:
    env: dict[str, str] = {}
    assert apply_thread_defaults(env, busy=0.1) == {} and env == {}


def test_busy_machine_gets_a_passive_wait() -> None:
    env = {"KMP_BLOCKTIME": "200"}
    assert apply_thread_defaults(env, busy=1.0) == {"OMP_WAIT_POLICY": "PASSIVE"}
    assert env == {"KMP_BLOCKTIME": "200", "OMP_WAIT_POLICY": "PASSIVE"}


@pytest.mark.parametrize("key", ["OMP_WAIT_POLICY", "GOMP_SPINCOUNT"])
def test_user_settings_win(key: str) -> None:
    env = {key: "ACTIVE" if key == "OMP_WAIT_POLICY" else "1000"}
    assert apply_thread_defaults(env, busy=2.0) == {} and list(env) == [key]


@needs_proc
def test_busy_cores_sees_a_competitor() -> None:
    with competitor():
        assert (busy_cores(0.3) or 0.0) >= 0.5


@needs_proc
def test_cli_chooses_before_torch_loads() -> None:
    """OpenMP reads its settings when torch loads it: a command sets them before its module (and
    torch) loads; importing the CLI alone sets nothing."""
    spy = (
        "import os, sys\n"
        "seen = []\n"
        "class Spy:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name == 'torch' and not seen:\n"
        "            seen.append(os.environ.get('OMP_WAIT_POLICY'))\n"
        "sys.meta_path.insert(0, Spy())\n"
        "import ftgn.cli.ftgn\n"
        "assert 'OMP_WAIT_POLICY' not in os.environ and 'torch' not in sys.modules\n"
        "ftgn.cli.ftgn.COMMANDS['eval'].load()\n"
        "print(seen)\n"
    )
    with competitor():
        assert _run(spy, {}) == "['PASSIVE']"
        assert _run(PROBE, {}) == "PASSIVE 0"
        assert _run(PROBE, {"OMP_WAIT_POLICY": "ACTIVE"}) == "ACTIVE None"
