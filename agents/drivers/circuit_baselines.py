"""Baseline drivers of the circuit formats (SilesiaRace, SilesiaLap, SilesiaStop, any Track).

Three drivers, each with the same two shared pieces (``CircuitPolicy``):

* **corner limit** ``v_corner``: the speed the grip allows in the corners of the preview,
  v_c = sqrt(c_grip mu g / |kappa_d|) at each preview distance d (mu: the car's peak tyre
  friction c1, so it follows any car), reachable by coasting: v_lim = min_d sqrt(v_c^2 +
  2 a_coast d) with a_coast = 0.15 m/s^2 (the car's deceleration at 0 V). Brake only if the
  car is over it by more than 0.5 m/s.
* **stop manoeuvre** (a stop due on the lap, ``stop_due``): a target point s_stop [m] into the
  stop zone and a speed profile v_stop(d) = sqrt(2 a_stop d) over the distance d to it; over
  the profile: no voltage, and a proportional brake beyond 0.1 m/s over it; inside the zone
  below 1.5 m/s (or past the target): brake at 10 % of M_brake_max (about 1.6 m/s^2; no
  wheel lift) until the stop is made, then launch again.

The drivers (parameters tuned per track, lap count, stop zone and car by ``agents.baselines``):

* ``AdaptiveCruise`` -- a team driver's rule: set speed v_set = f x distance left / time left
  (less t_res while a stop is still due: the time the stop costs), capped by the corner
  limit and the stop profile; a PI voltage controller (kp [V s/m], ki [V/m]) on it with the
  launch traction cap V <= V0 + 12.5 v [V]; anti-windup by clamping the integral to
  [0, V_max]. It re-plans all the time, so it finishes in a head wind too.
* ``LaunchCruiseRollDown`` -- a launch at V_launch (with the traction cap), a fixed cruise
  speed v_cruise (the same PI), a roll-down: no voltage over the last d_coast [m] to the line,
  and the stop profile into the stop zone (it starts coasting where the profile meets
  v_cruise, d = v_cruise^2 / (2 a_stop) before the target).
* ``HillPulseGlide`` -- pulse at u_on (with the traction cap) up to v_hi, glide at 0 V down to
  v_lo; the band [v_mid - dv/2, v_mid + dv/2] is centred on v_mid = f x distance left / time
  left (so it keeps the pace), shifted by k_g [m/s per % of grade] times the mean grade
  25-100 m ahead (k_g > 0: carry speed into a climb, glide into a descent), its top capped by
  the corner limit and the stop profile; a final roll-down over d_coast while 0.8 v exceeds
  the distance / time left. Meant for a car with a
  freewheel (the rotor spins down on its own when gliding); it drives any car.

Actions: a1 = 0 when not braking (not -1): under the v3 mapping brake = max(a1, 0) M_max that
is the same car, and a residual agent on top (``agents.rl.residual``) can brake with any
positive correction (its brake scale) and does nothing with a negative one.

All three are stateful per batch row (the PI integral, the pulse/glide phase): ``reset()``
clears them, and a row whose observed time is 0 (a new episode, e.g. a vector env's
autoreset) starts afresh.
"""

from __future__ import annotations

import numpy as np

from agents.drivers.policy import BasePolicy, ConstantPolicy, ObsDecoder

G = 9.81            # [m/s^2]
A_COAST = 0.15      # [m/s^2] deceleration at 0 V assumed when planning for a corner
K_TRACTION = 12.5   # [V s/m] launch traction cap slope (the Sprint-tuned traction k, rounded)
BRAKE_FINAL = 0.10  # [-] brake fraction of M_brake_max for the last 1.5 m/s of a stop
V_FINAL = 1.5       # [m/s] below this inside the zone: brake to the stop
V_TOP = 14.0        # [m/s] set speed ceiling
ROLL_MARGIN = 0.8   # [-] pulse_glide rolls down only while 0.8 v > distance / time left
PREVIEW = (0.0, 10.0, 25.0, 50.0, 100.0, 200.0)


def col(x, n):
    return np.broadcast_to(np.asarray(x, dtype=np.float64), (n,))


