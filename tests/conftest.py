"""Shared test setup: a test run writes its cache entries to a temporary user cache directory,
never into the shipped agents/data nor into the user's own cache."""

import os
import shutil
import tempfile

_CACHE = {}


def pytest_configure(config):
    """$MVM_CACHE_DIR at a folder of this run, for the tests and the processes they start (the
    per-kind overrides unset: each test that wants one sets its own)."""
    _CACHE["old"] = {k: os.environ.get(k) for k in
                     ("MVM_CACHE_DIR", "MVM_BASELINE_CACHE", "MVM_EPISODE_CACHE")}
    _CACHE["dir"] = tempfile.mkdtemp(prefix="mvm-cache-")
    os.environ["MVM_CACHE_DIR"] = _CACHE["dir"]
    os.environ.pop("MVM_BASELINE_CACHE", None)
    os.environ.pop("MVM_EPISODE_CACHE", None)


def pytest_unconfigure(config):
    shutil.rmtree(_CACHE.pop("dir", ""), ignore_errors=True)
    for k, v in _CACHE.pop("old", {}).items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v
