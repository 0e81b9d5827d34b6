"""Reproduce the paper's Figures 17-21 (section 5) with the default car.

    python -m agents paper --out figures/              # the paper's model forms (IX, R_batt)
    python -m agents paper --out figures/ --model v2   # the whole-car balance, buck chopper

writes fig17..fig21 as PNG (needs the ``plot`` extra: ``pip install -e ".[plot]"``) and their
data as CSV (``make_figures``) and prints a summary (``summary``). The functions that compute
the data do not need matplotlib:

    >>> launch(8.0)                  # Fig 17/19: full voltage from exact rest, Telemetry
    >>> spin_metrics(launch(8.0))    # spin phase, re-grip time, the tractive-force spike
    >>> onset_ratio()                # Fig 17: smallest i12 at which the rear wheels spin
    >>> accel_brake()                # Fig 20/21: 5 s full voltage, then 5 s braking

Wheel spin (the paper's explanation of the Figure 17 peak, made precise here). The tyre's
friction coefficient mu(slip) (Pacejka, section 3.2) has its maximum c1 at the slip
``s_peak = peak_slip()`` (0.101 with the paper's coefficients). Below s_peak the tyre grips:
more slip gives more force, the wheel settles. Above it more slip gives less force, so once
the wheel torque exceeds the grip limit the slip runs away to ~0.9 (spin) and the tractive
force drops to the sliding value (mu ~ 0.74). As the car gains speed the slip falls back
through s_peak, mu passes its maximum and F_tb shows a sharp spike (re-grip), then falls
with the motor torque. We say **the wheels spin at launch** when the rear slip slip_b exceeds
s_peak at any integration step of the first second from exact rest at full voltage, and
**the onset ratio** is the smallest i12 at which they do (bisection on i12; max slip_b
grows with i12). Just above the onset the slip overshoots s_peak for a few ms and recovers,
because the motor torque starts to fall as the rotor speeds up; about 0.03 higher it runs
away to ~0.8 (``summary`` prints both sides). With the default car i12* = 3.77: a
quasi-static estimate (stall torque eta i12 M_motor(I_stall) against c1 F_nb R) gives ~3.6,
the difference is the share of the torque that accelerates the rotor and the wheels.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mvm_env.params import CarParams
from mvm_env.physics import DEFAULT_DT
from mvm_env.physics.tyre import pacejka
from mvm_env.simulate import Telemetry, simulate

RATIOS = (4.0, 6.0, 8.0)        # the paper's Figure 17/18 shows three ratios, 8 among them
SPIN_WINDOW = 1.0               # [s] launch window of the spin criterion
V_STOP = 1e-3                   # [m/s] "stopped": after the wheels stop, v decays exponentially
M_BRAKE = 500.0                 # [N*m] default brake torque of Fig 20/21 (see accel_brake)
FIGURES = ("fig17_tractive_force", "fig18_velocity", "fig19_normal_forces",
           "fig20_velocity_braking", "fig21_voltage_brake")


def peak_slip(params: CarParams | None = None) -> float:
    """Slip (fraction) at which the Pacejka mu(slip) is largest, on (0, 1]."""
    t = (params or CarParams.paper()).tyre
    s = np.linspace(1e-4, 1.0, 20001)
    mu = np.array([pacejka(x, t.c1, t.c2, t.c3, t.c4) for x in s])
    j = int(np.argmax(mu))
    lo, hi = s[max(j - 1, 0)], s[min(j + 1, len(s) - 1)]
    for _ in range(60):                     # golden-section refinement of the grid maximum
        a = hi - 0.618034 * (hi - lo)
        b = lo + 0.618034 * (hi - lo)
        if pacejka(a, t.c1, t.c2, t.c3, t.c4) >= pacejka(b, t.c1, t.c2, t.c3, t.c4):
            hi = b
        else:
            lo = a
    return float(0.5 * (lo + hi))


def launch(i12: float, duration: float = 3.0, record_dt: float = 1e-3,
           params: CarParams | None = None, dt: float | None = None) -> Telemetry:
    """Full voltage V_batt from exact rest with gear ratio i12 (Figures 17, 18, 19)."""
    params = (params or CarParams.paper()).replace(i12=float(i12))
    return simulate(duration, params.battery.V_batt, params=params, dt=dt,
                    control_dt=record_dt, record_dt=record_dt)


@dataclass(frozen=True)
class SpinMetrics:
    """What happens to the rear tyre during a launch (see the module docstring)."""

    s_peak: float          # slip of peak mu
    max_slip: float        # max slip_b over the run
    spins: bool            # slip_b > s_peak at some sample
    t_spin: float          # first sample with slip_b > s_peak [s] (nan if none)
    t_grip: float          # first later sample with slip_b <= s_peak again [s] (nan if none)
    plateau: float         # median F_tb while spinning [N] (sliding friction; nan if none)
    spike: float           # max F_tb within 0.1 s of t_grip [N] (nan if no re-grip)
    t_spike: float         # its time [s]
    dip: float             # min F_tb within 0.2 s after the spike [N]
    rebound: float         # largest rise of F_tb after its first local max, as a fraction

    @property
    def has_spike(self) -> bool:
        """Spin, re-grip, a peak >= 10 % above the sliding plateau, then a >= 10 % dip."""
        return (self.spins and math.isfinite(self.spike) and self.spike >= 1.1 * self.plateau
                and self.dip <= 0.9 * self.spike)


def spin_metrics(tel: Telemetry, s_peak: float | None = None) -> SpinMetrics:
    """Spin phase, re-grip and tractive-force spike of a launch ``tel``."""
    s_peak = peak_slip(tel.params) if s_peak is None else s_peak
    t, s, F = tel.t, tel.slip_b, tel.F_tb
    # F_tb rises while the current builds up; after its first local max a tyre that keeps
    # gripping only loses force (the motor torque falls with speed): any rise is the spike.
    k0 = int(np.argmax(np.diff(F) <= 0.0)) if len(F) > 1 else 0
    tail = F[k0:]
    low = np.maximum(np.minimum.accumulate(tail), 1e-9)
    rebound = float(np.max(tail / low) - 1.0)
    nan = math.nan
    above = np.nonzero(s > s_peak)[0]
    if len(above) == 0:
        return SpinMetrics(s_peak, float(s.max()), False, nan, nan, nan, nan, nan, nan, rebound)
    j0 = above[0]
    back = np.nonzero(s[j0:] <= s_peak)[0]
    if len(back) == 0:
        return SpinMetrics(s_peak, float(s.max()), True, float(t[j0]), nan,
                           float(np.median(F[j0:])), nan, nan, nan, rebound)
    j1 = j0 + back[0]
    plateau = float(np.median(F[j0:j1]))
    win = (t >= t[j1] - 0.1) & (t <= t[j1] + 0.1)
    js = int(np.nonzero(win)[0][np.argmax(F[win])])
    after = (t > t[js]) & (t <= t[js] + 0.2)
    dip = float(F[after].min()) if after.any() else nan
    return SpinMetrics(s_peak, float(s.max()), True, float(t[j0]), float(t[j1]), plateau,
                       float(F[js]), float(t[js]), dip, rebound)


def max_launch_slip(i12: float, params: CarParams | None = None,
                    window: float = SPIN_WINDOW) -> float:
    """Largest rear slip over the first ``window`` seconds, sampled at every RK4 step."""
    tel = launch(i12, duration=window, record_dt=DEFAULT_DT, params=params)
    return float(tel.slip_b.max())


def spins(i12: float, params: CarParams | None = None, window: float = SPIN_WINDOW) -> bool:
    """True if the rear wheels spin at launch with ratio i12 (slip_b > peak_slip())."""
    return max_launch_slip(i12, params, window) > peak_slip(params)


@dataclass(frozen=True)
class Onset:
    """Result of ``onset_ratio``: the rear wheels grip at ``lo`` and spin at ``hi``."""

    ratio: float           # midpoint of the final bracket
    lo: float
    hi: float
    s_peak: float
    max_slip_lo: float     # max slip_b at lo (< s_peak)
    max_slip_hi: float     # max slip_b at hi (> s_peak)


def onset_ratio(params: CarParams | None = None, lo: float = 1.0, hi: float = 8.0,
                tol: float = 1e-3) -> Onset:
    """Smallest gear ratio at which the rear wheels spin at launch, by bisection on i12."""
    if not (math.isfinite(tol) and tol > 0):
        raise ValueError(f"tol = {tol}: must be > 0")
    s_peak = peak_slip(params)
    s_lo, s_hi = max_launch_slip(lo, params), max_launch_slip(hi, params)
    if s_lo > s_peak:
        raise ValueError(f"lo = {lo}: the rear wheels already spin there (max slip_b "
                         f"{s_lo:.3f} > s_peak {s_peak:.3f}); lo must be a ratio that grips")
    if s_hi <= s_peak:
        raise ValueError(f"hi = {hi}: the rear wheels grip there (max slip_b {s_hi:.3f} <= "
                         f"s_peak {s_peak:.3f}); hi must be a ratio that spins")
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        s_mid = max_launch_slip(mid, params)
        if s_mid > s_peak:
            hi, s_hi = mid, s_mid
        else:
            lo, s_lo = mid, s_mid
    return Onset(0.5 * (lo + hi), lo, hi, s_peak, s_lo, s_hi)


def accel_brake(M_brake: float = M_BRAKE, t_accel: float = 5.0, t_brake: float = 5.0,
                params: CarParams | None = None, record_dt: float = 1e-3) -> Telemetry:
    """Figures 20/21: full voltage for t_accel, then V = 0 and brake torque M_brake for t_brake.

    The default 500 N*m is the largest round torque at which no wheel locks with the default
    car (front share 0.6): above ~522 N*m the front wheels lock (slip_f = -1), the front tyres
    slide at mu ~ 0.74 instead of gripping near 0.9 and the stop gets longer; at
    M_brake_max = 550 N*m it takes ~1.52 s / 8.1 m instead of ~1.46 s / 7.7 m.
    """
    params = params or CarParams.paper()
    n_acc, n_brk = round(t_accel / record_dt), round(t_brake / record_dt)
    V = np.r_[np.full(n_acc, params.battery.V_batt), np.zeros(n_brk)]
    M = np.r_[np.zeros(n_acc), np.full(n_brk, float(M_brake))]
    return simulate((n_acc + n_brk) * record_dt, V, M, params=params, control_dt=record_dt,
                    record_dt=record_dt)


@dataclass(frozen=True)
class Stop:
    t_brake: float         # brake onset [s]
    v_brake: float         # speed at brake onset [m/s]
    time: float            # from brake onset to v < V_STOP [s] (nan if it never stops)
    distance: float        # covered meanwhile [m]
    min_slip_f: float      # most negative slips while v > 0.5 m/s (-1: wheel locked)
    min_slip_b: float


def stop_metrics(tel: Telemetry, t_brake: float = 5.0) -> Stop:
    j0 = int(np.argmin(np.abs(tel.t - t_brake)))
    stopped = np.nonzero((tel.t >= tel.t[j0]) & (tel.v < V_STOP))[0]
    moving = (tel.t >= tel.t[j0]) & (tel.v > 0.5)
    if len(stopped):
        j1 = stopped[0]
        time, dist = float(tel.t[j1] - tel.t[j0]), float(tel.x[j1] - tel.x[j0])
    else:
        time = dist = math.nan
    return Stop(float(tel.t[j0]), float(tel.v[j0]), time, dist,
                float(tel.slip_f[moving].min()), float(tel.slip_b[moving].min()))


# --- files ---------------------------------------------------------------------------------
def _write_csv(path: Path, cols: dict) -> None:
    names = list(cols)
    with open(path, "w", newline="") as fh:
        wr = csv.writer(fh)
        wr.writerow(names)
        for row in zip(*[np.asarray(cols[n], dtype=float) for n in names]):
            wr.writerow([f"{v:.7g}" for v in row])


def _figure_class():
    try:
        from matplotlib.figure import Figure
    except ImportError as e:
        raise ImportError("agents.design.paper_figures needs matplotlib to draw figures; "
                          'install the "plot" extra: pip install -e ".[plot]"') from e
    return Figure


def _style(i12):
    # 6 and 8 slide at the same friction and re-grip within 3 ms: dash 6 so both show
    return {"ls": "--", "lw": 1.4, "zorder": 3} if i12 == 6.0 else {"lw": 1.2}


def _label(i12, ratios, onset):
    below = f" (just below the onset {onset.ratio:.3f})" if i12 == ratios[0] else ""
    return f"i12 = {i12:g}{below}"


def compute(params: CarParams | None = None, M_brake: float = M_BRAKE) -> dict:
    """All data of Figures 17-21 and the summary numbers (no plotting)."""
    params = params or CarParams.paper()
    onset = onset_ratio(params)
    i_onset = math.floor(onset.lo * 100) / 100       # just below the onset: grips
    ratios = (i_onset,) + RATIOS
    short = {r: launch(r, 3.0, 1e-3, params) for r in ratios}
    long = {r: launch(r, 20.0, 1e-2, params) for r in ratios}
    normal = launch(8.0, 10.0, 1e-3, params)
    brake = accel_brake(M_brake, params=params)
    brake_max = accel_brake(params.brakes.M_brake_max, params=params)
    return {"params": params, "onset": onset, "ratios": ratios, "short": short, "long": long,
            "normal": normal, "brake": brake, "M_brake": M_brake,
            "spin8": spin_metrics(short[8.0]), "stop": stop_metrics(brake),
            "stop_max": stop_metrics(brake_max)}


def write_csvs(data: dict, out: Path) -> list[Path]:
    short, long, ratios = data["short"], data["long"], data["ratios"]
    r0 = ratios[0]
    files = []
    cols = {"t": short[r0].t}
    for r in ratios:
        cols[f"F_tb_i12_{r:g}"] = short[r].F_tb
    for r in ratios:
        cols[f"slip_b_i12_{r:g}"] = short[r].slip_b
    files.append((FIGURES[0], cols))
    cols = {"t": long[r0].t} | {f"v_i12_{r:g}": long[r].v for r in ratios}
    files.append((FIGURES[1], cols))
    n = data["normal"]
    F_nf0, F_nb0 = _static_road_loads(data["params"])
    files.append((FIGURES[2], {"t": n.t, "F_nf": n.F_nf, "F_nb": n.F_nb, "N_f": n.N_f,
                               "N_b": n.N_b, "F_nf_static": np.full(len(n.t), F_nf0),
                               "F_nb_static": np.full(len(n.t), F_nb0)}))
    b = data["brake"]
    files.append((FIGURES[3], {"t": b.t, "x": b.x, "v": b.v, "slip_f": b.slip_f,
                               "slip_b": b.slip_b}))
    files.append((FIGURES[4], {"t": b.t, "V": b.V, "M_brake": b.M_brakef + b.M_brakeb,
                               "I": b.I}))
    paths = []
    for name, c in files:
        p = out / f"{name}.csv"
        _write_csv(p, c)
        paths.append(p)
    return paths


def _static_road_loads(params):
    N_f0, N_b0 = params.static_normal_loads()
    g = params.body.g
    return N_f0 + 2 * params.front_wheels.m_f * g, N_b0 + 2 * params.rear_wheels.m_b * g


def plot_figures(data: dict, out: Path, dpi: int = 100) -> list[Path]:
    Figure = _figure_class()
    short, long, ratios = data["short"], data["long"], data["ratios"]
    onset, m8 = data["onset"], data["spin8"]
    paths = []

    def save(fig, name):
        fig.tight_layout()
        p = out / f"{name}.png"
        fig.savefig(p, dpi=dpi)
        paths.append(p)

    fig = Figure(figsize=(6.4, 4.0))
    ax = fig.add_subplot()
    for r in ratios:
        ax.plot(short[r].t, short[r].F_tb, **_style(r), label=_label(r, ratios, onset))
    if math.isfinite(m8.spike):
        ax.annotate(f"spin, then grip: {m8.spike:.0f} N at {m8.t_spike:.2f} s (i12 = 8)",
                    (m8.t_spike, m8.spike), (m8.t_spike + 0.3, m8.spike - 30),
                    arrowprops={"arrowstyle": "->"}, fontsize=9)
    ax.set(xlabel="t [s]", ylabel="F_tb [N]", xlim=(0, 3), ylim=(0, None),
           title="Fig. 17: tractive force on the back wheels, full voltage from rest")
    ax.legend(loc="lower left", fontsize=8)
    ax.grid(alpha=0.3)
    save(fig, FIGURES[0])

    fig = Figure(figsize=(6.4, 4.0))
    ax = fig.add_subplot()
    for r in ratios:
        ax.plot(long[r].t, long[r].v * 3.6, **_style(r), label=_label(r, ratios, onset))
    ax.set(xlabel="t [s]", ylabel="v [km/h]", xlim=(0, 20), ylim=(0, None),
           title="Fig. 18: velocity for different gear ratios")
    ax.legend(loc="lower right", fontsize=8)
    ax.grid(alpha=0.3)
    save(fig, FIGURES[1])

    n = data["normal"]
    F_nf0, F_nb0 = _static_road_loads(data["params"])
    fig = Figure(figsize=(6.4, 4.0))
    ax = fig.add_subplot()
    lf, = ax.plot(n.t, n.F_nf, lw=1.2, label="F_nf (front)")
    lb, = ax.plot(n.t, n.F_nb, lw=1.2, label="F_nb (back)")
    ax.axhline(F_nf0, color=lf.get_color(), ls="--", lw=0.9, label=f"static {F_nf0:.0f} N")
    ax.axhline(F_nb0, color=lb.get_color(), ls="--", lw=0.9, label=f"static {F_nb0:.0f} N")
    ax.set(xlabel="t [s]", ylabel="normal force [N]", xlim=(0, n.t[-1]),
           title="Fig. 19: normal road forces, i12 = 8, full voltage from rest")
    ax.legend(loc="center right", fontsize=8)
    ax.grid(alpha=0.3)
    save(fig, FIGURES[2])

    b, st = data["brake"], data["stop"]
    fig = Figure(figsize=(6.4, 4.0))
    ax = fig.add_subplot()
    ax.plot(b.t, b.v * 3.6, lw=1.2, color="C0")
    ax.axvline(st.t_brake, color="0.5", ls=":", lw=0.9)
    ax.set(xlabel="t [s]", ylabel="v [km/h]", xlim=(0, b.t[-1]), ylim=(0, None),
           title=f"Fig. 20: 5 s full voltage, then 5 s braking ({data['M_brake']:g} N·m)")
    if math.isfinite(st.time):
        ax.annotate(f"stops in {st.time:.2f} s, {st.distance:.1f} m",
                    (st.t_brake + st.time, 0.0), (st.t_brake + st.time + 0.4, 10.0),
                    arrowprops={"arrowstyle": "->"})
    ax.grid(alpha=0.3)
    save(fig, FIGURES[3])

    fig = Figure(figsize=(6.4, 4.0))
    ax = fig.add_subplot()
    ax.plot(b.t, b.V, lw=1.4, color="C0", label="supply voltage V")
    V_max = data["params"].battery.V_batt
    ax.set(xlabel="t [s]", ylabel="V [V]", xlim=(0, b.t[-1]), ylim=(-V_max / 30, V_max * 1.18),
           title="Fig. 21: supply voltage and braking torque")
    ax2 = ax.twinx()
    ax2.plot(b.t, b.M_brakef + b.M_brakeb, lw=1.4, color="C3", label="braking torque M_brake")
    M_max = data["params"].brakes.M_brake_max
    ax2.set(ylabel="M_brake [N·m]", ylim=(-M_max / 30, M_max * 60 / 55))
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, loc="center left", fontsize=8)
    ax.grid(alpha=0.3)
    save(fig, FIGURES[4])
    return paths


def summary(data: dict) -> str:
    o, m, st, sm = data["onset"], data["spin8"], data["stop"], data["stop_max"]
    n = data["normal"]
    N_f0, N_b0 = data["params"].static_normal_loads()
    jb = int(np.argmax(n.N_b))
    lock = "the front wheels lock" if sm.min_slip_f <= -0.99 else "no wheel locks"
    side = {d: max_launch_slip(o.ratio + d, data["params"]) for d in (-0.05, 0.05)}
    lines = [
        (f"onset ratio: i12* = {o.ratio:.3f} (grips at {o.lo:.4f}, max slip_b {o.max_slip_lo:.4f};"
         f" spins at {o.hi:.4f}, max slip_b {o.max_slip_hi:.4f}; s_peak = {o.s_peak:.4f});"
         f" max slip_b {side[-0.05]:.3f} at {o.ratio - 0.05:.2f}, {side[0.05]:.3f} at "
         f"{o.ratio + 0.05:.2f}"),
        (f"i12 = 8: wheels spin at {m.t_spin * 1e3:.0f} ms (max slip_b {m.max_slip:.2f}), "
         f"slide at F_tb ~ {m.plateau:.0f} N, re-grip at {m.t_grip:.3f} s: spike "
         f"F_tb = {m.spike:.0f} N at t = {m.t_spike:.3f} s, then {m.dip:.0f} N"),
        (f"i12 = 8: max N_b = {n.N_b[jb]:.0f} N at t = {n.t[jb]:.3f} s "
         f"(static {N_b0:.0f} N); min N_f = {n.N_f.min():.0f} N (static {N_f0:.0f} N)"),
        (f"braking {data['M_brake']:g} N*m from {st.v_brake * 3.6:.1f} km/h at t = "
         f"{st.t_brake:g} s: stops (v < {V_STOP:g} m/s) in {st.time:.3f} s over "
         f"{st.distance:.2f} m; min slip_f {st.min_slip_f:.3f}, slip_b {st.min_slip_b:.3f}"),
        (f"(at M_brake_max = {data['params'].brakes.M_brake_max:g} N*m {lock}: "
         f"min slip_f {sm.min_slip_f:.2f}, stop {sm.time:.2f} s over {sm.distance:.2f} m)"),
    ]
    return "\n".join(lines)


def make_figures(out, *, dpi: int = 100, brake: float | None = None,
                 params: CarParams | None = None, model: str = "paper") -> dict:
    """Figures 17-21 as PNG and their data as CSV into the folder ``out`` (created); returns
    ``compute``'s data with the written paths under "files".

    model: "paper", the paper's IX and R_batt on the full current (its figures), or "v2",
    the car's own model forms (the whole-car balance, the buck chopper). brake: the braking
    torque of Fig 20/21 [N*m] (default M_BRAKE, at most the car's M_brake_max).
    """
    if model not in ("paper", "v2"):
        raise ValueError(f"model = {model!r}: paper or v2")
    _figure_class()                              # fail before the simulations if missing
    params = params if params is not None else CarParams()
    if model == "paper":
        params = params.replace(body="paper", battery="paper")
    brake = min(M_BRAKE, params.brakes.M_brake_max) if brake is None else brake
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    data = compute(params, M_brake=brake)
    data["files"] = write_csvs(data, out) + plot_figures(data, out, dpi)
    return data
