"""The identify-and-re-plan driver: a glide's deceleration gives back the rolling scale and
the steady wind it was made with; the driver that re-plans on them beats the nominal
schedule on a windy day."""

import numpy as np
import pytest

from mvm_env import CarParams
from mvm_env.conditions import Wind, wind_components
from mvm_env.params import load_car
from mvm_env.track import get_track
from agents.baselines import get_baseline
from agents.optimal.quasi_steady import C_I12, C_R, QSCar, coast_accel, drive, drive_accel
from agents.plan_drivers.plan_tracker import PlanTracker
from agents.drivers.policy import ObsDecoder
from agents.plan_drivers.replan import DRIVE, V_MIN_DRIVE, ReplanDriver, fit_day
from agents.drivers.rollout import rollout


def test_fit_day_recovers_rolling_and_wind_from_glides():
    track = get_track("silesia_ring_2025")
    rng = np.random.default_rng(0)
    s = rng.uniform(0.0, track.length, 300)
    v = rng.uniform(4.0, 9.0, 300)
    grade = np.interp(s, np.arange(track.n) * track.ds, track.grade)
    truth = CarParams().replace(roll_scale=0.9)
    car = QSCar.from_params(truth)
    hd = np.interp(s, np.arange(track.n) * track.ds, track.heading)
    w = wind_components(Wind(speed=3.0, from_deg=100.0), hd)[0]
    a = np.array([coast_accel(v[i], grade[i], 0.0, w[i], False, car.c, *car.M_res,
                              *car.mu_roll) for i in range(len(v))])
    a += rng.normal(0.0, 0.005, len(a))                   # a gusty coast-down
    day = fit_day({"s": s, "v": v, "a": a, "grade": grade, "kappa": np.zeros_like(s)},
                  CarParams(), track, fit_mass=False)
    assert day["roll_scale"] == pytest.approx(0.9, abs=0.03)
    assert day["wind_speed"] == pytest.approx(3.0, abs=0.3)
    assert abs((day["wind_from_deg"] - 100.0 + 180) % 360 - 180) < 10.0
    assert day["m_driver"] == CarParams().body.m_driver


def test_with_no_glides_the_prior_keeps_the_nominal_day():
    track = get_track("silesia_ring_2025")
    s = np.linspace(100.0, 130.0, 5)                    # a few samples along one heading
    v = np.full(5, 7.0)
    car = QSCar.from_params(CarParams())
    grade = np.interp(s, np.arange(track.n) * track.ds, track.grade)
    a = np.array([coast_accel(v[i], grade[i], 0.0, 0.0, False, car.c, *car.M_res,
                              *car.mu_roll) for i in range(5)]) - 0.05   # 'a head wind'
    day = fit_day({"s": s, "v": v, "a": a, "grade": grade, "kappa": np.zeros(5)},
                  CarParams(), track, dt=0.1)
    # five correlated samples are one measurement: the day moves, but stays near the prior
    assert day["wind_speed"] < 3.0 and 0.8 < day["roll_scale"] < 1.25


def _race(policy, seed):
    cfg = {"format": "SilesiaLap", "car": load_car("freewheel"), "randomize": True}
    r = rollout(policy, cfg, seeds=[seed])["race"]
    return {k: r[k][0] for k in ("finished", "energy_Wh")}


def test_the_driver_learns_a_windy_day_and_beats_the_nominal_schedule():
    """Held-out seed 1000003: a 3.7 m/s wind from 88 deg; the nominal pulse schedule followed
    closed loop spends 20 % over the day's optimum."""
    dec = ObsDecoder({"format": "SilesiaLap", "car": load_car("freewheel")})
    rp = ReplanDriver(dec, replan_at=(150.0, 400.0, 800.0))
    r = _race(rp, 1000003)
    nominal = _race(get_baseline("plan_tracker", "SilesiaLap", load_car("freewheel")), 1000003)
    assert r["finished"] and nominal["finished"]
    assert r["energy_Wh"] < 0.93 * nominal["energy_Wh"]
    fits = rp.fits[0]
    assert [f["x"] >= x for f, x in zip(fits, (150.0, 400.0, 800.0))] == [True] * 3
    last = fits[-1]
    assert last["wind_speed"] == pytest.approx(3.67, abs=0.8)
    assert abs((last["wind_from_deg"] - 88.0 + 180.0) % 360.0 - 180.0) < 35.0


