"""The compiled v2 kernel against the independent reference model (tests/reference_model.py).

Fixed states (launch, cruise, coast, braking; flat and on a 3 % hill in a 30 m curve), rest
states (held by the brakes, rolling back, downhill), ~200 random states, in the four model
forms; every quantity both provide to 1e-9 relative, with an absolute floor of 1e-9 of the
quantity's scale (its largest magnitude over the states compared). Then a 10 s launch at full
voltage: the kernel's fixed-step simulate against the reference's Radau integration.
"""

import numpy as np
import pytest

from mvm_env import CarParams
from mvm_env.physics import layout as L
from mvm_env.physics import pack
from mvm_env.physics.derivatives import rhs as kernel_rhs
from mvm_env.simulate import simulate
from reference_model import car_dict, reference_rhs, reference_simulate

R = CarParams().tyre.R
V_FULL = CarParams().battery.V_batt

# reference name -> kernel output name (names equal unless listed)
COMMON = ("eps_f", "eps_b", "omega_motor", "M_res", "M_load", "M_wheel", "V", "F_tf", "F_tb",
          "F_nf", "F_nb", "T_f", "T_b", "N_f", "N_b", "M_rollf", "M_rollb", "F_air", "slip_f",
          "slip_b", "mu_f", "mu_b", "M_brakef", "M_brakeb", "P_batt", "P_cu", "P_mag", "P_res",
          "P_chain", "P_slipf", "P_slipb", "P_rollf", "P_rollb", "P_air", "P_brakef",
          "P_brakeb", "mu_y", "F_cf", "F_cb", "M_body", "P_rbatt", "P_corner", "P_pot")
RENAMED = {"a_s": "a", "dI": "I_dot", "M_em": "M_motor"}
PAIRS = [(k, k) for k in COMMON] + list(RENAMED.items())
# derivative vector entries (state rates and integrated powers)
DY = {"dx": L.X, "a_s": L.V_S, "eps_f": L.OMEGA_F, "eps_b": L.OMEGA_B, "dI": L.I_M,
      "P_batt": L.E_BATT, "P_cu": L.E_CU, "P_mag": L.E_MAG, "P_res": L.E_RES,
      "P_chain": L.E_CHAIN, "P_slipf": L.E_SLIPF, "P_slipb": L.E_SLIPB, "P_rollf": L.E_ROLLF,
      "P_rollb": L.E_ROLLB, "P_air": L.E_AIR, "P_brakef": L.E_BRAKEF, "P_brakeb": L.E_BRAKEB,
      "P_rbatt": L.E_RBATT, "P_corner": L.E_CORNER, "P_pot": L.E_POT}

MODES = {("whole_car", "buck"): CarParams(),
         ("whole_car", "paper"): CarParams().replace(battery="paper"),
         ("paper", "buck"): CarParams().replace(body="paper"),
         ("paper", "paper"): CarParams.paper()}


class ConstantRoad:
    """Duck type of a Track for pack(): constant grade and curvature."""

    def __init__(self, grade, kappa, length=1000.0, n=1001):
        self.grade = np.full(n, float(grade))
        self.kappa = np.full(n, float(kappa))
        self.ds = length / (n - 1)
        self.length = length
        self.closed = False
        self.flat = grade == 0 and kappa == 0


_PACKED = {}


def packed(params, road):
    key = (params, road)              # CarParams is frozen and hashable
    if key not in _PACKED:
        track = None if road == (0.0, 0.0) else ConstantRoad(*road)
        _PACKED[key] = pack(params, exact_tyre=True, track=track)
    return _PACKED[key]


def kernel(params, st, V, M, road):
    p, tab = packed(params, road)
    y = np.zeros(L.N_STATE)
    y[L.X], y[L.V_S], y[L.OMEGA_F], y[L.OMEGA_B], y[L.I_M] = (
        st["x"], st["v"], st["omega_f"], st["omega_b"], st["I"])
    dy = np.zeros(L.N_STATE)
    o = np.zeros(L.N_OUT)
    fault = kernel_rhs(y, float(V), float(M), p, tab, dy, o)
    return int(fault), dy, dict(zip(L.OUTPUT_NAMES, o))


