"""Policies by name: "optimal", a baseline name (agents.baselines.BASELINES), or an SB3 run
folder (or a glob of them, one member per seed) -> a Policy.

The layer above the policies, baselines, optimum and SB3 tooling, and below evaluation and
the CLIs.
"""

from __future__ import annotations

from pathlib import Path

from agents.baselines import BASELINES, get_baseline
from agents.drivers.policy import ObsDecoder, SB3Policy, SchedulePolicy
from agents.optimal import load_optimum
from agents.rl.experiment import RunError, format_of, load_run, read_config
from agents.rl.residual import ResidualPolicy, base_policy


def optimum_policy(fmt: str, config: dict | None = None, params=None) -> SchedulePolicy:
    """The cached reference optimum of a format (agents.optimal) as a SchedulePolicy."""
    cfg = dict(config or {}, format=fmt)
    opt = load_optimum(fmt, params)
    dec = ObsDecoder(cfg, params)
    return SchedulePolicy(opt["V"], opt["M_brake"], opt["control_dt"], dec, name="optimal")


def load_sb3_policy(run_dir, which: str = "best", device: str = "cpu", fmt: str | None = None):
    """The Policy of a run folder (agents.rl.experiment layout); which: best, final, or a path.

    A residual run (agents.rl.residual) gives base + scale * agent. fmt: if given, the run must
    have been trained on that format.
    """
    model, vecnorm, cfg = load_run(Path(run_dir), which=which, device=device)
    run_fmt = format_of(cfg["env_id"])
    if fmt is not None and run_fmt != fmt:
        raise RunError(f"{run_dir}: trained on {cfg['env_id']} ({run_fmt}), evaluated on {fmt}: "
                       "incompatible run folder (pass --format " + run_fmt + ")")
    name = Path(run_dir).name
    agent = SB3Policy.from_vecnormalize(model, vecnorm, name=name)
    if not cfg.get("residual"):
        return agent

    env_cfg = {k: v for k, v in (cfg.get("env_config") or {}).items()
               if k not in ("randomize", "randomize_ranges")}
    spec = cfg["residual"]
    return ResidualPolicy(base_policy(spec, run_fmt, env_cfg), agent, spec["scale"], name=name)


def run_format(run_dir) -> str:
    return format_of(read_config(run_dir)["env_id"])


def run_env_config(run_dir) -> dict:
    """The env config a run was trained with (car path, distance overrides ...)."""
    return dict(read_config(run_dir).get("env_config") or {})


def expand_spec(spec: str) -> list:
    """A policy spec -> its members: a glob of run folders expands to several (seeds), and so
    does a tuple of run folders (an explicit group)."""
    import glob
    from pathlib import Path

    if isinstance(spec, tuple):
        return [str(m) for m in spec]

    if any(c in spec for c in "*?["):
        runs = sorted(p for p in glob.glob(spec) if Path(p).is_dir())
        if not runs:
            raise FileNotFoundError(f"{spec}: the pattern matches no run folder")
        return runs
    return [spec]


def is_run_spec(spec: str) -> bool:
    from pathlib import Path

    return spec not in BASELINES and spec != "optimal" and (
        Path(spec).exists() or "/" in spec or any(c in spec for c in "*?["))


def resolve_policy(spec: str, fmt: str, config: dict | None = None, params=None,
                   which: str = "best", tune_missing: bool = True):
    """'optimal', a baseline name (agents.baselines.BASELINES) or a run folder -> a Policy."""
    from pathlib import Path

    if spec == "optimal":
        return optimum_policy(fmt, config, params)
    if spec in BASELINES:
        return get_baseline(spec, fmt, params, config, tune_missing=tune_missing)
    if not Path(spec).exists():
        import difflib

        close = difflib.get_close_matches(spec, list(BASELINES) + ["optimal"], n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise FileNotFoundError(f"{spec}: not a run folder, and not a policy name{hint} "
                                f"(names: optimal, {', '.join(BASELINES)})")
    return load_sb3_policy(spec, which=which, fmt=fmt)


def optimum_available(fmt: str, params=None) -> bool:
    """Whether agents.optimal has a cached optimum of this format for this car."""
    try:
        load_optimum(fmt, params)
        return True
    except Exception:   # noqa: BLE001 - missing, other car, casadi missing: not available
        return False
