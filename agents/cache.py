"""The toolkit's caches: where they live and what names their entries (below every package).

Two folders hold cache entries, in the same layout: ``baselines_<Format>.json`` (tuned
baselines), ``optimal_<Format>.json`` (straight-format optima), ``episodes/<Format>/``
(per-episode optima) and ``plans/`` (the plan tracker's plans):

* the shipped caches, ``agents/data`` (``SHIPPED``): data of the repo, read only (the code
  never writes there);
* the user cache directory (``user_dir``): $MVM_CACHE_DIR, else $XDG_CACHE_HOME/mvm-env, else
  ~/.cache/mvm-env. New entries go there.

A read looks in the write folder first, then in the shipped data (``find``). A kind's own
override replaces its write folder: $MVM_BASELINE_CACHE (tuned baselines), $MVM_EPISODE_CACHE
(per-episode optima), or an explicit ``cache_dir=`` argument. A maintainer refreshing the
shipped data runs with ``MVM_CACHE_DIR=agents/data``.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np

from mvm_env import CarParams
from mvm_env.track import Track

#: the shipped caches (read only)
SHIPPED = Path(__file__).resolve().parent / "data"
#: the write-folder overrides of the tuned baselines and of the per-episode optima
BASELINE_ENV = "MVM_BASELINE_CACHE"
EPISODE_ENV = "MVM_EPISODE_CACHE"


def user_dir() -> Path:
    """The user cache directory: $MVM_CACHE_DIR, else $XDG_CACHE_HOME/mvm-env, else
    ~/.cache/mvm-env (read at every call, so a changed environment takes effect)."""
    d = os.environ.get("MVM_CACHE_DIR")
    if d:
        return Path(d).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg).expanduser() if xdg else Path.home() / ".cache") / "mvm-env"


def write_dir(sub: str = "", env: str | None = None, cache_dir=None) -> Path:
    """The folder new entries of one kind go to (sub: the kind's folder in the layout, "" for
    the files at the top): cache_dir, else $env (the kind's override), else user_dir() / sub."""
    if cache_dir:
        return Path(cache_dir)
    if env and os.environ.get(env):
        return Path(os.environ[env])
    return user_dir() / sub


def read_dirs(sub: str = "", env: str | None = None, cache_dir=None) -> list:
    """The folders a read looks in, in order: the write folder, then the shipped data."""
    out = []
    for d in (write_dir(sub, env, cache_dir), SHIPPED / sub):
        if all(d.resolve() != o.resolve() for o in out):
            out.append(d)
    return out


def find(name: str, sub: str = "", env: str | None = None, cache_dir=None) -> Path | None:
    """The first existing entry file ``name`` (a path below the kind's folder) of
    ``read_dirs``, None if there is none."""
    for d in read_dirs(sub, env, cache_dir):
        if (d / name).is_file():
            return d / name
    return None


def write_json(path, data, **dumps_kw) -> Path:
    """Write a cache entry as JSON (``json.dumps(data, **dumps_kw)``) through a temporary file
    and a rename, so a reader never sees half a file; creates the folder."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(data, **dumps_kw))
    tmp.replace(path)
    return path


def json_default(o):
    """``json.dumps`` default of the caches and result files: numpy scalars and arrays as
    Python numbers and lists, anything else as its str."""
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def track_key(track):
    """What identifies a track in a cache key: its content (grid, elevation, curvature,
    heading) for a Track or a track file, the name for a builtin, None for the default."""
    if track is None:
        return None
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


def params_hash(params: CarParams | None = None) -> str:
    """sha256 of the car's parameter dict (JSON, sorted keys): identifies a car in every cache."""
    params = params or CarParams()
    blob = json.dumps(params.to_dict(), sort_keys=True, default=float).encode()
    return hashlib.sha256(blob).hexdigest()


def task_key(setup) -> dict:
    """What identifies a circuit race of the env (an ``env_setup`` result) in a cache key."""
    t = setup.task
    c = t.course
    return {"format": setup.format_name, "track": track_key(setup.config.track),
            "laps": c.laps, "lap_length": round(float(c.track.length), 9),
            "stop_zone": None if c.stop_zone is None else [float(z) for z in c.stop_zone],
            "time_limit": float(t.time_limit), "control_dt": float(setup.control_dt)}