# --- the states ------------------------------------------------------------------------------
def state(v, wfR, wbR, I, x=0.0):
    return dict(x=x, v=v, omega_f=wfR / R, omega_b=wbR / R, I=I)


FLAT, HILL = (0.0, 0.0), (0.03, 1.0 / 30.0)
FIXED = {
    "launch": (state(0.5, 0.5, 3.0, 400.0), V_FULL, 0.0),
    "cruise": (state(7.0, 6.99, 7.05, 60.0), 20.0, 0.0),
    "coast": (state(7.0, 6.98, 6.99, 0.0), 0.0, 0.0),
    "braking": (state(10.0, 9.5, 9.6, 0.0), 0.0, 550.0),
}
CASES = [(f"{n}-{'flat' if r == FLAT else 'hill'}", st, V, M, r)
         for n, (st, V, M) in FIXED.items() for r in (FLAT, HILL)]
REST = state(0.0, 0.0, 0.0, 0.0)
CASES += [
    ("rest-start", REST, V_FULL, 0.0, FLAT),
    ("rest-braked-uphill", REST, 0.0, 550.0, (0.05, 0.0)),
    ("rest-rolls-back", REST, 0.0, 0.0, (0.05, 0.0)),
    ("rest-braked-downhill", REST, 0.0, 550.0, (-0.05, 0.0)),
    ("rest-released-downhill", REST, 0.0, 0.0, (-0.05, 0.0)),
    ("rest-spinning-uphill", state(0.0, 0.0, 2.0, 300.0), 30.0, 0.0, (0.05, 0.0)),
    ("rest-light-brake-uphill", REST, 0.0, 40.0, (0.05, 0.0)),
    ("rest-motor-uphill", state(0.0, 0.0, 0.0, 200.0), 20.0, 30.0, (0.05, 0.0)),
    ("rest-creeping-uphill", state(0.0, 0.0, 0.005, 50.0), 5.0, 0.0, (0.05, 0.0)),
    ("rest-creeping-braked", state(0.0, 0.01, 0.005, 50.0), 5.0, 100.0, (0.05, 0.0)),
    ("rest-front-turning", state(0.0, 0.3, 0.0, 0.0), 0.0, 200.0, (0.04, 0.0)),
    ("rest-motor-downhill", state(0.0, 0.0, 0.0, 150.0), 10.0, 300.0, (-0.05, 0.0)),
]


def random_cases(n=200, seed=12345):
    rng = np.random.default_rng(seed)
    out = []
    for j in range(n):
        if j % 5 == 0:                                   # launch: rear wheel spinning
            v = rng.uniform(0.0, 2.0)
            st = state(v, v * rng.uniform(0.9, 1.0), v + rng.uniform(0.5, 4.0),
                       rng.uniform(100, 450))
        else:
            v = rng.uniform(0.0, 15.0)
            st = state(v, v * rng.uniform(0.7, 1.3), v * rng.uniform(0.7, 1.3),
                       rng.uniform(0.0, 450.0))
        st["x"] = rng.uniform(0.0, 500.0)
        road = (round(rng.uniform(-0.05, 0.05), 6), round(rng.uniform(0.0, 1.0 / 20.0), 6))
        out.append((f"random{j}", st, rng.uniform(0.0, V_FULL), rng.uniform(0.0, 550.0), road))
    return out