class CircuitPolicy(BasePolicy):
    """Shared pieces: decoding, the corner limit, the stop manoeuvre, the action."""

    name = "circuit"

    def __init__(self, decoder: ObsDecoder, c_grip=0.6, a_stop=0.2, s_stop=20.0):
        if decoder.course is None:
            raise ValueError(f"{type(self).__name__}: format {decoder.format!r} is not a "
                             "circuit format (SilesiaRace, SilesiaLap, SilesiaStop)")
        self.dec = decoder
        car = decoder.params
        self.V_max = float(car.battery.V_batt)
        self.mu = float(car.tyre.c1)
        self.dt = float(decoder.control_dt)
        zone = decoder.course.stop_zone
        self.zone_len = float(zone[1] - zone[0]) if zone is not None else 0.0
        self.c_grip, self.a_stop, self.s_stop = c_grip, a_stop, s_stop
        self._state = None

    # --- state per row ---
    def reset(self):
        self._state = None

    def _rows(self, d, n, **init):
        """Per-row state arrays (created, or reset for rows at t = 0)."""
        fresh = d["t"] <= 0.5 * self.dt
        if self._state is None or len(next(iter(self._state.values()))) != n:
            self._state = {k: np.full(n, v, dtype=np.float64) for k, v in init.items()}
        elif fresh.any():
            for k, v in init.items():
                self._state[k][fresh] = v
        return self._state

    # --- shared pieces ---
    def v_corner(self, d, n):
        """Corner speed limit from the curvature preview (reachable by coasting)."""
        cg = col(self.c_grip, n)
        lim = np.full(n, np.inf)
        for dist in PREVIEW:
            k = np.abs(d[f"kappa_{dist:g}m"])
            vc = np.sqrt(cg * self.mu * G / np.maximum(k, 1e-4))
            lim = np.minimum(lim, np.sqrt(vc * vc + 2.0 * A_COAST * dist))
        return lim

    def v_stop(self, d, n):
        """(stop profile speed, brake-to-stop mask); inf / False where no stop is due."""
        due = d["stop_due"] > 0.5
        s = np.clip(col(self.s_stop, n), 2.0, max(self.zone_len - 8.0, 2.0))
        dist = d["d_stop"] + s                   # to the target point
        v_ref = np.where(due, np.sqrt(2.0 * col(self.a_stop, n) * np.maximum(dist, 0.0)),
                         np.inf)
        final = due & (d["d_stop"] <= 0.0) & ((d["v"] < V_FINAL) | (dist <= 0.5))
        return v_ref, final

    def t_left(self, d, n, t_res=0.0):
        due = d["stop_due"] > 0.5
        return np.maximum(d["t_remaining"] - np.where(due, col(t_res, n), 0.0), 1.0)

    def action(self, V, brake):
        a = np.empty((len(V), 2), dtype=np.float32)
        a[:, 0] = 2.0 * np.clip(V, 0.0, self.V_max) / self.V_max - 1.0
        a[:, 1] = np.clip(brake, 0.0, 1.0)
        return a

    def limits(self, d, n):
        """(speed cap, brake fraction, brake-to-stop mask) from the corners and the stop."""
        v = d["v"]
        vc = self.v_corner(d, n)
        vs, final = self.v_stop(d, n)
        cap = np.minimum(vc, vs)
        brake = np.clip(0.05 * (v - vc - 0.5), 0.0, 1.0)
        brake = np.maximum(brake, np.where(np.isfinite(vs),
                                           np.clip(0.05 * (v - vs - 0.1), 0.0, 1.0), 0.0))
        brake = np.where(final, np.maximum(brake, BRAKE_FINAL), brake)
        return cap, brake, final

    def pi(self, st, v_set, v, kp, ki, V_cap, n):
        """PI voltage on the speed error with a clamped integral (anti-windup)."""
        e = v_set - v
        integ = np.clip(st["i"] + col(ki, n) * e * self.dt, 0.0, self.V_max)
        V = integ + col(kp, n) * e
        st["i"] = np.minimum(integ, V_cap)      # no wind-up beyond what is applied
        return np.clip(np.minimum(V, V_cap), 0.0, self.V_max)


