"""What the hardware does natively, so ``--precision auto`` (the default) picks bf16 only where it
is fast.

bf16 autocast is native on CUDA devices that report bf16 support and on CPUs with AMX-BF16 or
AVX512-BF16 (``amx_bf16`` / ``avx512_bf16`` in ``/proc/cpuinfo``). Elsewhere (an AVX2-only CPU
such as a 2-core AMD EPYC) PyTorch emulates it: measured 29x slower than fp32 for ResNet-18
training there, so ``auto`` picks fp32. The decision itself is a pure function
(:func:`resolve_precision`) of the requested precision, the device kind and the CPU flags.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

__all__ = [
    "NATIVE_BF16_CPU_FLAGS",
    "PrecisionChoice",
    "cpu_description",
    "cpu_has_native_bf16",
    "read_cpu_flags",
    "resolve_precision",
]

#: /proc/cpuinfo flags of CPUs that run bf16 matrix products natively
NATIVE_BF16_CPU_FLAGS = frozenset({"amx_bf16", "avx512_bf16"})


def read_cpu_flags(cpuinfo: Path = Path("/proc/cpuinfo")) -> frozenset[str]:
    """The ``flags`` of the first CPU in ``cpuinfo`` (empty when it cannot be read, e.g. not Linux)."""
    try:
        text = cpuinfo.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return frozenset()
    for line in text.splitlines():
        key, sep, value = line.partition(":")
        if sep and key.strip() == "flags":
            return frozenset(value.split())
    return frozenset()


def cpu_has_native_bf16(flags: Iterable[str]) -> bool:
    """True when the CPU flags include AMX-BF16 or AVX512-BF16."""
    return not NATIVE_BF16_CPU_FLAGS.isdisjoint(flags)


@dataclass(frozen=True)
class PrecisionChoice:
    """The precision training runs in: ``"fp32"`` or ``"bf16"``, and whether bf16 is native here."""

    precision: str
    native_bf16: bool
    reason: str

    @property
    def emulated_bf16(self) -> bool:
        """bf16 was asked for explicitly on hardware that only emulates it (slow: warn)."""
        return self.precision == "bf16" and not self.native_bf16


def resolve_precision(requested: str, device_type: str, *, cuda_bf16: bool = False,
                      cpu_flags: Iterable[str] = ()) -> PrecisionChoice:
    """``requested`` (``auto``/``fp32``/``bf16``) on ``device_type`` (``cpu``/``cuda``) -> the precision used.

    :param cuda_bf16: ``torch.cuda.is_bf16_supported()`` of the device (ignored on the CPU).
    :param cpu_flags: the CPU's ``/proc/cpuinfo`` flags (ignored on CUDA).
    """
    if device_type == "cuda":
        native, where = cuda_bf16, "CUDA device " + ("with" if cuda_bf16 else "without") + " bf16"
    else:
        native = cpu_has_native_bf16(cpu_flags)
        where = "CPU " + ("with AMX-BF16/AVX512-BF16" if native else "without AMX-BF16/AVX512-BF16 (bf16 emulated)")
    if requested == "auto":
        return PrecisionChoice("bf16" if native else "fp32", native, f"auto: {where}")
    if requested not in ("fp32", "bf16"):
        raise ValueError(f"precision: unknown {requested!r} (auto, fp32, bf16)")
    return PrecisionChoice(requested, native, f"requested: {where}")


def cpu_description(cpuinfo: Path = Path("/proc/cpuinfo")) -> str:
    """The CPU as figures name it: model, cores available to this process, its widest SIMD and
    whether bf16 is native ("AMD EPYC, 2 cores available, AVX2, bf16 emulated")."""
    name = "unknown CPU"
    try:
        for line in cpuinfo.read_text(encoding="utf-8", errors="replace").splitlines():
            if line.startswith("model name"):
                name = line.partition(":")[2].strip()
                break
    except OSError:
        pass
    flags = read_cpu_flags(cpuinfo)
    simd = "AMX" if "amx_tile" in flags else "AVX-512" if "avx512f" in flags else "AVX2" if "avx2" in flags else "?"
    bf16 = "native bf16" if cpu_has_native_bf16(flags) else "bf16 emulated"
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return f"{name}, {cores} cores available, {simd}, {bf16}"
