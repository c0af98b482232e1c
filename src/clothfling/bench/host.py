"""The machine a bench JSON was measured on: speed figures compare only within one host.

Why: the CPU cloth path's speed depends on the vector width LLVM compiles it for (16 float lanes a
register with AVX-512, 8 with AVX2), and the same 2-core project machine has come up as either
(docs/benchmarks.md#throughput).
"""

from __future__ import annotations

import os
import platform
from pathlib import Path

import llvmlite.binding as llvm
import numba
import torch
import warp as wp


def _cpu_model() -> str:
    """/proc/cpuinfo's first "model name", else platform's processor string."""
    info = Path("/proc/cpuinfo")
    if info.exists():
        for line in info.read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    return platform.processor()


def vector_isa(features: str) -> str:
    """The widest float vector ISA in LLVM's host feature string ("+avx512f,-amx,..."): avx512f,
    avx2, sse2 or none."""
    on = {f[1:] for f in features.split(",") if f.startswith("+")}
    return next((isa for isa in ("avx512f", "avx2", "sse2") if isa in on), "none")


def host_info() -> dict:
    """CPU model, cores, LLVM's host CPU and vector ISA (what numba compiles for), library versions."""
    return {
        "cpu": _cpu_model(),
        "cores": os.cpu_count(),
        "llvm_cpu": llvm.get_host_cpu_name(),
        "vector_isa": vector_isa(llvm.get_host_cpu_features().flatten()),
        "numba": numba.__version__,
        "warp": wp.config.version,
        "torch": torch.__version__,
        "python": platform.python_version(),
    }
