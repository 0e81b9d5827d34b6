"""The freewheel car's reference optimum on the env's circuit formats, and its replay in the
full model (docs/freewheel_strategy.md).

Reference: the quasi-steady DP of ``dp`` with the freewheel (state (v, coupled)). It charges
every re-coupling the least-energy spin-up of the rotor from rest with its copper loss
(``quasi_steady.spin_up_energy``), which the full model (docs/physics.md section 20) pays when a
glide outlasts the rotor's spin-down (about 9 s from 25 km/h; every optimum's shortest glide
is longer, see ``strategy``). The NLP of ``circuit`` is not used here: its freewheel option
has no spin-up cost.

The races are the env's own formats (``env_spec``): SilesiaLap, SilesiaStop, SilesiaRace with
the track's length (1319.695 m a lap), the env's time limit and, for a stop zone, a stop at
``circuit_spec.stop_point`` (the DP needs a point; the env accepts any in the zone).

Replay (``ScheduleDriver``): a pulse-and-glide driver on the env's observation that follows
the DP's schedule: where the optimum drives (coupled, current > 0) a feed-forward of its
voltage plus a proportional term on the speed error against v_opt (sped up by the lag
behind the optimum's clock); where it glides or coasts, V = 0 so the clutch opens; braking
only where the car runs over the reference; a creep-and-brake into the stop. Run through
the env (``agents.drivers.rollout``), which gives finish, time, energy at the line and stops made.

    python -m agents freewheel --format SilesiaLap          # DP both cars + replay
    python -m agents freewheel --format all --json out.json
    python -m agents freewheel --figure docs/figures/freewheel_strategy.png
"""

from __future__ import annotations

import time

import numpy as np

from agents.drivers import circuit_baselines
from agents.drivers.policy import BasePolicy, ObsDecoder
from agents.drivers.rollout import rollout
from agents.drivers.tracking import V_CREEP, creep, plan_clock, speed_reference, stop_brake
from agents.optimal.circuit_spec import CircuitRace, race_from_env
from agents.optimal.dp import DP, DPResult
from agents.optimal.quasi_steady import C_I12, C_R, QSCar, spin_down_time
from mvm_env import CarParams
from mvm_env.params import load_car
from mvm_env.track import get_track

FORMATS = ("SilesiaLap", "SilesiaStop", "SilesiaRace")
V_ON = 1e-3             # [A] a step drives if the optimum's current exceeds this
#: the replay driver on randomised windy seeds: a drawn car and a head wind put it behind
#: the nominal schedule; the pace floor makes it finish (20 held-out seeds: 20/20 on SilesiaLap
#: and SilesiaStop), and 1 s in hand spends less than 0.5 s (the floor binds less often:
#: mean overspend 6.70 against 6.84 %, SilesiaStop 5.23 against 5.72 %). Before the floor it
#: kept 1.5 s and caught up twice as hard (k_t 0.1): 8.08 % and 6.49 %.
WINDY_DRIVER = dict(k_t=0.05, time_margin=1.0)


def qs_car(params: CarParams | None = None) -> QSCar:
    """The reduced model of a car, with the freewheel iff the car has one."""
    p = params or CarParams()
    return QSCar.from_params(p, freewheel=p.powertrain.freewheel)


def env_spec(fmt: str, config: dict | None = None) -> CircuitRace:
    """The env format ``fmt`` as a CircuitRace (``circuit_spec.race_from_env``: the env's track
    length, laps, time limit, from rest at the lap line; a stop zone's stop at its end less
    the margin, where the paper car's reference stops too)."""
    return race_from_env(fmt, config, name=fmt)


def reference(fmt: str, params: CarParams | None = None, dv=0.05, ds=1.0,
              config: dict | None = None) -> DPResult:
    """The DP optimum of a format for a car (freewheel iff the car has one)."""
    return DP(env_spec(fmt, config), qs_car(params), dv=dv, ds=ds).solve()


