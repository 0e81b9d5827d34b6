"""Held-out evaluation of a policy on the circuit formats against the per-episode optimum
(docs/circuit_metrics.md).

Per episode (a condition seed: car, wind and gusts; ``agents.optimal.episode``):

* J*_c  the per-episode optimum's energy [Wh] (the car and the steady wind known in advance;
  ``--reference gusts``: the gusts too, so a lucky or unlucky day is not counted as a gap;
  ``steady-replayed``, ``gusts-replayed``: the lower of that J* and the energy its schedule
  spends in the full car, which the reduced model misjudges by up to 0.2 %);
* J     the policy's battery energy at the line [Wh], if it finished (else a DNF);
* G_c and NS_c of ``agents.evaluation.circuit_metrics``, NS_c against the adaptive cruise
  baseline (tuned on the nominal car) driven in the same episode.

A DNF (time limit, missed stop, crash) has no J: it counts in the finish rate, and its G_c and
NS_c are nan (left out of the means, IQMs and CIs, whose counts are reported); an episode
where the adaptive cruise did not finish has no NS_c for any policy. So a policy's G_c is over
the episodes it finished: read it together with its finish rate (a policy that gives up the
hard episodes looks better on G_c than it is; the table says how many episodes each mean has).

Rivals of a policy: (a) the circuit heuristics tuned on the nominal car
(``constant``, ``adaptive_cruise``, ``launch_cruise``, ``pulse_glide`` from the baseline
cache), (b) ``open_loop``: the nominal optimum's V / brake schedule recorded by its replay
(the paper's car: ``optimal.circuit.replay``; a freewheel car: the DP's pulses by
``optimal.freewheel.ScheduleDriver``), applied by the clock in the randomised episode.

Held-out seeds: ``HELD_OUT_START`` (1 000 000) onward, disjoint from training resets (run
seed + env index) and the training eval env (run seed + 10 000).

    python -m agents heldout --format SilesiaLap --seeds 1000000-1000019 --out runs/ev
    python -m agents heldout --format SilesiaStop --n 20 --policy path/to/model.zip
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

from agents.baselines import BASELINES, get_baseline
from agents.cache import json_default
from agents.drivers.policy import BasePolicy, FunctionPolicy, ObsDecoder, SB3Policy, SchedulePolicy
from agents.drivers.rollout import rollout
from agents.evaluation.circuit_metrics import MIN_HEADROOM, gap_c, headroom, ns_c, summarize
from agents.optimal.episode import HELD_OUT_START, episode_optimum, reference_Wh
from agents.optimal.freewheel import recorded_schedule
from agents.registry import load_sb3_policy
from agents.rl.experiment import ALGOS, load_model
from mvm_env import CarParams

CIRCUIT_BASELINES = ("constant", "adaptive_cruise", "launch_cruise", "pulse_glide")
OPEN_LOOP = "open_loop"                  # the nominal optimum's schedule, open loop
PLAN = "plan_tracker"                    # the nominal optimum's speed profile, closed loop
DEFAULT_RIVALS = CIRCUIT_BASELINES + (OPEN_LOOP, PLAN)
#: the per-episode optimum judged against: what it knows in advance
REFERENCES = {"steady": "(knows the car and the steady wind)",
              "gusts": "(knows the car, the steady wind and the gusts)",
              "steady-replayed": "(knows the car and the steady wind; the lower of J* and its "
                                 "schedule's energy in the full car)",
              "gusts-replayed": "(knows the gusts too; the lower of J* and its schedule's "
                                "energy in the full car, in the episode)"}
REPLAYED = "-replayed"


# --- policies ----------------------------------------------------------------------------------
def _sb3_zip(path):
    errors = []
    for algo in ALGOS:
        try:
            return SB3Policy(load_model(algo, Path(path)), name=Path(path).stem)
        except Exception as e:  # noqa: BLE001 - try the next algorithm class
            errors.append(f"{algo}: {type(e).__name__}")
    raise ValueError(f"{path}: not loadable by any of {', '.join(ALGOS)} ({'; '.join(errors)})")


def open_loop_policy(fmt, params=None, config=None, **optimum_kw) -> BasePolicy:
    """The nominal optimum's replayed schedule as a clock-driven policy (rival b)."""
    dec = ObsDecoder({**(config or {}), "format": fmt, **({"car": params} if params else {})})
    if dec.params.powertrain.freewheel:       # the DP's pulses, recorded by their driver

        V, M = recorded_schedule(fmt, dec.params, config)
        return SchedulePolicy(V, M, dec.control_dt, dec, name=OPEN_LOOP)
    optimum_kw["replay"] = True
    nom = episode_optimum(fmt, None, config, params=params, **optimum_kw)
    rp = nom.get("replay") or {}
    if "V" not in rp:
        raise ValueError(f"{fmt}: the nominal optimum has no replayed schedule (a failed "
                         f"replay: {rp.get('error', 'no replay')})")
    return SchedulePolicy(rp["V"], rp["M"], dec.control_dt, dec, name=OPEN_LOOP)


