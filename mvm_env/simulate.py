"""Run a control schedule on a car and return its telemetry (every output of paper section 5).

    >>> tel = simulate(20.0, voltage=50.9)              # full voltage from exact rest
    >>> tel.time_to(100.0)                              # [s]
    >>> tel.energy_audit().residual_rel                 # energy balance, fraction of E_batt
    >>> tel.to_csv("launch.csv")
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass

import numpy as np

from .compile_notice import announce
from .params import CarParams, load_car
from .physics import N_STATE, OUTPUT_NAMES, STATE_NAMES, evaluate, pack, run_schedule
from .physics.step_size import H_MIN
from .physics import layout as L

#: Telemetry arrays, in the paper's symbols (section 5) plus the audit's energies.
TELEMETRY_FIELDS = (
    "t", "x", "v", "a", "omega_f", "omega_b", "eps_f", "eps_b", "omega_motor", "M_motor", "I",
    "V", "F_tf", "F_tb", "F_nf", "F_nb", "T_f", "T_b", "N_f", "N_b", "M_rollf", "M_rollb",
    "F_air", "slip_f", "slip_b", "M_brakef", "M_brakeb", "P_batt", "E_batt",
    "s", "z", "grade", "kappa", "a_lat", "lap",
    "omega_r", "coupled", "P_clutch", "E_clutch",
)


class PhysicsError(RuntimeError):
    """The simulation left the model's domain (e.g. a wheel lifted off the ground)."""


def fault_message(code, t, y, who="the car", o=None, span=None):
    """The PhysicsError text for kernel fault ``code`` met in state y.

    t [s]: the time of the fault, or with ``span`` [s] the start of the interval of that
    length in which the kernel met it. o: the kernel's outputs at that state
    (layout.OUTPUT_NAMES), for the offending values.
    """
    code = int(code)
    what = L.FAULT_NAMES.get(code, f"fault {code}")
    detail = ""
    if o is not None:
        detail = {L.F_LIFT: f"F_nf = {o[L.O_F_NF]:.1f} N, F_nb = {o[L.O_F_NB]:.1f} N; the model "
                            "assumes all four wheels on the ground",
                  L.F_OFF_TRACK: f"mu_y = v^2 kappa / g = {o[L.O_MU_Y]:.3f} (kappa = "
                                 f"{o[L.O_KAPPA]:.4f} 1/m) against the tyres' c1",
                  L.F_TABLE: f"omega_motor = {o[L.O_OMEGA_MOT]:.1f} rad/s: extend the table",
                  L.F_ROLLBACK: f"grade = {100 * o[L.O_GRADE]:.2f} %, F_air = {o[L.O_F_AIR]:.1f} N"
                  }.get(code, "")
        detail = f": {detail}" if detail else ""
    when = f"t = {t:.4f} s" if span is None else f"t = {t:.4f}..{t + span:.4f} s"
    return (f"{who}: {what} at {when} (x = {y[L.X]:.2f} m, v = {y[L.V_S]:.3f} m/s, "
            f"I = {y[L.I_M]:.1f} A){detail}")


@dataclass(frozen=True)
class EnergyAudit:
    """Battery energy against stored energy plus every loss [J] over a run."""

    E_batt: float
    kinetic: float
    magnetic: float
    losses: dict
    residual: float
    potential: float = 0.0

    @property
    def residual_rel(self) -> float:
        return abs(self.residual) / max(self.E_batt, 1e-12)

    def table(self) -> str:
        rows = [("battery energy out", self.E_batt), ("kinetic energy (all masses, rotor)",
                                                      self.kinetic),
                ("potential energy (m g dz)", self.potential),
                ("magnetic energy stored", self.magnetic)]
        rows += [(f"loss: {k}", v) for k, v in self.losses.items()]
        rows.append(("residual", self.residual))
        w = max(len(r[0]) for r in rows)
        return "\n".join(f"{name:<{w}}  {val:12.3f} J" for name, val in rows)


