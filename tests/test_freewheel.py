"""The freewheel drivetrain option (powertrain.freewheel): an overrunning clutch on the rear
sprocket. Kernel (RK4, one clutch mode per step, engagement located) against the independent
reference (tests/reference_model.py: solve_ivp Radau with events at the mode switches), and
the physics it must show: the audit closes, the car coasts farther, the free rotor spins down
on M_res, it engages at matched speed, a standing start works, bad values are refused.
"""

import math

import numpy as np
import pytest
from scipy.integrate import quad

from mvm_env import simulate
from mvm_env.params import CarParams, ParameterError
from mvm_env.physics import N_STATE, layout as L, pack
from mvm_env.physics.rk4 import clutch_mode

from reference_model import car_dict, reference_simulate_freewheel

V_FULL = 50.9
FW = CarParams().replace(freewheel=True)
PAPER_CAR = CarParams()
R = FW.tyre.R
I12 = FW.powertrain.i12
J_R = FW.motor.J_r


def rolling(v, params=FW, coupled=True):
    """A start state at speed v [m/s], wheels rolling, no current, rotor chained (or at rest)."""
    y = np.zeros(N_STATE)
    y[L.V_S] = v
    y[L.OMEGA_F] = y[L.OMEGA_B] = v / R
    y[L.OMEGA_R] = I12 * v / R if coupled else 0.0
    return y


def closes(tel, rtol=1e-9, i=-1):
    """The telemetry's energy audit closes to rtol of the energy that moved."""
    a = tel.energy_audit(i)
    moved = abs(a.E_batt) + abs(a.kinetic) + abs(a.magnetic) + sum(map(abs, a.losses.values()))
    return abs(a.residual) <= rtol * moved + 1e-9


# pulse (full voltage), glide (V = 0) long enough for the rotor to stop, pulse again
PULSES = ((0.0, V_FULL), (4.0, 0.0), (16.0, V_FULL))
T_PG = 18.0


def pulse_glide(t):
    return [V for t0, V in PULSES if t >= t0 - 1e-9][-1]


@pytest.fixture(scope="module")
def pg_runs():
    tel = simulate(T_PG, pulse_glide, params=FW, record_dt=0.01)
    ref = reference_simulate_freewheel(T_PG, pulse_glide, car=car_dict(FW), rtol=1e-10,
                                       t_eval=np.asarray(tel.t),
                                       breaks=[t0 for t0, _ in PULSES[1:]])
    return tel, ref


def test_pulse_and_glide_matches_the_reference(pg_runs):
    """States agree within 2e-6 m/s and 2e-6 m (measured 4e-7), wheel speeds within 1e-5 m/s
    at the rim, the rotor within 3e-3 rad/s (1e-3 in its 5000 rad/s^2 spin-up), E_batt and
    E_res within 1e-6 (1e-7); the reference's own floor (rtol 1e-10 vs 1e-11) is 1e-10 m/s."""
    tel, ref = pg_runs
    assert np.array_equal(ref["t"], tel.t)
    kinds = [k for _, k in ref["switches"]]
    assert kinds == ["release", "rotor at rest", "engage"], ref["switches"]
    dv = np.abs(ref["v"] - tel.v)
    assert dv.max() <= 2e-6, (dv.max(), tel.t[np.argmax(dv)])
    assert np.abs(ref["x"] - tel.x).max() <= 2e-6
    for k in ("omega_f", "omega_b"):
        assert np.abs(ref[k] - getattr(tel, k)).max() * R <= 1e-5, k
    dr = np.abs(ref["omega_r"] - tel.omega_r)
    assert dr.max() <= 3e-3, (dr.max(), tel.t[np.argmax(dr)])
    for k in ("E_batt", "E_res", "E_chain"):
        assert np.abs(ref[k] - getattr(tel, k)).max() <= 1e-6 * ref[k][-1], k
    # the modes agree at every sample away from a switch (10 ms of it)
    t_sw = np.array([t for t, _ in ref["switches"]])
    away = np.min(np.abs(tel.t[:, None] - t_sw[None, :]), axis=1) > 0.01
    assert np.array_equal(ref["free"][away], tel.free[away])
    assert tel.free.any() and not tel.free[-1]


def test_pulse_and_glide_audit_closes(pg_runs):
    tel, _ = pg_runs
    audit = tel.energy_audit()
    assert closes(tel), audit.table()
    assert 0.0 <= tel.E_clutch[-1] <= 1e-9          # engaged at matched speed: no impact
    assert tel.E_chain[-1] > 0.0 and tel.E_res[-1] > 0.0
    for i in range(1, len(tel), 50):                  # and at every stretch from the start
        assert closes(tel, 1e-8, i)


