"""The identify-and-re-plan driver's identification: a glide's deceleration gives back the
rolling scale and the steady wind it was made with."""

import numpy as np
import pytest

from mvm_env import CarParams
from mvm_env.conditions import Wind, wind_components
from mvm_env.track import get_track
from mvm_lab.optimal.qs import QSCar, coast_accel
from mvm_lab.replan import fit_day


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