class Telemetry:
    """Time series of one run; arrays are attributes named by the paper's symbols."""

    def __init__(self, t, Y, O, params: CarParams, p=None, track=None, n_steps=None):
        self.params = params
        self.n_steps = n_steps      # RK4 steps in each control interval (None: not known)
        self.track = track
        self._p = pack(params)[0] if p is None else p     # the kernels' parameter vector
        self.t = t
        self.states = Y
        self.outputs = O
        for j, name in enumerate(STATE_NAMES):
            setattr(self, name, Y[:, j])
        for j, name in enumerate(OUTPUT_NAMES):
            if name not in ("I",):
                setattr(self, name, O[:, j])
        # the freewheel: 1 while the rotor is chained to the wheels (always, without one), and
        # the clutch's loss power, the mean of each sample interval (engagements are impacts)
        self.coupled = 1.0 - self.free
        self.P_clutch = np.zeros(len(t))
        if len(t) > 1:
            self.P_clutch[1:] = np.diff(self.E_clutch) / np.diff(t)
        if track is None:
            self.lap, self.s = np.zeros(len(t)), self.x.copy()
            self.z = np.zeros(len(t))
        else:
            self.lap, self.s = track.laps(self.x)
            self.z = track.at(self.x)[0]

    def __len__(self):
        return len(self.t)

    def as_dict(self, names=TELEMETRY_FIELDS) -> dict:
        return {n: np.asarray(getattr(self, n)) for n in names}

    def to_csv(self, path, names=TELEMETRY_FIELDS) -> None:
        cols = self.as_dict(names)
        with open(path, "w", newline="") as fh:
            wr = csv.writer(fh)
            wr.writerow(names)
            wr.writerows(zip(*[cols[n] for n in names]))

    def time_to(self, distance: float) -> float:
        """First time the car has covered ``distance`` [m] (linear interpolation), or nan."""
        idx = np.nonzero(self.x >= distance)[0]
        if len(idx) == 0:
            return math.nan
        j = idx[0]
        if j == 0:
            return float(self.t[0])
        x0, x1 = self.x[j - 1], self.x[j]
        return float(self.t[j - 1] + (distance - x0) / (x1 - x0) * (self.t[j] - self.t[j - 1]))

    def total_mass(self) -> float:
        p = self._p
        return float(p[L.P_M0] + p[L.P_M_F] + p[L.P_M_B])

    def kinetic_energy(self) -> np.ndarray:
        """Translation of every mass plus rotation of every wheel and the rotor [J]."""
        p = self._p
        m_tot = p[L.P_M0] + p[L.P_M_F] + p[L.P_M_B]
        if p[L.P_FREEWHEEL] != 0.0:                      # the rotor at its own speed
            return 0.5 * (m_tot * self.v ** 2 + p[L.P_J_F] * self.omega_f ** 2
                          + p[L.P_J_B] * self.omega_b ** 2 + p[L.P_J_R] * self.omega_r ** 2)
        J_back = p[L.P_J_B] + p[L.P_J_R] * p[L.P_I12] ** 2
        return 0.5 * (m_tot * self.v ** 2 + p[L.P_J_F] * self.omega_f ** 2
                      + J_back * self.omega_b ** 2)

    def energy_audit(self, i: int = -1) -> EnergyAudit:
        """Energy balance from the first sample to sample i (default: the end)."""
        p = self._p
        d = self.states[i] - self.states[0]
        R = {"R_s": p[L.P_R_S], "R_r": p[L.P_R_R], "R_wire": p[L.P_R_WIRE]}
        R_m = sum(R.values())
        losses = {f"copper {k}": d[L.E_CU] * r / R_m for k, r in R.items()}
        losses["battery R_batt"] = d[L.E_RBATT]
        for name, j in _LOSS_STATES:
            losses[name] = d[j]
        losses = {k: float(v) for k, v in losses.items()}
        ke = self.kinetic_energy()
        kinetic = float(ke[i] - ke[0])
        magnetic = float(d[L.E_MAG])
        potential = float(d[L.E_POT])
        E_batt = float(d[L.E_BATT])
        residual = E_batt - kinetic - potential - magnetic - sum(losses.values())
        return EnergyAudit(E_batt, kinetic, magnetic, losses, residual, potential)


_LOSS_STATES = (
    ("M_res (bearings, brushes)", L.E_RES), ("chain (1 - eta)", L.E_CHAIN),
    ("tyre slip front", L.E_SLIPF), ("tyre slip back", L.E_SLIPB),
    ("rolling front", L.E_ROLLF), ("rolling back", L.E_ROLLB), ("aero", L.E_AIR),
    ("brakes front", L.E_BRAKEF), ("brakes back", L.E_BRAKEB), ("cornering", L.E_CORNER),
    ("stop within a step", L.E_STICK), ("clutch engagement", L.E_CLUTCH),
)