def compare(cases, modes, rel=1e-9, floor=1e-9):
    """Rows (case, mode, quantity, ref, kernel, |diff|, tolerance) that differ; faults apart."""
    rows, faults, done = [], [], []
    for (balance, battery), params in modes.items():
        car = car_dict(params)
        for name, st, V, M, road in cases:
            ref = reference_rhs(st, V, M, car, road, balance, battery)
            f, dy, o = kernel(params, st, V, M, road)
            if ref["fault"] != f and f not in ref["faults"]:
                faults.append((name, (balance, battery), ref["fault"], f))
                continue
            if f:
                continue
            done.append((name, (balance, battery), ref, dy, o))
    # a quantity's scale: its largest magnitude over the states; for powers, of all powers
    # (a power that is 0 in exact arithmetic, e.g. P_chain at eta = 1, is a difference of
    # products of the size of the others)
    scale = {}
    for _, _, ref, _, _ in done:
        for rk, _ in PAIRS:
            scale[rk] = max(scale.get(rk, 0.0), abs(ref[rk]))
    p_scale = max([v for k, v in scale.items() if k.startswith("P_")], default=0.0)
    for k in scale:
        if k.startswith("P_"):
            scale[k] = p_scale
    for name, mode, ref, dy, o in done:
        checks = [(rk, ref[rk], o[kk]) for rk, kk in PAIRS]
        checks += [("dy:" + rk, ref[rk], dy[i]) for rk, i in DY.items() if rk != "dx"]
        checks += [("dy:dx", ref["dx"], dy[L.X])]
        for q, a, b in checks:
            s = scale.get(q.removeprefix("dy:"), abs(a))
            tol = max(rel * abs(a), floor * s)
            if not abs(a - b) <= tol:
                rows.append((name, mode, q, a, b, abs(a - b), tol))
    return rows, faults, len(done)


def _report(rows, faults):
    lines = [f"fault: {n} {m}: reference {a}, kernel {b}" for n, m, a, b in faults]
    lines += [f"{n} {m} {q}: reference {a!r}, kernel {b!r}, |diff| {d:.3g} > {t:.3g}"
              for n, m, q, a, b, d, t in rows[:60]]
    return "\n".join(lines)


def test_fixed_states_all_modes():
    rows, faults, n = compare(CASES, MODES)
    assert n >= 4 * 8
    assert not rows and not faults, _report(rows, faults)


def test_random_states():
    rows, faults, n = compare(random_cases(), {("whole_car", "buck"): MODES[("whole_car", "buck")]})
    assert n > 150
    assert not rows and not faults, _report(rows, faults)


def test_random_states_paper_modes():
    modes = {k: v for k, v in MODES.items() if k != ("whole_car", "buck")}
    rows, faults, n = compare(random_cases(60, seed=7), modes)
    assert not rows and not faults, _report(rows, faults)


def test_launch_simulation():
    """10 s at full voltage from exact rest: kernel (RK4, default dt) vs reference (Radau)."""
    params = CarParams()
    tel = simulate(10.0, V_FULL, params=params)
    ref = reference_simulate(10.0, lambda t: V_FULL, car=car_dict(params), rtol=1e-10,
                             t_eval=np.asarray(tel.t))
    assert np.array_equal(ref["t"], tel.t)
    dv = np.abs(ref["v"] - tel.v)
    assert dv.max() <= 1e-5, (dv.max(), tel.t[np.argmax(dv)])
    assert np.abs(ref["x"] - tel.x).max() <= 1e-4
    for k in ("omega_f", "omega_b"):
        assert np.abs(ref[k] - getattr(tel, k)).max() * R <= 1e-4, k
    assert np.abs(ref["E_batt"] - tel.E_batt).max() <= 1e-5 * ref["E_batt"][-1]


def test_wind():
    """Head and tail wind (air.v_wind > 0 head): rest, held or released, and cruise."""
    cases = [c for c in CASES if c[0].startswith(("rest", "cruise", "coast"))]
    for v_wind in (-6.0, 4.0):
        modes = {("whole_car", "buck"): CarParams().replace(v_wind=v_wind)}
        rows, faults, n = compare(cases, modes)
        assert n > 10
        assert not rows and not faults, _report(rows, faults)


OTHER_CARS = {
    "short-high": CarParams().replace(**{"body.w": 0.5, "body.l_f": 0.7, "body.l_b": 0.35}),
    "i12-5-eta-1": CarParams().replace(i12=5.0, eta=1.0, J_r=0.05),
    "rear-brakes-wind": CarParams().replace(balance=0.1, roll_scale=2.0, v_wind=2.0),
}
EDGE = [
    ("omega-beyond-table", state(60.0, 60.0, 63.0, 100.0), V_FULL, 0.0, FLAT),
    ("hard-brake-downhill", state(14.0, 13.0, 13.0, 0.0), 0.0, 550.0, (-0.05, 0.0)),
    ("launch-uphill", state(0.5, 0.5, 2.0, 450.0), V_FULL, 0.0, (0.05, 0.0)),
]


