"""Keeps numba's on-disk cache of the fcu kernels consistent with their sources.

numba keys a cached kernel on its own file only: a kernel that calls a kernel from another file
(`output_stage` -> `pid_step`, `estimator_step` -> `attitude_filter_step`, ...) keeps running
the old callee after that file changes (numba issue #1833, "Cache invalidation fails to
recognize changes in functions defined in a different file"). So the core hashes the sources
of every module that defines a kernel and, when the hash differs from the one stored beside the
cache, drops fcu/core's cached kernels before any loads (they recompile on first use).
Runs once at `import fcu.core`; any OSError (read-only tree) leaves the cache alone.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

_CORE = Path(__file__).resolve().parent
KEY_FILE = _CORE / "__pycache__" / "numba-kernels.key"
# plain-Python modules whose functions a kernel module wraps with njit(...)(function)
WRAPPED_SOURCES = ("estimator/geodesy.py",)


def kernel_sources() -> list[Path]:
    """fcu/core modules that define numba kernels (files importing numba, and the wrapped)."""
    out = []
    for path in sorted(_CORE.rglob("*.py")):
        if path.name == "kernel_cache.py":
            continue
        try:
            text = path.read_text(encoding="utf-8")
        except OSError:
            continue
        if "from numba import" in text or "\nimport numba" in text:
            out.append(path)
    return out + [_CORE / rel for rel in WRAPPED_SOURCES]


def sources_key() -> str:
    """Hash of the kernel modules' sources (and the numba version)."""
    import numba

    h = hashlib.sha256(numba.__version__.encode())
    for path in kernel_sources():
        h.update(str(path.relative_to(_CORE)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def drop_stale_kernel_caches() -> bool:
    """Delete fcu/core's numba cache files when a kernel source changed; True if it did."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return False  # the cache lives elsewhere: not ours to manage
    try:
        key = sources_key()
        if KEY_FILE.exists() and KEY_FILE.read_text(encoding="ascii").strip() == key:
            return False
        for pattern in ("*.nbi", "*.nbc"):
            for cached in _CORE.rglob(f"__pycache__/{pattern}"):
                cached.unlink(missing_ok=True)
        KEY_FILE.parent.mkdir(exist_ok=True)
        tmp = KEY_FILE.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(key + "\n", encoding="ascii")
        os.replace(tmp, KEY_FILE)
    except OSError:
        return False
    return True
