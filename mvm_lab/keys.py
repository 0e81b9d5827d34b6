"""Cache keys shared by the baseline, optimum and plan caches (below all of them)."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np


def track_key(track):
    """What identifies a track in a cache key: its content (grid, elevation, curvature,
    heading) for a Track or a track file, the name for a builtin, None for the default."""
    if track is None:
        return None
    from mvm_env.track import Track

    if isinstance(track, Track):
        h = hashlib.sha256()
        for arr in (track.s, track.z, track.kappa, track.heading, track.grade):
            h.update(np.ascontiguousarray(np.asarray(arr, dtype=np.float64)).tobytes())
        h.update(repr(track.closed).encode())
        return f"track:{h.hexdigest()[:16]}"
    p = Path(str(track))
    if p.is_file():
        return f"file:{hashlib.sha256(p.read_bytes()).hexdigest()[:16]}"
    return str(track)