def test_other_cars_and_faults():
    """Other cars (wheel lifts, eta = 1, rear-biased brakes with a head wind); the kernel's
    fault must be one of the reference's (the spec sets no order among simultaneous faults)."""
    cases = CASES + EDGE + random_cases(80, seed=3)
    for params in OTHER_CARS.values():
        for balance, battery in (("whole_car", "buck"), ("paper", "paper")):
            rows, faults, n = compare(cases, {(balance, battery): params.replace(
                body=balance, battery=battery)})
            assert n > 50
            assert not rows and not faults, _report(rows, faults)


def test_accelerate_then_brake_to_a_stop():
    """5 s at full voltage, then 550 N m: both wheels lock and the car slides to rest.

    Known difference (not in the spec): the kernel ends the slide by setting v = 0 once it is
    below ~1 mm/s ("stop within a step", E_stick); the reference, following the spec, lets v
    decay exponentially (slip = -v/v_eps below v_eps). Compared to 1e-5 m/s up to that stop.
    """
    params = CarParams()

    def V(t):
        return V_FULL if t < 5.0 else 0.0

    def M(t):
        return 0.0 if t < 5.0 else 550.0

    tel = simulate(10.0, V, M, params=params)
    ref = reference_simulate(10.0, V, M, car=car_dict(params), t_eval=np.asarray(tel.t),
                             breaks=[5.0])
    moving = tel.v > 0.0
    t_stop = tel.t[np.argmax(~moving & (tel.t > 5.0))]
    assert 6.0 < t_stop < 7.0
    dv = np.abs(ref["v"] - tel.v)
    assert dv[tel.t < t_stop].max() <= 1e-5
    assert ref["v"][tel.t >= t_stop].max() <= 1e-3           # the rest: the kernel's snap only
    assert np.abs(ref["x"] - tel.x).max() <= 1e-4


def test_launch_uphill_in_a_curve():
    """10 s launch at full voltage on a 3 % grade in a 30 m radius curve (a Track built from
    arrays), from rest with no brake: both models hold the car while the current builds (the
    hill hold, docs/physics.md section 8) and agree on the launch; at 2 V, whose stall torque
    cannot lift the grade, both roll back at once."""
    from mvm_env.simulate import PhysicsError
    from mvm_env.track import Track, TrackWarning

    from reference_model import FAULT_ROLLBACK, ReferenceFault

    s = np.linspace(0.0, 2000.0, 2001)
    with pytest.warns(TrackWarning, match="crosses itself"):   # 10 turns of a 30 m circle
        track = Track.from_arrays(s, 0.03 * s, np.full(s.size, 1.0 / 30.0), smoothing_m=0.0)
    params = CarParams()
    car = car_dict(params)

    def road(x):
        _, grade, kappa = track.at(x)
        return float(grade), float(kappa)

    assert road(100.0) == pytest.approx((0.03, 1.0 / 30.0), rel=1e-12)
    with pytest.raises(PhysicsError, match="rolls back"):
        simulate(1.0, 2.0, params=params, track=track)
    with pytest.raises(ReferenceFault) as info:
        reference_simulate(0.01, lambda t: 2.0, car=car, road_fn=road)
    assert info.value.code == FAULT_ROLLBACK

    tel = simulate(10.0, V_FULL, params=params, track=track)
    ref = reference_simulate(10.0, lambda t: V_FULL, car=car, road_fn=road,
                             t_eval=np.asarray(tel.t))
    assert tel.x[-1] > 30.0 and tel.v.min() >= 0.0
    assert np.abs(ref["v"] - tel.v).max() <= 1e-5
    assert np.abs(ref["E_pot"] - tel.E_pot).max() <= 1e-5 * ref["E_pot"][-1]
    assert np.abs(ref["E_corner"] - tel.E_corner).max() <= 1e-5 * ref["E_corner"][-1]


