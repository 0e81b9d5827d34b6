"""A one-line notice before a physics kernel compiles (its first use after an install or an
edit), so that a first step that takes minutes does not look like a hang."""

import sys

#: what a cold compile of one kernel entry took, docs/experiments/speed.md section 8
COLD_COMPILE = "about 40-55 s on 2 cores"

_seen: set = set()


def _cache_of(kernel):
    """(cached, folder): whether numba's on-disk cache holds a current entry of the kernel."""
    try:
        cache = kernel._cache
        return bool(cache._cache_file._load_index()), str(cache._cache_path)
    except (AttributeError, OSError, EOFError):     # another numba, an unreadable index
        return True, ""


def announce(kernel) -> None:
    """Print the notice if this kernel has neither compiled in this process nor a cache entry."""
    if kernel in _seen:
        return
    _seen.add(kernel)
    if getattr(kernel, "overloads", None):
        return
    cached, folder = _cache_of(kernel)
    if not cached:
        print(f"mvm_env: compiling the physics kernel {kernel.__name__} for its first use, "
              f"{COLD_COMPILE}; later runs load it from {folder}", file=sys.stderr, flush=True)
