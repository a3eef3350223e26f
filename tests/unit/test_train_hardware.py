"""``--precision auto``: bf16 only where the hardware runs it natively, decided from given flag
sets (no dependence on the CPU this test runs on); the throughput-based iteration estimate."""

from __future__ import annotations

from pathlib import Path

import pytest

from huskyloc.train.hardware import cpu_has_native_bf16, read_cpu_flags, resolve_precision

EPYC_AVX2 = ["fpu", "vme", "sse", "sse2", "ssse3", "sse4_1", "sse4_2", "avx", "f16c", "avx2", "fma", "bmi1", "bmi2",
             "sha_ni"]
SAPPHIRE_RAPIDS = [*EPYC_AVX2, "avx512f", "avx512_bf16", "avx512_fp16", "amx_bf16", "amx_tile", "amx_int8"]
ZEN4 = [*EPYC_AVX2, "avx512f", "avx512_bf16"]
AMX_ONLY = [*EPYC_AVX2, "amx_tile", "amx_bf16"]
AVX512_NO_BF16 = [*EPYC_AVX2, "avx512f", "avx512bw", "avx512_vnni"]


@pytest.mark.parametrize(("flags", "native"), [(EPYC_AVX2, False), (AVX512_NO_BF16, False), (ZEN4, True),
                                               (AMX_ONLY, True), (SAPPHIRE_RAPIDS, True), ([], False)])
def test_native_bf16_from_cpu_flags(flags: list[str], native: bool) -> None:
    assert cpu_has_native_bf16(flags) is native
    choice = resolve_precision("auto", "cpu", cpu_flags=flags)
    assert choice.precision == ("bf16" if native else "fp32") and choice.native_bf16 is native
    assert not choice.emulated_bf16


def test_explicit_choices_are_kept_and_emulated_bf16_is_flagged() -> None:
    assert resolve_precision("fp32", "cpu", cpu_flags=SAPPHIRE_RAPIDS).precision == "fp32"
    emulated = resolve_precision("bf16", "cpu", cpu_flags=EPYC_AVX2)
    assert emulated.precision == "bf16" and emulated.emulated_bf16 and "emulated" in emulated.reason
    assert not resolve_precision("bf16", "cpu", cpu_flags=SAPPHIRE_RAPIDS).emulated_bf16
    with pytest.raises(ValueError, match="unknown"):
        resolve_precision("fp16", "cpu")


def test_cuda_decides_by_its_own_bf16_support_not_the_cpu() -> None:
    assert resolve_precision("auto", "cuda", cuda_bf16=True, cpu_flags=EPYC_AVX2).precision == "bf16"
    assert resolve_precision("auto", "cuda", cuda_bf16=False, cpu_flags=SAPPHIRE_RAPIDS).precision == "fp32"
    assert resolve_precision("bf16", "cuda", cuda_bf16=False).emulated_bf16


def test_cpu_flags_are_read_from_cpuinfo(tmp_path: Path) -> None:
    cpuinfo = tmp_path / "cpuinfo"
    cpuinfo.write_text("processor\t: 0\nmodel name\t: AMD EPYC\nflags\t\t: fpu avx2 avx512_bf16\n\n"
                       "processor\t: 1\nflags\t\t: fpu avx2 avx512_bf16\n", encoding="utf-8")
    assert read_cpu_flags(cpuinfo) == frozenset({"fpu", "avx2", "avx512_bf16"})
    assert read_cpu_flags(tmp_path / "missing") == frozenset()


def test_expected_iterations_within_the_time_budget() -> None:
    pytest.importorskip("torch")
    from huskyloc.train.loop import expected_iterations

    # 48 samples/s, batch 32: 1.5 iterations/s; 10 min budget, 20 s spent, 5 done
    assert expected_iterations(48.0, 32, 5, 200_000, 10.0, 20.0) == 5 + int(580 * 1.5)
    assert expected_iterations(48.0, 32, 5, 100, 10.0, 20.0) == 100          # max_iterations first
    assert expected_iterations(48.0, 32, 5, 100, 0.0, 20.0) == 100           # no budget
    assert expected_iterations(1.7, 32, 5, 200_000, 30.0, 2000.0) == 5       # budget already spent


def test_cpu_description_names_the_model_simd_and_bf16(tmp_path: Path) -> None:
    from huskyloc.train.hardware import cpu_description

    cpuinfo = tmp_path / "cpuinfo"
    cpuinfo.write_text("model name\t: AMD EPYC\nflags\t\t: fpu sse2 avx2 fma\n")
    assert cpu_description(cpuinfo).startswith("AMD EPYC, ")
    assert cpu_description(cpuinfo).endswith(", AVX2, bf16 emulated")
    cpuinfo.write_text("model name\t: Intel Xeon\nflags\t\t: avx2 avx512f amx_tile amx_bf16\n")
    assert cpu_description(cpuinfo).endswith(", AMX, native bf16")
