"""The driver's table of a LapPlan: what to do where, how fast, and when to be there.

Segments: runs of one action (drive / coast / glide / brake); a drive run is split where its
voltage leaves a band of +-``dV`` around the run's mean, so "drive at X V" is a throttle a
driver can hold; runs shorter than ``min_len`` merge into a neighbour (the longer one, or the
one with the same action), so the table stays readable, except a run of another action than
both neighbours that spends more than ``keep_Wh`` (a short pulse is kept). The segments cover
the lap from 0 to its length without gaps (a test checks it). Corner targets: the plan's speed
at each corner's turn-in, apex and exit, against the grip limit sqrt(c1 g R) at the apex.
Checkpoints: the lap time at the corners and at the line.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from agents.design.race_plan.plans import DRIVE, LapPlan

KMH = 3.6


def _runs(labels) -> list:
    """[start, end) index runs of equal labels."""
    out, a = [], 0
    for k in range(1, len(labels) + 1):
        if k == len(labels) or labels[k] != labels[a]:
            out.append([a, k, labels[a]])
            a = k
    return out


def _split_drive(plan: LapPlan, runs, dV):
    out = []
    for a, b, lab in runs:
        if lab != DRIVE:
            out.append([a, b, lab])
            continue
        k0, acc, n = a, 0.0, 0
        for k in range(a, b):
            V = float(plan.V[k])
            if n and abs(V - acc / n) > dV:
                out.append([k0, k, lab])
                k0, acc, n = k, 0.0, 0
            acc, n = acc + V, n + 1
        out.append([k0, b, lab])
    return out


def _mean_V(plan: LapPlan, run) -> float:
    """Distance-weighted mean voltage over the driving steps of a run."""
    a, b = run[0], run[1]
    w = np.diff(plan.x[a:b + 1]) * (plan.action[a:b] == DRIVE)
    return float(np.sum(plan.V[a:b] * w) / w.sum()) if w.sum() > 0 else 0.0


def _merge_short(plan: LapPlan, runs, min_len, keep_Wh, dV):
    x = plan.x
    length = lambda r: x[r[1]] - x[r[0]]   # noqa: E731
    kept = set()                           # (start, end) of short pulses that stay

    def candidates():
        return [j for j in range(len(runs)) if length(runs[j]) < min_len
                and (runs[j][0], runs[j][1]) not in kept]

    while len(runs) > 1 and candidates():
        i = min(candidates(), key=lambda j: length(runs[j]))
        nb = [j for j in (i - 1, i + 1) if 0 <= j < len(runs)]
        same = [j for j in nb if runs[j][2] == runs[i][2]]
        if not same and plan.E[runs[i][0]:runs[i][1]].sum() > keep_Wh * 3600.0:
            kept.add((runs[i][0], runs[i][1]))   # a real pulse: kept, however short
            continue
        j = max(same or nb, key=lambda q: length(runs[q]))
        a, b = min(runs[i][0], runs[j][0]), max(runs[i][1], runs[j][1])
        lab = runs[j][2] if length(runs[j]) >= length(runs[i]) else runs[i][2]
        runs[min(i, j)] = [a, b, lab]
        del runs[max(i, j)]
        # neighbours that now share an action (drive: and its band) become one
        k = 0
        while k < len(runs) - 1:
            if runs[k][2] == runs[k + 1][2] and (runs[k][2] != DRIVE or abs(
                    _mean_V(plan, runs[k]) - _mean_V(plan, runs[k + 1])) <= dV):
                runs[k][1] = runs[k + 1][1]
                del runs[k + 1]
            else:
                k += 1
    return runs


def segments(plan: LapPlan, min_len=20.0, dV=1.5, keep_Wh=0.05) -> list:
    """The driver's segments (dicts, SI units; see the module doc)."""
    runs = _merge_short(plan, _split_drive(plan, _runs(list(plan.action)), dV), min_len,
                        keep_Wh, dV)
    dx = np.diff(plan.x)
    out = []
    for a, b, lab in runs:
        drive = plan.action[a:b] == DRIVE
        w = dx[a:b] * drive
        V = float(np.sum(plan.V[a:b] * w) / w.sum()) if w.sum() > 0 else 0.0
        I = float(np.sum(plan.I[a:b] * w) / w.sum()) if w.sum() > 0 else 0.0
        out.append(dict(from_m=float(plan.x[a]), to_m=float(plan.x[b]), action=lab,
                        V_set=V if lab == DRIVE else 0.0, I_mean=I if lab == DRIVE else 0.0,
                        V_min=float(plan.V[a:b][drive].min()) if drive.any() else 0.0,
                        V_max=float(plan.V[a:b][drive].max()) if drive.any() else 0.0,
                        drive_share=float(w.sum() / dx[a:b].sum()),
                        v_start=float(plan.v[a]), v_end=float(plan.v[b]),
                        t_start=float(plan.t[a]), t_end=float(plan.t[b]),
                        E_Wh=float(plan.E[a:b].sum() / 3600.0)))
    return out


def describe_action(seg) -> str:
    if seg["action"] == DRIVE:
        return f"drive at {seg['V_set']:.1f} V"
    return {"coast": "coast (0 V)", "glide": "freewheel glide (0 V)", "brake": "brake"}.get(
        seg["action"], seg["action"])