def resolve(spec, fmt, params=None, config=None, tune_missing=False,
            which="final") -> BasePolicy:
    """A policy from: a Policy, a callable obs -> action, a baseline name, ``open_loop``, an
    SB3 model .zip (no VecNormalize) or a run folder (``agents.registry``; ``which`` model:
    the final one by default, since a run on random conditions picks its "best" by single
    noisy evaluation episodes)."""
    if isinstance(spec, BasePolicy) or (hasattr(spec, "reset") and callable(spec)):
        return spec
    if callable(spec):
        return FunctionPolicy(spec, name=getattr(spec, "__name__", "function"))
    spec = str(spec)
    if spec == OPEN_LOOP:
        return open_loop_policy(fmt, params, config)

    if spec in BASELINES:
        # tuned on the nominal car and calm: the team's tuning, not the episode's
        return get_baseline(spec, fmt, params, {"format": fmt}, tune_missing=tune_missing)
    if spec.endswith(".zip"):
        return _sb3_zip(spec)

    return load_sb3_policy(spec, which=which, fmt=fmt)


# --- the harness -------------------------------------------------------------------------------
def evaluate(fmt="SilesiaLap", seeds=None, policies=(), *, rivals=DEFAULT_RIVALS, params=None,
             freewheel=False, config=None, solve_missing=False, tune_missing=False,
             min_headroom=MIN_HEADROOM, n_boot=2000, optimum_kw=None, reference="steady",
             log=print) -> dict:
    """Every policy (and the rivals) on the held-out seeds: per-episode rows and per-policy
    summaries (module docstring). params: the nominal car; the episodes randomise it.
    optimum_kw: passed to ``episode_optimum`` (settings, replay: tests use coarse grids).
    reference: the per-episode optimum judged against, or a list of them (the first gives
    ``rows`` and ``episodes``; each one ``judged[name]``): "steady" knows the car and the
    steady wind (the steady J*_c), "gusts" the gusts too (``REFERENCES``)."""
    refs = (reference,) if isinstance(reference, str) else tuple(reference)
    for r in refs:
        if r not in REFERENCES:
            raise ValueError(f"reference = {r!r}: must be one of {', '.join(REFERENCES)}")
    if freewheel:
        params = (params or CarParams()).replace(freewheel=True)
    seeds = list(seeds if seeds is not None else range(HELD_OUT_START, HELD_OUT_START + 20))
    base = {**(config or {}), "format": fmt}
    cfg = {**base, "randomize": True, **({"car": params} if params is not None else {})}
    t0 = time.perf_counter()
    okw = dict(optimum_kw or {})
    opts = {r: [episode_optimum(fmt, s, config, params=params, solve=solve_missing, log=log,
                                **{**okw, "gusts": r.startswith("gusts"),
                                   **({"replay": True} if r.endswith(REPLAYED) else {})})
                for s in seeds] for r in refs}
    names, pols, notes = [], [], {}
    want = list(policies) + [r for r in rivals if r not in policies]
    if "adaptive_cruise" not in want:
        want.append("adaptive_cruise")              # J_ac: NS_c's reference
    for spec in want:
        try:
            pol = (open_loop_policy(fmt, params, config, **okw) if spec == OPEN_LOOP else
                   resolve(spec, fmt, params, config, tune_missing=tune_missing))
        except (ValueError, KeyError, FileNotFoundError) as e:
            if spec in rivals:
                notes[str(spec)] = str(e)
                log(f"[{fmt}] rival {spec} left out: {e}")
                continue
            raise
        names.append(pol.name if not isinstance(spec, str) or spec.endswith(".zip")
                     or "/" in spec else spec)
        pols.append(pol)
    results = {}
    for name, pol in zip(names, pols):
        r = rollout(pol, cfg, seeds=seeds)["race"]
        fin = np.asarray(r["finished"], bool)
        J = np.where(fin, np.asarray(r["energy_Wh"], float), np.nan)
        results[name] = {"finished": fin, "J": J, "race": r}
    if "adaptive_cruise" not in results:
        raise ValueError(f"{fmt}: no adaptive_cruise baseline ({notes.get('adaptive_cruise')})"
                         "; NS_c needs it")
    J_star = {r: np.array([reference_Wh(o, r.endswith(REPLAYED)) for o in opts[r]])
              for r in refs}
    judged, per_ep = {}, {}
    for r in refs:
        judged[r], per_ep[r] = _judge(results, J_star[r], min_headroom, n_boot, len(seeds))
    main = per_ep[refs[0]]
    episodes = []
    for j, s in enumerate(seeds):
        o = opts[refs[0]][j]
        ep = {"seed": s, "J_star_Wh": float(J_star[refs[0]][j]), "headroom_ac": main["h"][j],
              "known": o["known"], "status": o["status"],
              "J_star_Wh_by_reference": {r: float(J_star[r][j]) for r in refs}}
        rp = o.get("replay") or {}
        if "steady" in rp:
            ep["replay_steady_Wh"] = rp["steady"]["energy_Wh"] if rp["steady"]["finished"] \
                else math.nan
            ep["replay_gap"] = rp.get("gap")
            e2 = rp.get("episode") or {}
            ep["replay_episode_Wh"] = e2.get("energy_Wh") if e2.get("finished") else math.nan
        for name in names:
            res = results[name]
            ep[name] = {"J_Wh": float(res["J"][j]), "finished": bool(res["finished"][j]),
                        "dnf_reason": res["race"]["dnf_reason"][j],
                        "G_c": float(main["G"][name][j]), "NS_c": float(main["NS"][name][j])}
        episodes.append(ep)
    out = {"format": fmt, "freewheel": bool(freewheel), "reference": refs[0], "seeds": seeds,
           "min_headroom": min_headroom, **judged[refs[0]], "judged": judged,
           "episodes": episodes, "notes": notes, "seconds": time.perf_counter() - t0}
    return out


