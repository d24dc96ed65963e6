"""Keeps numba's on-disk cache of the sim kernels consistent with their sources.

numba keys a cached kernel on its own file only: a kernel that calls a kernel from another file
(`derivative` -> `rotor_loads_with`) keeps running the old callee after that file changes, and
a kernel that reads index constants from `layout.py` (dynamics, sensors, world) keeps the old
numbers (numba issue #1833, "Cache invalidation fails to recognize changes in functions
defined in a different file"). So, as `fcu.core.kernel_cache` does for the fcu, the sim hashes
the sources of every module under `sim/` that defines a kernel, plus `layout.py`, and when the
hash differs from the one stored beside the cache, drops the sim's cached kernels before any
loads (they recompile on first use). Runs once at `import sim.physics`, which every sim kernel
module imports first (for the layout); any OSError (read-only tree) leaves the cache alone.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

_SIM = Path(__file__).resolve().parent.parent
KEY_FILE = _SIM / "physics" / "__pycache__" / "numba-kernels.key"
# modules whose constants the kernels freeze in (they do not import numba themselves)
CONSTANT_SOURCES = ("physics/layout.py",)


def kernel_sources() -> list[Path]:
    """sim modules that define numba kernels (files importing numba) and the constant files."""
    out = []
    for path in sorted(_SIM.rglob("*.py")):
        if path.name == "kernel_cache.py":
            continue
        try:
            text = path.read_text(encoding="utf-8")
        except OSError:
            continue
        if "from numba import" in text or "\nimport numba" in text:
            out.append(path)
    return out + [_SIM / rel for rel in CONSTANT_SOURCES]


def sources_key() -> str:
    """Hash of the kernel modules' sources (and the numba version)."""
    import numba

    h = hashlib.sha256(numba.__version__.encode())
    for path in kernel_sources():
        h.update(str(path.relative_to(_SIM)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def drop_stale_kernel_caches() -> bool:
    """Delete the sim's numba cache files when a kernel source changed; True if it did."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return False  # the cache lives elsewhere: not ours to manage
    try:
        key = sources_key()
        if KEY_FILE.exists() and KEY_FILE.read_text(encoding="ascii").strip() == key:
            return False
        for pattern in ("*.nbi", "*.nbc"):
            for cached in _SIM.rglob(f"__pycache__/{pattern}"):
                cached.unlink(missing_ok=True)
        KEY_FILE.parent.mkdir(exist_ok=True)
        tmp = KEY_FILE.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(key + "\n", encoding="ascii")
        os.replace(tmp, KEY_FILE)
    except OSError:
        return False
    return True
