"""The sim's numba cache guard: every kernel source and the layout constants are in its key."""

from __future__ import annotations

import os

from sim.physics import kernel_cache


def test_key_covers_every_sim_kernel_module_and_the_layout_constants():
    names = {str(p.relative_to(kernel_cache._SIM)) for p in kernel_cache.kernel_sources()}
    # cross-file callees (dynamics -> rotor_aero) and frozen constants (layout) are the cases
    # numba's own per-file cache check misses
    for rel in (
        "physics/dynamics.py",
        "physics/rotor_aero.py",
        "physics/layout.py",
        "sensors.py",
        "world.py",
    ):
        assert rel in names
    assert "physics/kernel_cache.py" not in names


def test_key_is_stable_and_already_stored_after_import():
    key = kernel_cache.sources_key()
    assert len(key) == 64 and int(key, 16) >= 0
    assert kernel_cache.sources_key() == key
    # `import sim.physics` ran the guard: the stored key matches and nothing is dropped again
    # (with NUMBA_CACHE_DIR set the cache is not the guard's and it stays out of the way)
    if not os.environ.get("NUMBA_CACHE_DIR"):
        assert kernel_cache.KEY_FILE.read_text(encoding="ascii").strip() == key
    assert kernel_cache.drop_stale_kernel_caches() is False