def test_a_race_of_two_laps_replans_at_400_m_and_the_end_of_lap_1():
    dec = ObsDecoder({"format": "SilesiaRace", "laps": 2, "car": load_car("freewheel")})
    rp = ReplanDriver(dec)
    L = float(dec.course.track.length)
    np.testing.assert_allclose(rp.replan_at, [400.0, L])


def test_bad_settings_are_named():
    dec = ObsDecoder({"format": "SilesiaLap", "car": load_car("freewheel")})
    with pytest.raises(ValueError, match="replan_at"):
        ReplanDriver(dec, replan_at=(150.0, 5000.0))
    with pytest.raises(ValueError, match="not a circuit format"):
        ReplanDriver(ObsDecoder({"format": "Sprint", "car": load_car("freewheel")}))


def test_a_car_too_late_for_any_schedule_keeps_the_one_it_has():
    dec = ObsDecoder({"format": "SilesiaLap", "car": load_car("freewheel")})
    rp = ReplanDriver(dec, replan_at=(400.0,))
    rp.act(np.zeros((1, len(dec.names)), np.float32))            # one row
    row = rp._rows[0]
    rp.day = lambda row, j: {"m_driver": 75.0, "roll_scale": 1.0, "wind_speed": 0.0,
                             "wind_from_deg": 0.0}
    T = float(dec.task.time_limit)
    d = {"x": np.array([400.0]), "v": np.array([1.0]), "t": np.array([T - 5.0]),
         "coupled": np.array([1.0])}
    rp._replan(row, d, 0)
    assert row["driver"] is rp.nominal
    assert row["fits"][-1]["kept"] == "schedule" and "finishes" in row["fits"][-1]["error"]


def test_drive_accel_inverts_the_quasi_steady_drive():
    """A second way round: drive(v, a) gives the current, L_sr(I) I^2 its torque, and the
    acceleration at that torque is a again."""
    car = QSCar.from_params(CarParams(), slip=False)      # omega_m = i12 v / R exactly
    c, (Lx, Ly), (Mx, My), (rx, ry) = car.c, car.L_sr, car.M_res, car.mu_roll
    for v, a, grade, w in [(7.0, 0.0, 0.0, 0.0), (5.0, 0.4, 0.01, 2.0), (9.0, 0.1, -0.01, -3.0)]:
        P, I, V, st = drive(v, a, grade, 0.0, w, True, c, Lx, Ly, Mx, My, rx, ry, car.I_grid,
                            car.M_grid)
        assert st == 0 and I > 1.0
        M_em = np.interp(I, Lx, Ly) * I * I
        om = c[C_I12] * v / c[C_R]
        assert drive_accel(v, M_em, om, grade, 0.0, w, c, Mx, My, rx, ry) == \
            pytest.approx(a, abs=1e-3)


