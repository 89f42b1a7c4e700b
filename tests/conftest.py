"""Shared pytest setup.

- Warp's kernel cache is pinned to ``<repo>/.warp_cache`` (unless WARP_CACHE_PATH is already set)
  *before* warp is imported anywhere, so compiled kernels are shared between runs.
- The SDF cache (``ASMWARP_CACHE_DIR``) points at a temporary folder for the whole session, so
  tests never read or write the user's cache; it is removed at the end.

Fixtures: ``device`` (below). Add new shared fixtures in the "fixtures" section.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
os.environ.setdefault("WARP_CACHE_PATH", str(REPO / ".warp_cache"))

_SAVED_ENV: dict[str, str | None] = {}


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--run-slow", action="store_true",
                     help="also run the tests marked slow (minutes each on a 2-core CPU; outside the suite's budget)")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if config.getoption("--run-slow"):
        return
    skip = pytest.mark.skip(reason="slow: minutes on a 2-core CPU; run with --run-slow")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "slow: a whole search that takes minutes on a 2-core CPU (--run-slow)")
    tmp = tempfile.mkdtemp(prefix="asmwarp-test-cache-")
    config._asmwarp_cache_dir = tmp  # type: ignore[attr-defined]
    _SAVED_ENV["ASMWARP_CACHE_DIR"] = os.environ.get("ASMWARP_CACHE_DIR")
    os.environ["ASMWARP_CACHE_DIR"] = tmp


def pytest_unconfigure(config: pytest.Config) -> None:
    tmp = getattr(config, "_asmwarp_cache_dir", None)
    if tmp:
        shutil.rmtree(tmp, ignore_errors=True)
    old = _SAVED_ENV.pop("ASMWARP_CACHE_DIR", None)
    if old is None:
        os.environ.pop("ASMWARP_CACHE_DIR", None)
    else:
        os.environ["ASMWARP_CACHE_DIR"] = old


def warp_devices() -> list[str]:
    """"cpu", plus "cuda:0" when a CUDA device is usable."""
    import warp as wp

    wp.config.log_level = wp.LOG_ERROR
    devices = ["cpu"]
    if wp.is_cuda_available():
        devices.append("cuda:0")
    return devices


# ---------------------------------------------------------------------------------------------
# fixtures
# ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="session", params=warp_devices())
def device(request: pytest.FixtureRequest) -> str:
    """A Warp device name. Session-scoped so that module-scoped fixtures (e.g. SDF grids built
    once per module) can depend on it; tests are grouped per device."""
    return request.param