class AdaptiveCruise(CircuitPolicy):
    """Set speed = f x distance left / time left, corner and stop limits, PI on the voltage."""

    def __init__(self, decoder, f=1.0, kp=10.0, ki=2.0, V0=20.0, t_res=20.0, c_grip=0.6,
                 a_stop=0.2, s_stop=20.0, name="adaptive_cruise"):
        super().__init__(decoder, c_grip=c_grip, a_stop=a_stop, s_stop=s_stop)
        self.f, self.kp, self.ki, self.V0, self.t_res = f, kp, ki, V0, t_res
        self.name = name

    def act(self, obs):
        n = len(obs)
        d = self.dec(obs)
        st = self._rows(d, n, i=0.0)
        v = d["v"]
        v_set = np.minimum(col(self.f, n) * d["x_remaining"] / self.t_left(d, n, self.t_res),
                           V_TOP)
        cap, brake, final = self.limits(d, n)
        v_set = np.minimum(v_set, cap)
        V = self.pi(st, v_set, v, self.kp, self.ki, col(self.V0, n) + K_TRACTION * v, n)
        V = np.where((brake > 0.0) | final, 0.0, V)
        return self.action(V, brake)


class LaunchCruiseRollDown(CircuitPolicy):
    """Launch at V_launch, cruise at v_cruise (PI), roll down to the line and into the stop."""

    def __init__(self, decoder, V_launch=30.0, v_cruise=7.0, kp=10.0, ki=2.0, d_coast=50.0,
                 c_grip=0.6, a_stop=0.2, s_stop=20.0, name="launch_cruise"):
        super().__init__(decoder, c_grip=c_grip, a_stop=a_stop, s_stop=s_stop)
        self.V_launch, self.v_cruise, self.kp, self.ki = V_launch, v_cruise, kp, ki
        self.d_coast = d_coast
        self.name = name

    def act(self, obs):
        n = len(obs)
        d = self.dec(obs)
        st = self._rows(d, n, i=0.0)
        v = d["v"]
        cap, brake, final = self.limits(d, n)
        v_set = np.minimum(col(self.v_cruise, n), cap)
        V_cap = np.minimum(col(self.V_launch, n), 20.0 + K_TRACTION * v)
        V = self.pi(st, v_set, v, self.kp, self.ki, V_cap, n)
        roll = d["x_remaining"] < col(self.d_coast, n)
        V = np.where((brake > 0.0) | final | roll, 0.0, V)
        return self.action(V, brake)


class HillPulseGlide(CircuitPolicy):
    """Pulse to v_hi, glide to v_lo; the band keeps the pace and moves with grade and corners."""

    def __init__(self, decoder, f=1.0, dv=3.0, u_on=0.0, k_g=0.5, V0=20.0, t_res=20.0,
                 d_coast=0.0, c_grip=0.6, a_stop=0.2, s_stop=20.0, name="pulse_glide"):
        super().__init__(decoder, c_grip=c_grip, a_stop=a_stop, s_stop=s_stop)
        self.f, self.dv, self.u_on, self.k_g, self.V0 = f, dv, u_on, k_g, V0
        self.t_res, self.d_coast = t_res, d_coast
        self.name = name

    def band(self, d, n):
        v_mid = np.minimum(col(self.f, n) * d["x_remaining"] / self.t_left(d, n, self.t_res),
                           V_TOP)
        g_ahead = (d["grade_25m"] + d["grade_50m"] + d["grade_100m"]) / 3.0
        mid = v_mid + col(self.k_g, n) * 100.0 * g_ahead
        half = 0.5 * col(self.dv, n)
        return mid - half, mid + half

    def act(self, obs):
        n = len(obs)
        d = self.dec(obs)
        st = self._rows(d, n, on=1.0)
        v = d["v"]
        lo, hi = self.band(d, n)
        cap, brake, final = self.limits(d, n)
        hi = np.minimum(hi, cap)
        lo = np.minimum(lo, hi - 0.3)
        on = (v < lo) | ((st["on"] > 0.5) & (v < hi))
        st["on"] = on.astype(np.float64)
        V_on = np.minimum(0.5 * (col(self.u_on, n) + 1.0) * self.V_max,
                          col(self.V0, n) + K_TRACTION * v)
        V = np.where(on, V_on, 0.0)
        # roll down to the line only when the speed carries the car home in time
        v_need = d["x_remaining"] / np.maximum(d["t_remaining"], self.dt)
        roll = (d["x_remaining"] < col(self.d_coast, n)) & (ROLL_MARGIN * v > v_need)
        V = np.where((brake > 0.0) | final | roll, 0.0, V)
        return self.action(V, brake)