def test_fit_day_recovers_rolling_and_wind_from_drive_samples():
    """The paper's car never glides: it learns the day from the current it drives with."""
    track = get_track("silesia_ring_2025")
    rng = np.random.default_rng(1)
    n = 600
    s = rng.uniform(0.0, track.length, n)
    v = rng.uniform(6.0, 8.0, n)
    sg = np.arange(track.n) * track.ds
    grade = np.interp(s, sg, track.grade)
    truth = QSCar.from_params(CarParams().replace(roll_scale=1.1))
    hd = np.interp(s, sg, track.heading)
    w = wind_components(Wind(speed=3.0, from_deg=250.0), hd)[0]
    c = truth.c
    om = c[C_I12] * v / c[C_R]
    M_em = rng.uniform(1.0, 4.0, n)
    a = np.array([drive_accel(v[i], M_em[i], om[i], grade[i], 0.0, w[i], c, *truth.M_res,
                              *truth.mu_roll) for i in range(n)])
    a += rng.normal(0.0, 0.01, n)
    day = fit_day({"s": s, "v": v, "a": a, "grade": grade, "kappa": np.zeros(n),
                   "kind": np.full(n, DRIVE), "M_em": M_em, "omega": om}, CarParams(), track,
                  fit_mass=False)
    assert day["roll_scale"] == pytest.approx(1.1, abs=0.03)
    assert day["wind_speed"] == pytest.approx(3.0, abs=0.3)
    assert abs((day["wind_from_deg"] - 250.0 + 180) % 360 - 180) < 10.0


def test_a_replanned_plan_keeps_its_own_clock_from_where_it_starts():
    dec = ObsDecoder({"format": "SilesiaLap"})
    T = float(dec.task.time_limit)
    plan = {"x": [400.0, 800.0, dec.task.distance], "v": [7.0, 7.0, 7.0],
            "t": [60.0, 120.0, T], "V": [10.0, 10.0]}
    pt = PlanTracker(dec, plan=plan, margin=0.5)
    assert pt.t_plan[0] == 60.0 and pt.t_plan[-1] == pytest.approx(T - 0.5)


def test_the_paper_car_learns_a_windy_day_from_its_drive():
    """Held-out seed 1000003 (3.7 m/s from 88 deg) on the paper's car: one re-plan at 800 m
    on what the current said, and the race still finishes."""
    dec = ObsDecoder({"format": "SilesiaLap"})
    rp = ReplanDriver(dec, replan_at=(800.0,))
    assert not rp.freewheel and rp.fit_mass
    r = rollout(rp, {"format": "SilesiaLap", "randomize": True}, seeds=[1000003])["race"]
    assert r["finished"][0]
    fit = rp.fits[0][-1]
    assert "J_rest_Wh" in fit and fit["n"] > 300
    assert fit["rest"] == "nlp"                 # the DP's rest, polished by the NLP
    assert fit["wind_speed"] == pytest.approx(3.67, abs=1.2)
    assert abs((fit["wind_from_deg"] - 88.0 + 180.0) % 360.0 - 180.0) < 20.0
    # the mass is fitted (true 79.15 kg); on this windy lap it trades against the wind
    assert fit["m_driver"] != 75.0 and fit["m_driver"] == pytest.approx(79.15, abs=6.0)
    np.testing.assert_allclose(ReplanDriver(dec).replan_at, [150.0, 400.0, 800.0])


def test_a_calm_day_s_drive_fits_the_driver_mass_without_the_launch_bias():
    """An 85 kg driver on a calm SilesiaStop, the mass fitted from the drive: within 1.5 kg.
    With the launch's drive samples below V_MIN_DRIVE (their current still following the
    voltage steps) the same fit landed 4.3 kg low (80.7 kg)."""
    cfg = {"format": "SilesiaStop", "car": load_car("default").replace(m_driver=85.0)}
    rp = ReplanDriver(ObsDecoder({"format": "SilesiaStop"}), fit_mass=True,
                      replan_at=(1300.0,), nlp=False)
    assert rollout(rp, cfg, seeds=[0])["race"]["finished"][0]
    sm = rp._rows[0]["samples"]
    drive_v = np.asarray(sm["v"])[np.asarray(sm["kind"]) == DRIVE]
    assert drive_v.size > 1000 and drive_v.min() > V_MIN_DRIVE
    assert rp.fits[0][-1]["m_driver"] == pytest.approx(85.0, abs=1.5)