def _judge(results: dict, J_star, min_headroom, n_boot, n_episodes) -> tuple:
    """Per-policy G_c, NS_c and overspend against one J*_c per episode: (the summary rows and
    J* statistics, the per-episode {G, NS: {policy: array}, h: headroom})."""
    J_ac = results["adaptive_cruise"]["J"]
    h = headroom(J_ac, J_star)
    rows, G_all, NS_all = [], {}, {}
    for name, res in results.items():
        G = G_all[name] = gap_c(res["J"], J_star)
        NS = NS_all[name] = ns_c(res["J"], J_ac, J_star, min_headroom)
        fin = res["finished"]
        rows.append({"policy": name, "episodes": n_episodes,
                     "finish_rate": float(fin.mean()), "G_c": summarize(G, n_boot),
                     "NS_c": summarize(NS, n_boot),
                     "overspend": summarize((res["J"] - J_star) / J_star, n_boot),
                     "signed_gap_mean": float(np.nanmean((res["J"] - J_star) / J_star))
                     if fin.any() else math.nan,
                     "energy_Wh_mean": float(np.nanmean(res["J"])) if fin.any() else math.nan,
                     "dnf_reasons": sorted({str(x) for x, f in zip(res["race"]["dnf_reason"],
                                                                   fin) if not f})})
    return {"rows": rows, "J_star": summarize(J_star, n_boot),
            "J_star_range": [float(np.min(J_star)), float(np.max(J_star))],
            "headroom_ac": summarize(h, n_boot), "ns_eligible": int(np.sum(h >= min_headroom))
            }, {"G": G_all, "NS": NS_all, "h": [float(x) for x in h]}


def _ci(s, key, scale=100.0, fmt="{:.2f}"):
    v, (lo, hi) = s[key], s[key + "_ci"]
    if not math.isfinite(v):
        return "-"
    return f"{fmt.format(scale * v)} [{fmt.format(scale * lo)}, {fmt.format(scale * hi)}]"


def table(result: dict) -> str:
    """The per-policy markdown table, one per reference judged against."""
    refs = list(result.get("judged") or {result.get("reference", "steady"): result})
    return "\n\n".join(_table(result, r, result.get("judged", {}).get(r, result))
                       for r in refs)


def _table(result: dict, ref: str, judged: dict) -> str:
    js = judged["J_star"]
    lines = [f"{result['format']}{' (freewheel car)' if result['freewheel'] else ''}: "
             f"{len(result['seeds'])} held-out episodes (seeds {result['seeds'][0]}.."
             f"{result['seeds'][-1]}); J*_c {REFERENCES[ref]} mean {js['mean']:.3f} Wh (range "
             f"{judged['J_star_range'][0]:.3f}-{judged['J_star_range'][1]:.3f}); NS_c on "
             f"{judged['ns_eligible']} episodes with headroom >= "
             f"{100 * result['min_headroom']:.0f} %", "",
             "| policy | finish | mean G_c % [95 % CI] | IQM G_c % [95 % CI] | "
             "mean (J - J*_c) / J*_c % [95 % CI] | n | mean NS_c [95 % CI] | "
             "IQM NS_c [95 % CI] | n | energy Wh |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in judged["rows"]:
        g, n, o = r["G_c"], r["NS_c"], r["overspend"]
        e = r["energy_Wh_mean"]
        lines.append(f"| {r['policy']} | {100 * r['finish_rate']:.0f} % | {_ci(g, 'mean')} | "
                     f"{_ci(g, 'iqm')} | {_ci(o, 'mean')} | {g['n']} | "
                     f"{_ci(n, 'mean', 1.0, '{:.3f}')} | {_ci(n, 'iqm', 1.0, '{:.3f}')} | "
                     f"{n['n']} | {'-' if not math.isfinite(e) else f'{e:.3f}'} |")
    for k, v in result.get("notes", {}).items():
        lines.append(f"\n({k}: {v})")
    return "\n".join(lines)


def write_result(result: dict, out) -> Path:
    """eval.json (every episode and row) and table.md into the folder out; prints the table."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "eval.json").write_text(json.dumps(result, indent=1, default=json_default))
    (out / "table.md").write_text(table(result) + "\n")
    print(table(result))
    return out