class ConstantStop(CircuitPolicy):
    """Constant voltage (u in action units) with the stop manoeuvre (the comparison run of a
    format with a stop; without one it is exactly the constant-voltage baseline)."""

    def __init__(self, decoder, u=0.0, a_stop=0.2, s_stop=20.0, name="constant"):
        super().__init__(decoder, c_grip=10.0, a_stop=a_stop, s_stop=s_stop)
        self.u = u
        self.name = name

    def act(self, obs):
        n = len(obs)
        d = self.dec(obs)
        vs, final = self.v_stop(d, n)
        brake = np.where(np.isfinite(vs), np.clip(0.05 * (d["v"] - vs - 0.1), 0.0, 1.0), 0.0)
        brake = np.where(final, np.maximum(brake, BRAKE_FINAL), brake)
        V = np.where((d["v"] > vs) | final, 0.0, 0.5 * (col(self.u, n) + 1.0) * self.V_max)
        return self.action(V, brake)


# --- the tuned families ----------------------------------------------------------------------
CLASSES = {"adaptive_cruise": AdaptiveCruise, "launch_cruise": LaunchCruiseRollDown,
           "pulse_glide": HillPulseGlide, "constant": ConstantStop}
_STOP_KEYS = ("a_stop", "s_stop")


def family(name, decoder):
    """(make_policy(X), bounds, x0, names) of a circuit family for this decoder's course."""
    has_stop = decoder.course.stop_zone is not None
    D = decoder.course.laps * decoder.course.track.length
    V_max = float(decoder.params.battery.V_batt)     # the car's battery: the top of a voltage
    if name == "constant":
        spec = [("u", (-0.6, 0.2), -0.3)]
    elif name == "adaptive_cruise":
        spec = [("f", (0.95, 1.15), 1.01), ("kp", (0.5, 30.0), 8.0), ("ki", (0.0, 10.0), 2.0),
                ("V0", (5.0, V_max), 20.0), ("c_grip", (0.2, 1.0), 0.7)]
        if has_stop:
            spec.append(("t_res", (0.0, 60.0), 25.0))
    elif name == "launch_cruise":
        spec = [("V_launch", (8.0, V_max), 25.0), ("v_cruise", (5.0, 10.0), 7.2),
                ("kp", (0.5, 30.0), 8.0), ("ki", (0.0, 10.0), 2.0),
                ("d_coast", (0.0, min(400.0, 0.3 * D)), 40.0)]
    elif name == "pulse_glide":
        spec = [("f", (0.98, 1.12), 1.02), ("dv", (0.5, 5.0), 2.0),
                ("u_on", (-0.6, 0.4), -0.3), ("k_g", (-1.0, 2.0), 0.5),
                ("d_coast", (0.0, min(150.0, 0.3 * D)), 20.0)]
        if has_stop:
            spec.append(("t_res", (0.0, 60.0), 25.0))
    else:
        raise ValueError(f"baseline = {name!r}: no circuit family (circuit families: "
                         f"{', '.join(CLASSES)})")
    if has_stop:
        zl = decoder.course.stop_zone[1] - decoder.course.stop_zone[0]
        spec += [("a_stop", (0.05, 0.6), 0.2), ("s_stop", (2.0, max(zl - 8.0, 2.0)), 0.4 * zl)]
    if name == "constant" and not has_stop:
        def make_const(X):
            return ConstantPolicy(X[:, 0], -1.0, name="constant")
        return make_const, [spec[0][1]], None, ["u"]
    names = [s[0] for s in spec]
    cls = CLASSES[name]

    def make(X):
        return cls(decoder, **{k: X[:, i] for i, k in enumerate(names)})
    return make, [s[1] for s in spec], [s[2] for s in spec], names


def build(name, params: dict, decoder):
    """A circuit baseline from its tuned parameters."""
    if name == "constant" and "a_stop" not in params:
        return ConstantPolicy(params["u"], -1.0, name="constant")
    if name not in CLASSES:
        raise ValueError(f"baseline = {name!r}: no circuit family (circuit families: "
                         f"{', '.join(CLASSES)})")
    return CLASSES[name](decoder, **{k: float(v) for k, v in params.items()})