def test_glide_decouples_and_the_chain_carries_nothing(pg_runs):
    tel, _ = pg_runs
    free = tel.free == 1.0
    assert np.all(tel.omega_r[free] < I12 * tel.omega_b[free])
    coupled = ~free
    assert np.array_equal(tel.omega_r[coupled], I12 * tel.omega_b[coupled])
    glide = free & (tel.t > 4.5) & (tel.t < 15.9)
    assert glide.sum() > 400
    assert np.all(tel.M_wheel[glide] == 0.0) and np.all(tel.P_chain[glide] == 0.0)
    assert np.all(tel.coupled == 1.0 - tel.free)


def test_free_rotor_spins_down_as_M_res_says():
    """From 25 km/h at V = 0 and no current the clutch releases within milliseconds (once the
    rear tyre carries the wheel), and then J_r d omega_r / dt = -M_res(omega_r) alone: the
    kernel's stopping time against the quadrature of J_r / M_res(omega) d omega, and
    omega_r(t) against solve_ivp of that ODE."""
    from scipy.integrate import solve_ivp

    tab = FW.motor.M_res
    v0 = 25 / 3.6
    w0 = I12 * v0 / R
    tel = simulate(12.0, 0.0, params=FW, y0=rolling(v0), record_dt=0.001)
    i1 = int(np.argmax(tel.free == 1.0))
    t1, w1 = tel.t[i1], tel.omega_r[i1]
    assert t1 <= 0.01 and tel.free[i1:].all() and w1 > 0.99 * w0
    t_stop = t1 + quad(lambda w: J_R / tab(w), 0.0, w1, points=tab.x[1:8], epsabs=1e-12)[0]
    stopped = tel.t[np.argmax(tel.omega_r == 0.0)]
    assert 8.0 < t_stop < 11.0
    assert abs(stopped - t_stop) <= 1.5e-3, (stopped, t_stop)
    span = (tel.t >= t1) & (tel.t <= t_stop - 0.05)
    sol = solve_ivp(lambda t, w: [-tab(w[0]) / J_R], (t1, t_stop - 0.05), [w1],
                    t_eval=tel.t[span], rtol=1e-12, atol=1e-10)
    assert np.abs(sol.y[0] - tel.omega_r[span]).max() <= 1e-6 * w0
    # the rotor's kinetic energy goes into its friction (the chain took a little first)
    assert tel.E_res[-1] == pytest.approx(0.5 * J_R * w0 ** 2, rel=1e-3)
    assert tel.E_chain[-1] < 1e-3 * tel.E_res[-1]
    assert closes(tel)


def test_freewheel_car_coasts_farther():
    """From the same 25 km/h, V = 0 for 60 s, to rest: the rotor's friction and the chain no
    longer brake the freewheel car (it keeps only the rotor's kinetic energy as E_res)."""
    y0 = rolling(25 / 3.6)
    fw = simulate(60.0, 0.0, params=FW, y0=y0)
    paper = simulate(60.0, 0.0, params=PAPER_CAR, y0=y0)
    assert fw.x[-1] > paper.x[-1] + 30.0             # both at rest by then (E_stick)
    assert np.all(fw.v[1:3000] > paper.v[1:3000])   # faster all the way, until the paper's stops
    assert paper.E_res[-1] > 3.0 * fw.E_res[-1]     # the paper's rotor drags all the way
    assert fw.E_chain[-1] < 0.01 < 10.0 < paper.E_chain[-1]   # (the first ms, coupled)
    assert closes(fw) and closes(paper)


def test_engagement_at_matched_speed(pg_runs):
    """The pulse after the glide: the rotor spins up from rest and the clutch closes when
    omega_r reaches i12 omega_b (located within the step), with no impact loss; the spin-up
    is paid by the battery."""
    tel, ref = pg_runs
    after = tel.t > 16.0
    j = np.argmax(after & (tel.free == 0.0))          # first coupled sample of the pulse
    assert tel.t[j] < 16.2
    t_ref = next(t for t, k in ref["switches"] if k == "engage")
    assert tel.t[j - 1] - 1e-9 < t_ref <= tel.t[j] + 1e-9
    assert tel.omega_r[j - 1] < I12 * tel.omega_b[j - 1]
    assert tel.omega_r[j] == I12 * tel.omega_b[j]
    assert tel.E_clutch[-1] <= 1e-9
    i0 = np.argmax(tel.t >= 16.0)
    assert tel.omega_r[i0] == 0.0
    spin_up = 0.5 * J_R * tel.omega_r[j] ** 2
    assert tel.E_batt[j] - tel.E_batt[i0] > spin_up