def test_hill_start_at_full_voltage_against_the_reference():
    """Full voltage from rest on +2 %, no brake: held at exactly x = 0 while the current builds,
    then the same launch as the reference model (its own loop, solved by Brent, and a
    stiff Radau integration), with the energy audit closed."""
    from mvm_env.simulate import PhysicsError
    from mvm_env.track import Track

    s = np.arange(0.0, 1001.0)
    track = Track.from_arrays(s, 0.02 * s, name="hill 2 %", smoothing_m=0.0)
    params = CarParams()
    with pytest.raises(PhysicsError, match="rolls back"):    # no drive: nothing holds +2 %
        simulate(0.1, 0.0, params=params, track=track)
    start = simulate(0.01, V_FULL, params=params, track=track, control_dt=0.01, record_dt=1e-4)
    assert start.M_brakef[0] != 0.0 and start.M_brakeb[0] != 0.0   # held, no brake commanded
    turning = start.t[start.omega_b > 0.0]
    assert 2e-4 <= turning[0] <= 1e-3                   # the drive comes in within a millisecond
    assert start.x[start.t < turning[0]].max() == 0.0
    tel = simulate(5.0, V_FULL, params=params, track=track, record_dt=0.001)
    ref = reference_simulate(5.0, lambda t: V_FULL, car=car_dict(params),
                             road_fn=lambda x: (0.02, 0.0), t_eval=np.asarray(tel.t),
                             method="Radau", rtol=1e-9)
    # of the largest value; the current errs most in its first millisecond, 6e-4 A of 100 A
    for k, tol in (("v", 1e-6), ("x", 1e-6), ("I", 2e-6)):
        scale = max(np.abs(ref[k]).max(), 1.0)
        assert np.abs(ref[k] - getattr(tel, k)).max() <= tol * scale, k
    assert tel.x[-1] > 5.0
    assert abs(tel.energy_audit().residual_rel) <= 1e-6


@pytest.mark.parametrize("paper_body", [False, True])
def test_the_load_loop_slope_is_the_derivative(paper_body):
    """The load loop's slope dN_b_next/dN_b and its curvature (derivatives._at_load) against
    central differences of the loop body itself, over driving, coasting and braking states of
    a car whose rotor is chained or overruns."""
    from mvm_env.physics.derivatives import _at_load

    params = CarParams.paper() if paper_body else CarParams()
    p, tab = pack(params)
    rng = np.random.default_rng(1)
    g = p[L.P_G]
    checked = 0
    for _ in range(200):
        v = rng.uniform(0.5, 15.0)
        omega_f = v / p[L.P_R] * rng.uniform(0.95, 1.05)
        omega_b = v / p[L.P_R] * rng.uniform(0.9, 1.2)
        mu_f, mu_b = rng.uniform(-0.3, 0.3), rng.uniform(-0.5, 0.8)
        free = rng.random() < 0.3
        M_em = 0.0 if free else rng.uniform(0.0, 30.0)
        J_rc = 0.0 if free else p[L.P_J_R]
        M_bf, M_bb = rng.uniform(0.0, 50.0, 2) * (rng.random() < 0.3)
        args = (p, tab, v, omega_f, omega_b, mu_f, mu_b, rng.uniform(0, 0.01), 1.0, g,
                g * rng.uniform(-0.02, 0.02), rng.uniform(0.0, 20.0), M_em, rng.uniform(0, 0.5),
                M_bf, M_bb, J_rc, M_em, 0.0, 0.0)
        N = rng.uniform(0.3, 0.6) * p[L.P_M0] * g
        _, slope, curve = _at_load(N, *args)[18:]
        h = 1e-3
        up, down = _at_load(N + h, *args), _at_load(N - h, *args)
        if not np.isfinite(slope):
            continue                    # a held wheel: the secant's case
        assert slope == pytest.approx((up[0] - down[0]) / (2 * h), rel=1e-6, abs=1e-9)
        assert curve == pytest.approx((up[19] - down[19]) / (2 * h), rel=1e-5, abs=1e-12)
        checked += 1
    assert checked > 150