def strategy(res: DPResult, car: QSCar | None = None) -> dict:
    """What the optimum does: energy, pulses, speed band, coast (no-current) fraction; with
    the car: the least margin of a glide over the free rotor's spin-down from the glide's
    start speed (> 0: every spin-up is from rest, as the DP charges it)."""
    dt = np.diff(res.t)
    moving = res.v[1:] > 0.5
    drive = res.I > V_ON
    pulses = _runs(drive & moving)
    # the band the car cycles in, once it is rolling (launches and stops left out)
    v_lo = [res.v[k0] for k0, _ in pulses if res.v[k0] > 0.5]
    v_hi = [res.v[k1] for _, k1 in pulses]
    g = res.glides()
    long_glides = [d for x, d in g if x > 0.0]
    margin = float("nan")
    # the glides a pulse ends (not those into a stop or the line): each pays a spin-up
    ended = [(k0, k1) for k0, k1 in _runs(res.mode == 1)
             if k1 < len(res.I) and res.I[k1] > V_ON and res.v[k1] > 0.5]
    if car is not None and ended:
        margin = float(min(res.t[k1] - res.t[k0] - spin_down_time(
            car, car.c[C_I12] / car.c[C_R] * res.v[k0]) for k0, k1 in ended))
    return dict(Wh=res.Wh, Wh_per_lap=res.Wh / res.spec.laps, T=res.T,
                pulses=len(pulses), pulses_per_lap=len(pulses) / res.spec.laps,
                spin_ups=int(res.spin_ups),
                spin_up_Wh=float(res.E_feasible - np.sum(res.P * dt)) / 3600.0,
                v_band_kmh=(3.6 * float(np.median(v_lo)) if v_lo else float("nan"),
                            3.6 * float(np.median(v_hi)) if v_hi else float("nan")),
                v_min_kmh=3.6 * float(res.v[res.v > 0.5].min()),
                v_max_kmh=3.6 * float(res.v.max()),
                coast_distance_frac=float(np.sum(np.diff(res.x)[~drive]) / res.x[-1]),
                coast_time_frac=float(np.sum(dt[~drive]) / res.T),
                shortest_glide_s=min(long_glides) if long_glides else float("nan"),
                glide_over_spin_down_s=margin)