def corner_targets(plan: LapPlan, corners, c1: float) -> list:
    """Per corner the plan's speed at turn-in, apex, exit and its max inside, the grip limit
    speed at the apex, and the lateral acceleration used there."""
    out = []
    for c in corners:
        inside = (plan.x >= c.s_in) & (plan.x <= c.s_out)
        v_max = float(plan.v[inside].max()) if inside.any() else float(np.interp(
            c.s_apex, plan.x, plan.v))
        v_apex = float(np.interp(c.s_apex, plan.x, plan.v))
        out.append(dict(corner=c.name, direction=c.direction, from_m=c.s_in, apex_m=c.s_apex,
                        to_m=c.s_out, radius_m=c.radius, turn_deg=c.turn_deg,
                        v_in=float(np.interp(c.s_in, plan.x, plan.v)), v_apex=v_apex,
                        v_out=float(np.interp(c.s_out, plan.x, plan.v)), v_max_in=v_max,
                        v_grip=c.v_grip(c1), a_lat_g=v_apex ** 2 / c.radius / 9.81))
    return out


def checkpoints(plan: LapPlan, corners) -> list:
    """Lap time at each corner's turn-in and at the line."""
    pts = [(f"{c.name} turn-in", c.s_in) for c in corners] + [("lap line", plan.x[-1])]
    return [dict(landmark=n, at_m=float(s), t=float(np.interp(s, plan.x, plan.t)),
                 v=float(np.interp(s, plan.x, plan.v))) for n, s in pts]


def markdown(plan: LapPlan, segs, ctargets, cps) -> str:
    title = (f"### {'Paper car' if plan.car == 'paper' else 'Freewheel car'}, {plan.lap} "
             f"({plan.solver}): {plan.Wh:.2f} Wh, {plan.T:.1f} s")
    L = [title, "", "| # | from-to [m] | action | speed start -> end [km/h] | lap time at start "
         "[s] | energy [Wh] |", "|---|---|---|---|---|---|"]
    for i, s in enumerate(segs, 1):
        act = describe_action(s)
        if s["action"] == DRIVE and plan.car == "freewheel":
            # the pulse holds the current; the voltage rises with the speed (the EMF ~ I omega)
            act = (f"pulse: hold {s['I_mean']:.0f} A (voltage {s['V_min']:.0f} -> "
                   f"{s['V_max']:.0f} V, mean {s['V_set']:.0f} V)")
        elif s["action"] == DRIVE:
            act += f" ({s['I_mean']:.0f} A" + (f", {s['V_min']:.0f}-{s['V_max']:.0f} V"
                                               if s["V_max"] - s["V_min"] > 0.5 else "") + ")"
        L.append(f"| {i} | {s['from_m']:.0f}-{s['to_m']:.0f} | {act} | "
                 f"{KMH * s['v_start']:.1f} -> {KMH * s['v_end']:.1f} | {s['t_start']:.1f} | "
                 f"{s['E_Wh']:.2f} |")
    L += ["", "| corner | from-apex-to [m] | radius [m] | target speed in / apex / out [km/h] "
          "| grip limit at apex [km/h] | lateral [g] |", "|---|---|---|---|---|---|"]
    for c in ctargets:
        L.append(f"| {c['corner']} ({c['direction']}, {c['turn_deg']:.0f} deg) | "
                 f"{c['from_m']:.0f}-{c['apex_m']:.0f}-{c['to_m']:.0f} | {c['radius_m']:.0f} | "
                 f"{KMH * c['v_in']:.1f} / {KMH * c['v_apex']:.1f} / {KMH * c['v_out']:.1f} | "
                 f"{KMH * c['v_grip']:.0f} | {c['a_lat_g']:.2f} |")
    L += ["", "| checkpoint | at [m] | lap time [s] | speed [km/h] |", "|---|---|---|---|"]
    for p in cps:
        L.append(f"| {p['landmark']} | {p['at_m']:.0f} | {p['t']:.1f} | {KMH * p['v']:.1f} |")
    return "\n".join(L) + "\n"


def write_csv(path, segs, ctargets, cps) -> Path:
    """One CSV: segments, then corners, then checkpoints (a 'kind' column tells them apart)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    cols = ["kind", "name", "from_m", "to_m", "action", "V_set_V", "I_mean_A", "v_start_kmh",
            "v_end_kmh", "t_start_s", "E_Wh", "v_grip_kmh", "radius_m"]
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for i, s in enumerate(segs, 1):
            w.writerow(["segment", i, f"{s['from_m']:.1f}", f"{s['to_m']:.1f}", s["action"],
                        f"{s['V_set']:.2f}", f"{s['I_mean']:.1f}", f"{KMH * s['v_start']:.2f}",
                        f"{KMH * s['v_end']:.2f}", f"{s['t_start']:.2f}", f"{s['E_Wh']:.4f}",
                        "", ""])
        for c in ctargets:
            w.writerow(["corner", c["corner"], f"{c['from_m']:.1f}", f"{c['to_m']:.1f}",
                        c["direction"], "", "", f"{KMH * c['v_in']:.2f}",
                        f"{KMH * c['v_out']:.2f}", "", "", f"{KMH * c['v_grip']:.1f}",
                        f"{c['radius_m']:.1f}"])
        for p in cps:
            w.writerow(["checkpoint", p["landmark"], f"{p['at_m']:.1f}", "", "", "", "",
                        f"{KMH * p['v']:.2f}", "", f"{p['t']:.2f}", "", "", ""])
    return path
