"""Suite-wide setup: the tests never see the developer's own quadsitl configuration.

`gcs` keeps signing keys under the user's config folder (`gcs signing setup`); a developer who
has signed their own vehicle must not have every e2e flight sign with that key. The suite points
QUADSITL_CONFIG_DIR at a fresh folder before any test (and any process a test starts) runs;
tests that exercise the key store set their own folder on top.
"""

from __future__ import annotations

import os
import shutil
import tempfile

_CONFIG_DIR = tempfile.mkdtemp(prefix="quadsitl-test-config-")


def pytest_configure(config) -> None:
    os.environ["QUADSITL_CONFIG_DIR"] = _CONFIG_DIR


def pytest_unconfigure(config) -> None:
    shutil.rmtree(_CONFIG_DIR, ignore_errors=True)