def _schedule(value, name, n_ctrl, control_dt, lo, hi, unit):
    """One value per control interval from a constant, a callable of t, or an array."""
    if callable(value):
        arr = np.array([float(value(c * control_dt)) for c in range(n_ctrl)])
    else:
        arr = np.asarray(value, dtype=float)
        if arr.ndim == 0:
            arr = np.full(n_ctrl, float(arr))
        elif arr.ndim != 1 or len(arr) != n_ctrl:
            raise ValueError(f"{name}: an array schedule needs one value per control interval "
                             f"({n_ctrl} for this duration and control_dt), got shape {arr.shape}")
    bad = ~np.isfinite(arr) | (arr < lo) | (arr > hi)
    if bad.any():
        j = int(np.argmax(bad))
        raise ValueError(f"{name}[{j}] = {arr[j]} {unit} at t = {j * control_dt:g} s: "
                         f"must be finite and in [{lo}, {hi}] {unit}")
    return arr


MAX_CONTROL_DT = 10.0      # [s]
MAX_INTERVALS = 10 ** 7    # control intervals in one run (the telemetry holds every one)
MAX_ENERGY = 1e12          # [J] an energy state of y0 (beyond it the increments round away)


def _finite(name, value, lo, hi):
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {value!r}: must be a number of seconds") from None
    if not (math.isfinite(value) and lo <= value <= hi):
        raise ValueError(f"{name} = {value} s: must be finite and in [{lo:g}, {hi:g}] s")
    return value


def _start_state(y0):
    """y0 checked: N_STATE finite values, the speeds and the current >= 0, no fault."""
    try:
        y = np.array(y0, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"y0: must be {N_STATE} numbers (layout.STATE_NAMES)") from None
    if y.shape != (N_STATE,):
        raise ValueError(f"y0: must have {N_STATE} values (layout.STATE_NAMES), got {y.size}")
    for j, name in enumerate(STATE_NAMES):
        v = y[j]
        if j == L.FAULT:
            ok, rule = v == 0.0, "0 (a car with a fault cannot go on)"
        elif j == L.FREE:
            ok, rule = v in (0.0, 1.0), "0 or 1 (the step sets it from the speeds)"
        elif j in (L.V_S, L.OMEGA_F, L.OMEGA_B, L.I_M, L.OMEGA_R):
            ok, rule = math.isfinite(v) and 0.0 <= v <= 1e4, "finite, in [0, 1e4]"
        elif j == L.X:
            ok, rule = math.isfinite(v) and abs(v) <= 1e9, "finite, |x| <= 1e9 m"
        else:
            ok, rule = math.isfinite(v) and abs(v) <= MAX_ENERGY, f"finite, |E| <= {MAX_ENERGY:g} J"
        if not ok:
            raise ValueError(f"y0[{j}] ({name}) = {v}: must be {rule}")
    return y


def _per(interval, unit, name, unit_name):
    n = round(interval / unit)
    if n < 1 or abs(n * unit - interval) > 1e-9 * max(interval, unit):
        raise ValueError(f"{name} = {interval} s must be a positive multiple of {unit_name} = "
                         f"{unit} s")
    return n


