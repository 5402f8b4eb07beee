"""Pick and set the Mitsuba variant at run time: cuda_ad_rgb, else llvm_ad_rgb, else scalar_rgb.

drjit's LLVM backend needs libLLVM >= 16; Debian 12's default is 15, so we point
``DRJIT_LIBLLVM_PATH`` at a newer one when the user has not.
"""

from __future__ import annotations

import glob
import os
import shutil
import warnings

_CHOSEN: str | None = None


def find_libllvm() -> str | None:
    for v in range(21, 15, -1):
        for pattern in (f"/usr/lib/*-linux-gnu/libLLVM-{v}.so*", f"/usr/lib/*-linux-gnu/libLLVM.so.{v}*",
                        f"/usr/lib/llvm-{v}/lib/libLLVM*.so*", f"/usr/local/lib/libLLVM-{v}.so*"):
            hits = sorted(glob.glob(pattern))
            if hits:
                return hits[0]
    return None


def _has_cuda() -> bool:
    return shutil.which("nvidia-smi") is not None or os.path.exists("/dev/nvidia0")


def choose_variant(preferred: str | None = None) -> str:
    """Set and return the Mitsuba variant (idempotent within a process)."""
    global _CHOSEN
    import mitsuba as mi

    if _CHOSEN and (preferred is None or preferred == _CHOSEN):
        return _CHOSEN
    if "DRJIT_LIBLLVM_PATH" not in os.environ:
        lib = find_libllvm()
        if lib:
            os.environ["DRJIT_LIBLLVM_PATH"] = lib
    order = [preferred] if preferred else []
    env = os.environ.get("MVRENDER_VARIANT")
    if env:
        order.insert(0, env)
    if _has_cuda():
        order.append("cuda_ad_rgb")
    if os.environ.get("DRJIT_LIBLLVM_PATH"):
        order.append("llvm_ad_rgb")
    order.append("scalar_rgb")
    for name in order:
        if name not in mi.variants():
            continue
        try:
            mi.set_variant(name)
            if name != "scalar_rgb":
                import drjit as dr  # noqa: F401 - touching the backend surfaces a missing library now
                mi.Float([1.0, 2.0]).numpy()
        except Exception:  # backend failed to initialise: try the next one
            continue
        if name == "scalar_rgb":
            warnings.warn("mvrender: no CUDA and no libLLVM >= 16: rendering with the slow scalar_rgb "
                          "variant (install libllvm19 or set DRJIT_LIBLLVM_PATH)", RuntimeWarning)
        _CHOSEN = name
        return name
    raise RuntimeError("no usable Mitsuba variant")
