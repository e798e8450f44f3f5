"""The CPU kernel settings one machine can run under, as environment variables.

The float32 results of a model depend on which kernels sum them: torch's own vectorized ops pick
a kernel set by CPU capability (``ATEN_CPU_CAPABILITY``), MKL's matrix products pick code paths by
vendor and microarchitecture (``MKL_CBWR``), oneDNN by instruction set (``ONEDNN_MAX_CPU_ISA``),
and NumPy its SIMD dispatch (``NPY_DISABLE_CPU_FEATURES``, which reaches scene building). Each
setting below makes this machine sum as another CPU kind would, so one machine can check that a
result does not hang on the CPU kind (the golden tests, ``make demo``'s table). Each variable is
read when its library loads: a setting applies to a new process only.

Not every setting changes something on every machine: on the AMD EPYC (AVX-512) that measured
``tests/data/golden/model_budget.json``, torch's and MKL's settings changed the float32 outputs
of the golden models, while ``ONEDNN_MAX_CPU_ISA`` and NumPy's dispatch changed none (the CPU
model path runs through MKL and torch's own kernels there) and ``aten=avx512`` is the default.
They stay in the list: another torch build or CPU kind may route through them.
"""

from __future__ import annotations

import os
import platform
import subprocess
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

KERNEL_VARIABLES = (
    "ATEN_CPU_CAPABILITY", "MKL_CBWR", "ONEDNN_MAX_CPU_ISA", "NPY_DISABLE_CPU_FEATURES",
)  # fmt: skip
"""Every variable a :class:`KernelSetting` may set (a child process gets the others unset)."""
NUMPY_AVX512_GROUPS = "X86_V4 AVX512_ICL AVX512_SPR"
"""NumPy 2's AVX-512 dispatch groups: disabled, NumPy runs its AVX2 (X86_V3) loops."""


@dataclass(frozen=True)
class KernelSetting:
    """One named setting: the environment variables a process starts with."""

    name: str
    env: dict[str, str] = field(default_factory=dict)


def cpu_flags(cpuinfo: Path = Path("/proc/cpuinfo")) -> frozenset[str]:
    """The CPU's feature flags (empty where ``/proc/cpuinfo`` is not readable: not Linux)."""
    try:
        text = cpuinfo.read_text()
    except OSError:
        return frozenset()
    for line in text.splitlines():
        if line.startswith("flags"):
            return frozenset(line.split(":", 1)[1].split())
    return frozenset()


def kernel_settings(flags: frozenset[str] | None = None) -> list[KernelSetting]:
    """The settings this machine offers: the default first, then each library's lower kernel sets
    one at a time, then all of them lowered together. An AVX-512 machine offers its AVX2 paths
    too; an AVX2 machine its scalar and SSE ones."""
    flags = cpu_flags() if flags is None else flags
    avx2 = "avx2" in flags
    avx512 = {"avx512f", "avx512bw", "avx512vl", "avx512dq"} <= flags
    out = [KernelSetting("default")]
    out.append(KernelSetting("aten=default", {"ATEN_CPU_CAPABILITY": "default"}))
    if avx2:
        out.append(KernelSetting("aten=avx2", {"ATEN_CPU_CAPABILITY": "avx2"}))
    if avx512:
        out.append(KernelSetting("aten=avx512", {"ATEN_CPU_CAPABILITY": "avx512"}))
    out.append(KernelSetting("mkl=COMPATIBLE", {"MKL_CBWR": "COMPATIBLE"}))
    if avx2:
        out.append(KernelSetting("mkl=AVX2", {"MKL_CBWR": "AVX2"}))
    out.append(KernelSetting("onednn=SSE41", {"ONEDNN_MAX_CPU_ISA": "SSE41"}))
    if avx512:
        out.append(KernelSetting("onednn=AVX2", {"ONEDNN_MAX_CPU_ISA": "AVX2"}))
        out.append(KernelSetting("numpy=AVX2", {"NPY_DISABLE_CPU_FEATURES": NUMPY_AVX512_GROUPS}))
    lowest = {"ATEN_CPU_CAPABILITY": "avx2" if avx2 else "default",
              "MKL_CBWR": "AVX2" if avx2 else "COMPATIBLE",
              "ONEDNN_MAX_CPU_ISA": "AVX2" if avx2 else "SSE41"}  # fmt: skip
    if avx512:
        lowest["NPY_DISABLE_CPU_FEATURES"] = NUMPY_AVX512_GROUPS
    out.append(KernelSetting("all-lowered", lowest))
    return out


def setting_environ(setting: KernelSetting, base: dict[str, str]) -> dict[str, str]:
    """``base`` (a process environment) with the setting's variables, and no other kernel
    variable that ``base`` may have set."""
    env = {k: v for k, v in base.items() if k not in KERNEL_VARIABLES}
    return {**env, **setting.env}


def machine_record() -> dict[str, Any]:
    """What a results file records of the machine: the CPU model (``lscpu``'s model name), its
    wide-vector flags, the cores, torch's kernel set and the kernel variables this process was
    given."""
    import torch

    model = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    wide = sorted(f for f in cpu_flags() if f.startswith(("avx512", "amx")) or f == "avx2")
    return {
        "cpu_model": model, "cpu_flags": wide, "cores": os.cpu_count(),
        "machine": platform.machine(), "torch": torch.__version__,
        "torch_cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "kernel_env": {k: os.environ[k] for k in KERNEL_VARIABLES if k in os.environ},
        "code": code_record(),
    }  # fmt: skip


def code_record() -> dict[str, Any]:
    """Which code measured: ftgn's version, the dataset code version, and the git commit of the
    checkout it runs from (``+dirty`` when tracked files differ from it; None outside git)."""
    import ftgn
    from ftgn.pipeline.cache.store.version_id import code_version

    here = Path(ftgn.__file__).resolve().parent
    commit: str | None = None
    try:
        git = ["git", "-C", str(here)]
        head = subprocess.run([*git, "rev-parse", "--short=12", "HEAD"], capture_output=True,
                              text=True, check=True, timeout=10).stdout.strip()  # fmt: skip
        status = [*git, "status", "--porcelain", "--untracked-files=no"]
        dirty = subprocess.run(status, capture_output=True, text=True, check=True,
                               timeout=10).stdout.strip()  # fmt: skip
        commit = head + ("+dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        pass
    return {"ftgn": ftgn.__version__, "dataset_code_version": code_version(), "commit": commit}
