"""``make gpu-check`` where there is no GPU: one clear line, exit 0, nothing written."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.skipif(torch.cuda.is_available(), reason="a GPU is here: make gpu-check runs")
def test_gpu_check_skips_without_a_gpu(tmp_path: Path) -> None:
    out = tmp_path / "gpu_check.json"
    res = subprocess.run([sys.executable, "-m", "bench.gpu_check", "--out", str(out)],
                         cwd=ROOT, capture_output=True, text=True, timeout=300)  # fmt: skip
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    assert len(lines) == 1, res.stdout
    assert lines[0].startswith("gpu-check: skipped, no CUDA GPU here")
    assert "torch.cuda.is_available() is False" in lines[0]
    assert not out.exists()
