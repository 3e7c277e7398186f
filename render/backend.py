"""Choosing and loading the Mitsuba variant: the one place that imports Mitsuba/Dr.Jit.

Mitsuba's fast CPU variants (``llvm_ad_*``) JIT-compile through the system's LLVM
shared library. Dr.Jit searches ``/usr/lib/<arch>/libLLVM*.so.*`` and may pick any
version it finds; Debian 12's LLVM 15/16 load and then abort the whole process on the
first render (an abort no Python code can catch) and LLVM 14 is refused. So before
Dr.Jit is imported we point ``DRJIT_LIBLLVM_PATH`` at a known-good libLLVM 19 (Debian
package ``libllvm19``; the README's set-up installs it) unless the user set it. Without
one, alight falls back to the ``scalar_*`` variants with one clear warning. A
``cuda_*`` variant is used when a GPU is present.
"""

from __future__ import annotations

import ctypes
import glob
import os
import warnings
from dataclasses import dataclass

from ..runtime import interrupts_held

_GOOD_LLVM = (19, 20, 18, 17)  # preferred first; 19 is the tested one


@dataclass(frozen=True)
class VariantChoice:
    variant: str
    reason: str
    llvm_path: str | None


def find_libllvm() -> tuple[str | None, str]:
    """Path of a libLLVM that Dr.Jit can use, and a one-line reason."""
    user = os.environ.get("DRJIT_LIBLLVM_PATH")
    if user:
        return user, f"DRJIT_LIBLLVM_PATH={user} (set by the user)"
    for major in _GOOD_LLVM:
        pats = [f"/usr/lib/*-linux-gnu/libLLVM-{major}.so", f"/usr/lib/*-linux-gnu/libLLVM.so.{major}*",
                f"/usr/lib/llvm-{major}/lib/libLLVM*.so*", f"/usr/lib64/libLLVM-{major}.so",
                f"/usr/local/opt/llvm@{major}/lib/libLLVM.dylib"]
        for pat in pats:
            hits = sorted(glob.glob(pat))
            if hits:
                return hits[0], f"found libLLVM {major} at {hits[0]}"
    return None, ("no libLLVM 17-20 found (Debian: apt-get install libllvm19); LLVM 15/16 abort Dr.Jit's "
                  "first render and 14 is refused, so they are not used")


def _cuda_present() -> bool:
    try:
        ctypes.CDLL("libcuda.so.1")
        return True
    except OSError:
        return False


def gpu_status() -> str:
    """One line: whether a GPU renderer is available here, and why (for ``alight doctor``)."""
    try:
        ctypes.CDLL("libcuda.so.1")
    except OSError as e:
        return f"none: no NVIDIA driver (libcuda.so.1 not loadable: {e}); rendering on the CPU (llvm_* / scalar_*)"
    return "NVIDIA driver present (libcuda.so.1): 'auto' renders with the cuda_ad_* variants"


_choice: VariantChoice | None = None  # the variant of this process, chosen once


def choose_variant(preference: str = "auto", spectral: bool = False) -> VariantChoice:
    """Pick a Mitsuba variant. ``preference``: 'auto', 'cuda', 'llvm', 'scalar' or a full variant name."""
    kind = "spectral" if spectral else "rgb"
    llvm_path, llvm_reason = find_libllvm()
    if preference not in ("auto", "cuda", "llvm", "scalar"):
        return VariantChoice(preference, f"requested variant {preference}", llvm_path)
    if preference in ("auto", "cuda") and _cuda_present():
        return VariantChoice(f"cuda_ad_{kind}", "a CUDA driver is present", llvm_path)
    if preference == "cuda":
        raise RuntimeError("variant 'cuda' requested but no CUDA driver (libcuda.so.1) is present")
    if preference in ("auto", "llvm") and llvm_path:
        return VariantChoice(f"llvm_ad_{kind}", llvm_reason, llvm_path)
    if preference == "llvm":
        raise RuntimeError(f"variant 'llvm' requested but {llvm_reason}")
    reason = "requested" if preference == "scalar" else f"fallback: {llvm_reason}"
    return VariantChoice(f"scalar_{kind}", reason, llvm_path)


def load_mitsuba(preference: str = "auto", spectral: bool = False, threads: int | None = None):
    """Import Mitsuba with a working variant set; returns ``(mi, dr, VariantChoice)``.

    ``threads``: Dr.Jit worker threads (1 makes renders bit-reproducible; see
    README "Determinism").
    """
    global _choice
    choice = choose_variant(preference, spectral)
    if choice.variant.startswith("llvm") and choice.llvm_path and "DRJIT_LIBLLVM_PATH" not in os.environ:
        os.environ["DRJIT_LIBLLVM_PATH"] = choice.llvm_path
    if choice.variant.startswith("scalar") and "fallback" in choice.reason:
        if _choice is None or _choice.variant != choice.variant:
            warnings.warn(f"alight: rendering with the slow {choice.variant} variant: {choice.reason}", stacklevel=2)
    # A KeyboardInterrupt raised while Python imports Dr.Jit's and Mitsuba's C extensions
    # leaves them half-initialised: measured, SIGINT 0-0.2 s into `alight land` gave
    # NameError: _drjit_ext, SystemError from __import__, an abort (exit -6), or a lost
    # interrupt and a complete flight. So a Ctrl-C is held until the import is done.
    with interrupts_held():
        import drjit as dr
        import mitsuba as mi

        if choice.variant in mi.variants():
            mi.set_variant(choice.variant)
    if choice.variant not in mi.variants():
        raise RuntimeError(f"Mitsuba variant {choice.variant!r} is not available; this build has {mi.variants()}")
    if threads is not None:
        dr.set_thread_count(int(threads))
    _choice = choice
    return mi, dr, choice


def versions() -> dict:
    import drjit as dr
    import mitsuba as mi

    return {"mitsuba": mi.__version__, "drjit": dr.__version__}