def _runs(mask):
    """(first, one past last) index pairs of the True runs of a boolean array."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    d = np.diff(m.astype(np.int8))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


class ScheduleDriver(BasePolicy):
    """Pulse-and-glide replay of a DP optimum on a circuit format (module docstring).

    The speed reference is the tracking law of ``agents.drivers.tracking`` (lag floor
    LAG_MIN, no cap). k_v [V per m/s, times V_batt]: the speed feedback while driving; k_t
    [1/s]: the reference is raised by k_t per second of lag behind the optimum's clock, which
    runs on T_limit - time_margin so the car finishes just inside the limit (the reduced
    optimum sits exactly on it). Stops: creep at >= V_CREEP from 15 m to STOP_BRAKE_AT m
    before the stop point, the stop brake of ``tracking.stop_brake`` (once stopping at the
    DP's stop point needs A_STOP, as the optimum brakes), and at least BRAKE_STOP of
    M_brake_max over the last STOP_BRAKE_AT m. The pace floor (as
    ``agents.plan_drivers.plan_tracker``'s): over the last floor_frac of the race, a car below
    f_floor x distance left / time left (less t_res while a stop is due, and FLOOR_MARGIN)
    and behind the schedule's clock by more than time_margin - FLOOR_MARGIN (so it would
    finish later than FLOOR_MARGIN before the limit) pulses at the optimum's median pulse
    voltage plus the speed feedback, wherever the schedule glides: a head wind cannot make it
    miss the limit.
    """

    V_CREEP, BRAKE_STOP, STOP_BRAKE_AT = V_CREEP, 0.15, 2.0
    FLOOR_MARGIN = 0.5      # [s] the pace floor's, whatever the schedule keeps in hand
    #: launches (the start, after each stop): V <= V_launch + K_TRACTION v over LAUNCH_M m,
    #: V_launch the optimum's first launch voltage. The optimum's voltage at a point past
    #: the stop is for its speed there, not for rest: from rest it spins the rear wheel.
    K_TRACTION, LAUNCH_M = circuit_baselines.K_TRACTION, 30.0
    #: [A] a pulse's spin-up of the free rotor at about this current: the least-energy
    #: constant current of quasi_steady.spin_up_energy (75-85 A for 15-40 km/h, 0.3-0.4 s); a
    #: pulse's full voltage on a free rotor spends several times more in copper
    I_SPIN = 80.0

    def __init__(self, res: DPResult, decoder: ObsDecoder, k_v=0.5, k_t=0.05,
                 time_margin=0.5, f_floor=0.9, floor_frac=0.25, t_res=20.0, name="dp_replay"):
        self.dec, self.name = decoder, name
        self.f_floor, self.t_res, self.time_margin = f_floor, t_res, time_margin
        self.x_floor = floor_frac * float(decoder.task.distance)
        self.V_max = float(decoder.params.battery.V_batt)
        self.dt = float(decoder.control_dt)
        self.k_v, self.k_t = k_v, k_t
        self.x, self.v = res.x, res.v
        t0 = res.t[0]                  # > 0 for the rest of a race (DP.solve_from)
        # the margin, but never more than half of what is left of the race
        T_end = max(res.spec.time_limit - time_margin, 0.5 * (t0 + res.t[-1]))
        self.t = plan_clock(res.t, T_end)
        self.xm = 0.5 * (res.x[1:] + res.x[:-1])
        self.drive = res.I > V_ON
        self.V_ff = np.where(self.drive, res.V, 0.0)
        self.stops = np.asarray(res.spec.stop_positions() + [np.inf])
        p = decoder.params
        m = p.motor
        psi = float(np.interp(self.I_SPIN, m.L_sr.x, m.L_sr.y)) * self.I_SPIN
        # V = R I + psi(I) omega_r holds I_SPIN on the free rotor (the chopper's XII at rest)
        self.V_spin = (self.I_SPIN * (m.R_s + m.R_r + p.battery.R_wire), psi)
        # the launch nodes and the optimum's voltage in the first driving step after each
        self.launch_x = np.concatenate([[0.0], self.stops[:-1]])
        first = [int(np.argmax(self.drive & (self.xm > xl))) for xl in self.launch_x]
        self.launch_V = self.V_ff[first]
        self.V_pulse = float(np.median(self.V_ff[self.drive])) if self.drive.any() else 0.0

    def act(self, obs):
        d = self.dec(obs)
        x, v, t = d["x"], d["v"], d["t"]
        k = np.clip(np.searchsorted(self.x, x, side="right") - 1, 0, len(self.xm) - 1)
        v_ref, lag, _ = speed_reference(x, v, t, self.x, self.v, self.t, self.dt, self.k_t)
        due = d["stop_due"] > 0.5 if "stop_due" in d else np.zeros(len(x), bool)
        x_s = self.stops[np.clip(np.searchsorted(self.stops, x - 5.0), 0, len(self.stops) - 1)]
        to_stop = x_s - x
        v_ref, creeping = creep(v_ref, to_stop, due, d_near=self.STOP_BRAKE_AT,
                                v_creep=self.V_CREEP)
        # the launch this car is in (if any): from rest at the start, or once the stop is made
        j = np.clip(np.searchsorted(self.launch_x, x + 5.0, side="right") - 1, 0,
                    len(self.launch_x) - 1)
        x_l = self.launch_x[j]
        launch = ~due & (x > x_l - 5.0) & (x < x_l + self.LAUNCH_M)
        go = launch & (x < x_l + 1.0)          # stopped short of the stop point: move on
        # the pace floor over the last floor_frac: behind what the time left needs, pulse
        t_left = np.maximum(d["t_remaining"] - np.where(due, self.t_res, 0.0)
                            - self.FLOOR_MARGIN, 1.0)
        floor = self.f_floor * d["x_remaining"] / t_left
        # and only once behind the clock: the schedule's own glides dip below the mean pace
        late = ((d["x_remaining"] < self.x_floor) & (v < floor) & ~due
                & (lag > self.time_margin - self.FLOOR_MARGIN))
        drive = self.drive[k] | (creeping & (v < self.V_CREEP)) | go | late
        V = np.where(drive, self.V_ff[k] + self.k_v * self.V_max * (v_ref - v), 0.0)
        V = np.where(late, np.maximum(V, self.V_pulse + self.k_v * self.V_max * (floor - v)),
                     V)
        V = np.where(go, np.maximum(V, self.launch_V[j]), V)
        V = np.where(launch, np.minimum(V, self.launch_V[j] + self.K_TRACTION * v), V)
        free = d["coupled"] < 0.5 if "coupled" in d else np.zeros(len(x), bool)
        V = np.where(drive & free, np.minimum(V, self.V_spin[0] + self.V_spin[1] *
                                                 d["omega_motor"]), V)
        V = np.clip(V, 0.0, self.V_max)
        # no drive asked and over the reference: brake (the optimum's braking, a corner)
        brake = np.where(~drive, np.clip(0.1 * (v - v_ref - 0.3), 0.0, 1.0), 0.0)
        final = due & (x > x_s - self.STOP_BRAKE_AT)
        hard, f_stop = stop_brake(v, to_stop, self.dec.params)
        hard &= due
        V = np.where(final | hard, 0.0, V)
        brake = np.where(final, np.maximum(brake, self.BRAKE_STOP), brake)
        brake = np.where(hard, np.maximum(brake, f_stop), brake)
        a = np.empty((len(x), 2), np.float32)
        a[:, 0] = 2.0 * V / self.V_max - 1.0
        a[:, 1] = brake
        return a


def replay(res: DPResult, fmt: str, params: CarParams | None = None, config=None,
           seeds=(0,), **driver) -> dict:
    """The DP optimum driven through the env (full physics) by ScheduleDriver: the race
    result (finished, time, energy_Wh, stops, dnf_reason) and the gap to the reduced J*."""
    cfg = {**dict(config or {}), "format": fmt, "car": params or CarParams()}
    pol = ScheduleDriver(res, ObsDecoder(cfg), **driver)
    t0 = time.perf_counter()
    out = rollout(pol, cfg, seeds=list(seeds))
    race = {k: (v.tolist() if hasattr(v, "tolist") else v) for k, v in out["race"].items()}
    E = np.asarray(out["race"]["energy_Wh"], float)
    return dict(race=race, return_=out["return"].tolist(), J_reduced_Wh=res.Wh,
                gap=((E - res.Wh) / res.Wh).tolist(), seconds=time.perf_counter() - t0)


def recorded_schedule(fmt: str, params: CarParams, config: dict | None = None):
    """The nominal optimum's schedule for a freewheel car, as the open-loop rival replays it:
    the DP optimum driven by ScheduleDriver (nominal settings) on the nominal episode (no
    gusts), its (V [V], M_brake [N*m]) recorded per control period."""
    cfg = {**dict(config or {}), "format": fmt, "car": params, "randomize": False}
    cfg.pop("wind", None)
    pol = ScheduleDriver(reference(fmt, params, config=config), ObsDecoder(cfg))
    tr = rollout(pol, cfg, seeds=[0], record=True)["trace"][0]
    return tr["V"][1:], tr["M_brake"][1:]              # the trace's first sample is t = 0


def measure(fmt: str, dv=0.05, ds=1.0, windy=0, log=print) -> dict:
    """DP optimum of the paper's car and of the freewheel car, and the freewheel replay
    (nominal; and on ``windy`` randomised seeds: a drawn car and wind, the same schedule)."""
    out = {"format": fmt, "dv": dv, "ds": ds}
    for key, params in (("paper_car", CarParams()), ("freewheel", load_car("freewheel"))):
        res = reference(fmt, params, dv=dv, ds=ds)
        out[key] = dict(strategy(res, qs_car(params)), dp_seconds=res.seconds)
        log(f"[{fmt}] {key}: J* = {res.Wh:.3f} Wh ({res.seconds:.0f} s DP) "
            f"{ {k: v for k, v in out[key].items() if k != 'dp_seconds'} }")
        if key == "freewheel":
            rp = replay(res, fmt, params)
            out["replay"] = rp
            r = rp["race"]
            log(f"[{fmt}] replay (env, full physics): finished {r['finished'][0]}, "
                f"T = {r['time'][0]:.2f} s, E = {r['energy_Wh'][0]:.3f} Wh, stops "
                f"{r.get('stops', [0])[0]}, gap to J* {100 * rp['gap'][0]:+.2f} %, "
                f"dnf {r.get('dnf_reason', [None])[0]}")
            if windy:
                rw = replay(res, fmt, params, config={"randomize": True}, seeds=range(windy),
                            **WINDY_DRIVER)
                out["replay_windy"] = rw
                fin = np.asarray(rw["race"]["finished"], bool)
                E = np.asarray(rw["race"]["energy_Wh"], float)
                log(f"[{fmt}] replay on {windy} randomised windy seeds: finish rate "
                    f"{fin.mean():.0%}, mean E of finishers "
                    f"{E[fin].mean() if fin.any() else float('nan'):.3f} Wh, dnf "
                    f"{[x for x in rw['race'].get('dnf_reason', []) if x]}")
        out[key + "_res"] = res
    return out


def figure(path, dv=0.05, ds=1.0, fmt="SilesiaLap"):
    """v(x) of the optimum with and without the freewheel on one lap, pulses shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    spec = env_spec(fmt)
    r0 = reference(fmt, CarParams(), dv, ds)
    r1 = reference(fmt, load_car("freewheel"), dv, ds)
    tr = get_track(spec.track)
    fig, (ax, az) = plt.subplots(2, 1, figsize=(9, 5.2), sharex=True,
                                 gridspec_kw={"height_ratios": [3, 1]})
    for k0, k1 in _runs(r1.I > V_ON):
        ax.axvspan(r1.x[k0], r1.x[k1], color="tab:orange", alpha=0.15, lw=0)
    ax.plot(r0.x, 3.6 * r0.v, color="tab:blue",
            label=f"paper's car (no freewheel): {r0.Wh:.2f} Wh")
    ax.plot(r1.x, 3.6 * r1.v, color="tab:orange",
            label=f"freewheel: {r1.Wh:.2f} Wh, {strategy(r1)['pulses']} pulses (shaded)")
    ax.set_ylabel("speed [km/h]")
    ax.legend(loc="lower center", fontsize=8)
    ax.set_title(f"{fmt}: least-energy speed profile (quasi-steady DP, dv {dv} m/s, ds {ds} m)",
                 fontsize=9)
    az.plot(r1.x, np.asarray(tr.at(np.mod(r1.x, tr.length))[0]), color="0.3")
    az.set_ylabel("z [m]")
    az.set_xlabel("distance [m]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path
