"""Comparing numbers computed through numpy: with a tolerance, never exactly.

numpy picks its SIMD kernels (and OpenBLAS its BLAS kernels) for the CPU it runs on, so a
sum, a norm, a sine or a matrix product may differ in the last bits from one x86-64 machine
to the next (tests/test_fixture_log.py once failed on 2.075282038046785 against
2.0752820380467853). Only bytes armctl writes itself, compared within one machine, are
compared exactly. To see a test fail the way another CPU would make it fail, run it with
one of :data:`OTHER_KERNELS` in the environment (``NPY_DISABLE_CPU_FEATURES``,
``OPENBLAS_CORETYPE``).
"""

from __future__ import annotations

import math
import numbers
import platform
from typing import Any

REL = 1e-9  # relative tolerance for floats computed through numpy (ample: they differ ~1e-16)

#: environments that make numpy (and OpenBLAS) pick the kernels of other x86-64 CPUs: a
#: subprocess run with one computes as another machine would (names numpy does not know, or
#: features this CPU lacks, are ignored). "avx2": no AVX-512 (OpenBLAS's Haswell kernels);
#: "sse": no AVX either (Prescott's).
_X86 = platform.machine() in ("x86_64", "AMD64")
OTHER_KERNELS = {
    "avx2": {
        "NPY_DISABLE_CPU_FEATURES": "AVX512_SPR AVX512_ICL AVX512_SKX AVX512F X86_V4",
        **({"OPENBLAS_CORETYPE": "Haswell"} if _X86 else {}),
    },
    "sse": {
        "NPY_DISABLE_CPU_FEATURES": (
            "AVX512_SPR AVX512_ICL AVX512_SKX AVX512F X86_V4 AVX2 FMA3 X86_V3"
        ),
        **({"OPENBLAS_CORETYPE": "Prescott"} if _X86 else {}),
    },
}


def close_diff(
    got: Any, want: Any, rel: float = REL, abs_tol: float = 0.0, path: str = ""
) -> str | None:
    """Where ``got`` and ``want`` (nested dicts, lists, tuples, numbers, strings, None)
    differ, or None: floats within ``rel`` (relative) or ``abs_tol``, everything else
    exactly (keys, lengths, strings, integers against integers, booleans, None). NaN
    matches NaN."""
    where = path or "value"
    if isinstance(want, dict):
        if not isinstance(got, dict):
            return f"{where}: {type(got).__name__} instead of a dict"
        if set(got) != set(want):
            return f"{where}: keys {sorted(set(got) ^ set(want))} differ"
        for k in want:
            d = close_diff(got[k], want[k], rel, abs_tol, f"{path}.{k}" if path else str(k))
            if d:
                return d
        return None
    if isinstance(want, (list, tuple)):
        if not isinstance(got, (list, tuple)) or len(got) != len(want):
            return f"{where}: {got!r} against {want!r} (length or type)"
        for i, (g, w) in enumerate(zip(got, want, strict=True)):
            d = close_diff(g, w, rel, abs_tol, f"{path}[{i}]")
            if d:
                return d
        return None
    if isinstance(want, bool) or isinstance(got, bool) or not _number(want) or not _number(got):
        return None if got == want and type(got) is type(want) else f"{where}: {got!r} != {want!r}"
    if isinstance(want, numbers.Integral) and isinstance(got, numbers.Integral):
        return None if got == want else f"{where}: {got} != {want}"
    g, w = float(got), float(want)
    if math.isnan(g) and math.isnan(w):
        return None
    if math.isclose(g, w, rel_tol=rel, abs_tol=abs_tol):
        return None
    return f"{where}: {g!r} != {w!r} (rel {rel:g}, abs {abs_tol:g})"


def assert_close(got: Any, want: Any, rel: float = REL, abs_tol: float = 0.0) -> None:
    d = close_diff(got, want, rel, abs_tol)
    assert d is None, d


def _number(v: Any) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool)
