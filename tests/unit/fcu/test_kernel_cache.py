"""Stale numba caches of the core kernels are dropped when any kernel source changes."""

from fcu.core import kernel_cache


def _tree(tmp_path, monkeypatch):
    core = tmp_path / "core"
    (core / "control" / "__pycache__").mkdir(parents=True)
    (core / "estimator").mkdir()
    (core / "estimator" / "geodesy.py").write_text("def f():\n    return 1\n")
    (core / "control" / "pid.py").write_text("from numba import njit\n")
    (core / "modes.py").write_text("x = 1\n")  # no kernel: not part of the key
    cached = core / "control" / "__pycache__" / "output_stage.output_stage-1.py311.nbi"
    monkeypatch.setattr(kernel_cache, "_CORE", core)
    monkeypatch.setattr(kernel_cache, "KEY_FILE", core / "__pycache__" / "numba-kernels.key")
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    return core, cached


def test_cache_is_dropped_only_when_a_kernel_source_changes(tmp_path, monkeypatch):
    core, cached = _tree(tmp_path, monkeypatch)
    cached.write_bytes(b"old")
    assert kernel_cache.drop_stale_kernel_caches()  # no key yet: dropped, key written
    assert not cached.exists()
    cached.write_bytes(b"fresh")
    assert not kernel_cache.drop_stale_kernel_caches()  # unchanged sources: kept
    (core / "modes.py").write_text("x = 2\n")
    assert not kernel_cache.drop_stale_kernel_caches() and cached.exists()
    (core / "control" / "pid.py").write_text("from numba import njit\n# edited\n")
    assert kernel_cache.drop_stale_kernel_caches() and not cached.exists()
    cached.write_bytes(b"fresh")
    (core / "estimator" / "geodesy.py").write_text("def f():\n    return 2\n")  # wrapped
    assert kernel_cache.drop_stale_kernel_caches() and not cached.exists()


def test_a_relocated_numba_cache_is_left_alone(tmp_path, monkeypatch):
    _core, cached = _tree(tmp_path, monkeypatch)
    cached.write_bytes(b"old")
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "elsewhere"))
    assert not kernel_cache.drop_stale_kernel_caches() and cached.exists()