def test_engagement_with_a_mismatch_is_a_plastic_impact():
    """A start state with the rotor ahead of the sprocket: the clutch closes at once; the
    angular momentum J_b omega_b + i12 J_r omega_r is kept and the energy lost is booked."""
    y0 = rolling(5.0)
    y0[L.OMEGA_R] = I12 * y0[L.OMEGA_B] + 30.0
    p, tab = pack(FW)
    J_b = p[L.P_J_B]
    y = y0.copy()
    clutch_mode(y, 0.0, 0.0, p, tab, np.empty(N_STATE))   # a step's start: the impact
    h0 = J_b * y0[L.OMEGA_B] + I12 * J_R * y0[L.OMEGA_R]
    h1 = J_b * y[L.OMEGA_B] + I12 * J_R * y[L.OMEGA_R]
    assert h1 == pytest.approx(h0, rel=1e-14)
    assert y[L.OMEGA_B] > y0[L.OMEGA_B] and y[L.V_S] == y0[L.V_S]   # the road takes no impulse
    lost = 0.5 * J_b * J_R / (J_b + I12 ** 2 * J_R) * 30.0 ** 2
    assert y[L.E_CLUTCH] == pytest.approx(lost, rel=1e-12)
    assert y[L.OMEGA_R] == I12 * y[L.OMEGA_B]
    tel = simulate(2.0, 10.0, params=FW, y0=y0)
    audit = tel.energy_audit()
    assert audit.losses["clutch engagement"] == pytest.approx(lost, rel=1e-12)
    assert abs(audit.residual) <= 1e-9 * (audit.E_batt + lost)


def test_standing_start_on_the_freewheel_car():
    """Exact rest stays exact rest; a launch never decouples and is the paper's car's launch."""
    rest = simulate(2.0, 0.0, 100.0, params=FW)
    assert np.all(rest.states == 0.0)
    fw = simulate(8.0, V_FULL, params=FW)
    paper = simulate(8.0, V_FULL, params=PAPER_CAR)
    assert np.all(fw.coupled == 1.0) and fw.v[-1] > 8.0
    for name in ("x", "v", "omega_b", "I", "E_batt", "omega_r"):
        a, b = getattr(fw, name), getattr(paper, name)
        assert np.allclose(a, b, rtol=1e-9, atol=1e-9), name


def test_fixed_step_freewheel_audit():
    """An explicit step (dt) crosses release and engagement too, and the audit stands."""
    tel = simulate(T_PG, pulse_glide, params=FW, dt=2e-4)
    assert tel.free.any() and tel.coupled[-1] == 1.0
    assert closes(tel, 1e-8)


def test_freewheel_parameter_file_and_errors(tmp_path):
    path = tmp_path / "car.toml"
    FW.to_toml(path)
    text = path.read_text()
    assert "freewheel = true" in text
    assert CarParams.from_toml(path) == FW
    assert CarParams().powertrain.freewheel is False
    path.write_text(text.replace("freewheel = true", "freewheel = 1"))
    with pytest.raises(ParameterError, match=r"powertrain\.freewheel = 1: must be true or false"
                                             r".*allowed values: true, false"):
        CarParams.from_toml(path)
    for bad in ("yes", 0.0, None):
        with pytest.raises(ParameterError, match=r"powertrain\.freewheel = .*true or false"):
            CarParams().replace(freewheel=bad)
    assert math.isclose(pack(FW)[0][L.P_FREEWHEEL], 1.0)
    assert pack(PAPER_CAR)[0][L.P_FREEWHEEL] == 0.0


def test_default_car_keeps_its_params_hash():
    """The car's dict is the key of the cached optima in agents: the flag is left out at its
    default, so the paper's car hashes as before; a freewheel car is another car."""
    import hashlib
    import json
    from pathlib import Path

    def digest(params):
        blob = json.dumps(params.to_dict(), sort_keys=True, default=float).encode()
        return hashlib.sha256(blob).hexdigest()

    cache = Path(__file__).parents[1] / "agents" / "data" / "optimal_Sprint.json"
    assert digest(CarParams()) == json.loads(cache.read_text())["params_hash"]
    assert "freewheel" not in CarParams().to_dict()["powertrain"]
    assert FW.to_dict()["powertrain"]["freewheel"] is True
    assert digest(FW) != digest(CarParams())
    assert CarParams.from_dict(FW.to_dict()) == FW