def simulate(duration, voltage, brake_torque=0.0, params: CarParams | None = None, dt=None,
             control_dt=0.01, record_dt=None, y0=None, track=None) -> Telemetry:
    """Simulate ``duration`` seconds from exact rest (or state ``y0``) on ``track``.

    voltage [V] and brake_torque [N*m] may be constants, callables of t (sampled at the start
    of each control interval) or arrays with one value per control interval of ``control_dt``.
    Samples are recorded every ``record_dt`` (default: control_dt; it must divide control_dt or
    be a multiple of it). dt: the RK4 step [s], which must divide control_dt and record_dt; None
    (default): a step chosen for every control interval from the state at its start
    (docs/physics.md, the integrator); a record_dt below control_dt then rounds the step count
    up to a multiple of the samples. track: a Track, a builtin track's name or a track file
    (default: the flat straight). Raises PhysicsError when the car leaves the model's domain
    (layout.FAULT_NAMES): a wheel lifts, it leaves the road in a corner, it rolls back, its
    motor outruns the M_res table, or the integration fails (a non-finite state, a step beyond
    RK4's stability limit, an energy audit that does not close).
    """
    params = params or CarParams()
    if track is not None:
        from .track import get_track
        track = get_track(track)
    if dt is not None:
        dt = float(dt)
        if not (math.isfinite(dt) and H_MIN <= dt <= control_dt):
            raise ValueError(f"dt = {dt} s: must be None (a step per control interval) or in "
                             f"[{H_MIN}, control_dt = {control_dt}] s")
    control_dt = _finite("control_dt", control_dt, H_MIN, MAX_CONTROL_DT)
    duration = _finite("duration", duration, H_MIN, MAX_INTERVALS * control_dt)
    record_dt = control_dt if record_dt is None else record_dt
    record_dt = _finite("record_dt", record_dt, H_MIN, MAX_INTERVALS * control_dt)
    if record_dt >= control_dt:
        rec_every, n_rec = _per(record_dt, control_dt, "record_dt", "control_dt"), 1
    else:
        rec_every, n_rec = 1, _per(control_dt, record_dt, "control_dt", "record_dt")
    n_fixed = 0
    if dt is not None:
        n_fixed = _per(control_dt, dt, "control_dt", "dt")
        _per(control_dt / n_rec, dt, "record_dt", "dt")
    n_ctrl = max(1, round(duration / control_dt))
    p, tab = pack(params, track=track)
    Vs = _schedule(voltage, "voltage", n_ctrl, control_dt, 0.0, params.battery.V_batt, "V")
    Ms = _schedule(brake_torque, "brake_torque", n_ctrl, control_dt, 0.0,
                   params.brakes.M_brake_max, "N*m")
    y = np.zeros(N_STATE) if y0 is None else _start_state(y0)
    if not params.powertrain.freewheel:
        y[L.OMEGA_R], y[L.FREE] = p[L.P_I12] * y[L.OMEGA_B], 0.0   # the rotor is chained
    Y = np.zeros((1 + n_ctrl * n_rec, N_STATE))
    O = np.zeros((1 + n_ctrl * n_rec, len(OUTPUT_NAMES)))
    n_used = np.zeros(n_ctrl, dtype=np.int64)
    announce(run_schedule)
    done = run_schedule(y, Vs, Ms, p, tab, control_dt, n_fixed, n_rec, Y, O, n_used)
    if y[L.FAULT] != 0.0:
        c = min(done, n_ctrl - 1)
        o = evaluate(y, Vs[c], Ms[c], p, tab)[1]
        raise PhysicsError(fault_message(y[L.FAULT], done * control_dt, y, o=o, span=control_dt))
    Y, O = np.ascontiguousarray(Y[::rec_every]), np.ascontiguousarray(O[::rec_every])
    t = np.arange(len(Y)) * (record_dt if n_rec == 1 else control_dt / n_rec)
    return Telemetry(t, Y, O, params, p, track, n_steps=n_used)


def main(argv=None):
    """``python -m mvm_env.simulate``: one constant-input run, its sanity figures and audit."""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m mvm_env.simulate", description=main.__doc__)
    ap.add_argument("--duration", type=float, default=20.0, help="simulated time [s]")
    ap.add_argument("--voltage", type=float, default=None, help="supply voltage [V] (V_batt)")
    ap.add_argument("--brake", type=float, default=0.0, help="braking torque [N*m]")
    ap.add_argument("--car", default=None,
                    help="car parameter file (TOML) or a shipped car's name (default, freewheel)")
    ap.add_argument("--i12", type=float, default=None, help="override the gear ratio")
    ap.add_argument("--csv", default=None, help="write the telemetry to this CSV file")
    ap.add_argument("--track", default=None,
                    help="a builtin track (straight, silesia_ring_2025) or a track file")
    ap.add_argument("--paper", action="store_true",
                    help="the paper's model forms (IX, R_batt on the full current)")
    args = ap.parse_args(argv)
    params = load_car(args.car)
    if args.paper:
        params = params.replace(body="paper", battery="paper")
    if args.i12 is not None:
        params = params.replace(i12=args.i12)
    V = params.battery.V_batt if args.voltage is None else args.voltage
    tel = simulate(args.duration, V, args.brake, params=params, track=args.track)
    print(f"{args.duration:g} s at V = {V:g} V, brake {args.brake:g} N*m, "
          f"i12 = {params.powertrain.i12:g}:")
    for d in (50.0, 100.0, 200.0):
        print(f"  t({d:g} m) = {tel.time_to(d):.2f} s")
    print(f"  x = {tel.x[-1]:.1f} m, v_max = {3.6 * tel.v.max():.1f} km/h, "
          f"E_batt = {tel.E_batt[-1] / 3600:.2f} Wh")
    audit = tel.energy_audit()
    print("\nEnergy audit\n" + audit.table())
    print(f"residual / E_batt = {audit.residual_rel:.2e}")
    if args.csv:
        tel.to_csv(args.csv)
        print(f"telemetry written to {args.csv}")


if __name__ == "__main__":
    main()
