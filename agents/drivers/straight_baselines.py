"""The straight formats' baseline controllers and their tuned families.

Controllers (physical quantities decoded from the observation with the env's scales):

* ``constant``: V = (u + 1)/2 V_max, u tuned (grid, then a finer grid).
* ``traction``: launch traction control. Full voltage at i12 = 8 spins the rear wheels
  (slip ~0.9, mu 0.74 instead of the Pacejka peak 0.9 at slip ~0.1, paper Figure 17). The
  voltage a series motor needs to deliver the grip-limited current I* at motor speed omega
  is V = I* R_total + L_sr(I*) I* omega, linear in the speed: so V = V0 + k v (feed-forward,
  tuned V0 [V], k [V s/m]) minus a slip feedback g V_max (slip_b - 0.1)+ holds the slip near
  the peak; then full voltage, or a cruise speed v_cruise [m/s] (P control), and a final
  coast over the last d_coast [m] (goal formats) or t_coast [s] (timed formats).
* ``pulse_glide``: V = u_on-level (with the traction ramp) until v_high, coast until v_low
  (hysteresis read from the observed last action, so the policy is stateless and batches),
  final coast as above.
"""

from __future__ import annotations

import numpy as np

from agents.drivers.policy import BasePolicy, ConstantPolicy, ObsDecoder

S_PEAK = 0.10   # [-] Pacejka peak slip of the default tyre (c3 = 7.936, c4 = -10)


def _as_col(x, n):
    return np.broadcast_to(np.asarray(x, dtype=np.float64), (n,))


class TractionPolicy(BasePolicy):
    """Traction-control launch, then full voltage / cruise, then coast (module docstring).

    Parameters may be scalars or arrays (n,) (one candidate per batch row).
    """

    def __init__(self, decoder: ObsDecoder, V0=26.0, k=8.0, g=0.0, v_cruise=np.inf,
                 d_coast=0.0, t_coast=0.0, name="traction"):
        self.dec = decoder
        self.V_max = decoder.params.battery.V_batt
        self.V0, self.k, self.g = V0, k, g
        self.v_cruise, self.d_coast, self.t_coast = v_cruise, d_coast, t_coast
        self.has_goal = decoder.task.distance is not None
        self.name = name

    def voltage(self, d, n):
        v = d["v"]
        V = _as_col(self.V0, n) + _as_col(self.k, n) * v
        V = V - _as_col(self.g, n) * self.V_max * np.maximum(d["slip_b"] - S_PEAK, 0.0)
        vc = _as_col(self.v_cruise, n)
        cruise = np.isfinite(vc)
        if cruise.any():   # P control with a 0.5 m/s band below the set speed
            Vc = self.V_max * np.clip((vc - v) / 0.5, 0.0, 1.0)
            V = np.where(cruise, np.minimum(V, Vc), V)
        return V

    def act(self, obs):
        n = len(obs)
        d = self.dec(obs)
        V = np.clip(self.voltage(d, n), 0.0, self.V_max)
        coast = d["t_remaining"] < _as_col(self.t_coast, n)
        if self.has_goal:
            coast |= d["x_remaining"] < _as_col(self.d_coast, n)
        V = np.where(coast, 0.0, V)
        a = np.full((n, 2), -1.0, dtype=np.float32)
        a[:, 0] = 2.0 * V / self.V_max - 1.0
        return a


class PulseGlidePolicy(TractionPolicy):
    """Pulse (u_on level, traction ramp) up to v_high, glide (V = 0) down to v_low, coast."""

    def __init__(self, decoder: ObsDecoder, u_on=0.0, v_low=6.0, v_high=8.0, d_coast=0.0,
                 t_coast=0.0, V0=26.0, k=8.0, name="pulse_glide"):
        super().__init__(decoder, V0=V0, k=k, d_coast=d_coast, t_coast=t_coast, name=name)
        self.u_on, self.v_low, self.v_high = u_on, v_low, v_high

    def voltage(self, d, n):
        v = d["v"]
        was_on = d["a_voltage"] > -1.0 + 1e-6      # the last action, as observed
        on = (v < _as_col(self.v_low, n)) | (was_on & (v < _as_col(self.v_high, n)))
        V_on = np.minimum(0.5 * (_as_col(self.u_on, n) + 1.0) * self.V_max,
                          _as_col(self.V0, n) + _as_col(self.k, n) * v)
        return np.where(on, V_on, 0.0)


def family(name, fmt, decoder):
    """(make_policy(X), bounds, x0, names) of a tuned family for a straight format."""
    has_goal = decoder.task.distance is not None
    coast_key = "d_coast" if has_goal else "t_coast"
    coast_hi = 0.4 * (decoder.task.distance or 0.0) if has_goal else 0.4 * decoder.task.time_limit
    V_max = float(decoder.params.battery.V_batt)     # the car's battery: the top of V0
    if name == "constant":
        return (lambda X: ConstantPolicy(X[:, 0], -1.0, name="constant"),
                [(-1.0, 1.0)], None, ["u"])
    if name == "traction":
        if fmt in ("Sprint", "TimeTrial"):
            names = ["V0", "k", "g"]
            bounds = [(5.0, V_max), (0.0, 30.0), (0.0, 3.0)]
            x0 = [26.0, 8.0, 0.0]

            def make(X):
                return TractionPolicy(decoder, V0=X[:, 0], k=X[:, 1], g=X[:, 2])
        else:                       # launch, cruise at v_cruise, coast to the end
            names = ["V0", "k", "v_cruise", coast_key]
            bounds = [(5.0, V_max), (0.0, 30.0), (3.0, 15.0), (0.0, coast_hi)]
            x0 = [26.0, 8.0, 8.0, 0.1 * coast_hi]

            def make(X):
                return TractionPolicy(decoder, V0=X[:, 0], k=X[:, 1], v_cruise=X[:, 2],
                                      **{coast_key: X[:, 3]})
        return make, bounds, x0, names
    if name == "pulse_glide":
        names = ["u_on", "v_low", "dv", coast_key]
        bounds = [(-0.8, 1.0), (2.0, 12.0), (0.2, 8.0), (0.0, coast_hi)]
        x0 = [-0.2, 6.0, 3.0, 0.1 * coast_hi]

        def make(X):
            return PulseGlidePolicy(decoder, u_on=X[:, 0], v_low=X[:, 1],
                                    v_high=X[:, 1] + X[:, 2], **{coast_key: X[:, 3]})
        return make, bounds, x0, names
    raise ValueError(f"baseline = {name!r}: no tuned family (tuned: constant, traction, "
                     "pulse_glide)")



def build(name, params_dict, decoder):
    """A Policy of a straight format from a tuned family's parameter dict."""
    if name == "constant":
        return ConstantPolicy(params_dict["u"], -1.0, name="constant")
    kw = dict(params_dict)
    if name == "traction":
        return TractionPolicy(decoder, **kw)
    if name == "pulse_glide":
        kw["v_high"] = kw["v_low"] + kw.pop("dv")
        return PulseGlidePolicy(decoder, **kw)
    raise ValueError(name)
