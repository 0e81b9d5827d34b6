"""The paper's Figures 17-21 (section 5): qualitative facts the default car must reproduce."""

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mvm_env import CarParams
from agents.design.paper_figures import (
    FIGURES,
    accel_brake,
    launch,
    make_figures,
    max_launch_slip,
    onset_ratio,
    peak_slip,
    spin_metrics,
    spins,
    stop_metrics,
)
from mvm_env.physics.tyre import pacejka
from agents.cli.paper import main


@pytest.fixture(scope="module")
def launch8():
    return launch(8.0)


@pytest.fixture(scope="module")
def onset():
    return onset_ratio()


@pytest.fixture(scope="module")
def braking():
    return accel_brake()


def test_peak_slip_is_the_pacejka_maximum():
    t = CarParams().tyre
    s = peak_slip()

    def mu(x):
        return pacejka(x, t.c1, t.c2, t.c3, t.c4)

    assert 0.09 < s < 0.11
    assert mu(s) == pytest.approx(t.c1, rel=1e-9)
    assert mu(s) > mu(s - 1e-3) and mu(s) > mu(s + 1e-3)


def test_spin_then_grip_spike_at_ratio_8(launch8):
    m = spin_metrics(launch8)
    assert m.spins and m.max_slip > 0.5               # the wheels really spin, not just touch
    assert 0.0 < m.t_spin < 0.05 < m.t_grip < 2.0     # spin at launch, grip while speeding up
    assert m.spike >= 1.15 * m.plateau                # sharp rise above the sliding force
    assert m.dip <= 0.85 * m.spike                    # ...followed by a dip
    assert m.has_spike
    # the same fact seen from F_tb alone: after its first maximum it rises again by > 15 %
    assert m.rebound > 0.15
    # slip returns below the peak slip and stays there
    after = launch8.t > m.t_grip
    assert np.all(launch8.slip_b[after] <= m.s_peak)


def test_no_spike_below_the_onset():
    tel = launch(3.0)
    m = spin_metrics(tel)
    assert not m.spins and m.max_slip < m.s_peak
    assert not m.has_spike
    assert m.rebound < 1e-3                           # F_tb only falls after its launch max
    assert not spins(3.0)


def test_onset_ratio_bisection(onset):
    assert onset.hi - onset.lo <= 1e-3
    assert onset.lo < onset.ratio < onset.hi
    assert onset.max_slip_lo <= onset.s_peak < onset.max_slip_hi
    assert 3.3 < onset.ratio < 4.2                    # default car: near the quasi-static 3.6
    # monotone on either side: clearly grips below, clearly spins (runs away) above
    assert max_launch_slip(onset.ratio - 0.1) < onset.s_peak
    assert max_launch_slip(onset.ratio + 0.1) > 0.5


def test_onset_ratio_rejects_a_bad_bracket():
    with pytest.raises(ValueError, match="lo = 5"):
        onset_ratio(lo=5.0, hi=8.0)
    with pytest.raises(ValueError, match="hi = 2"):
        onset_ratio(lo=1.0, hi=2.0)
    with pytest.raises(ValueError, match="tol"):
        onset_ratio(tol=0.0)


def test_load_transfer_while_accelerating():
    tel = launch(8.0, duration=10.0, record_dt=1e-3)
    N_f0, N_b0 = CarParams().static_normal_loads()
    assert tel.N_b[0] == pytest.approx(N_b0) and tel.N_f[0] == pytest.approx(N_f0)
    acc = tel.a > 0.3
    assert acc.sum() > 0.5 * len(tel.t)
    assert np.all(tel.N_b[acc] > N_b0) and np.all(tel.N_f[acc] < N_f0)
    assert np.allclose(tel.N_f + tel.N_b, CarParams().m0 * 9.81)          # VIII


def test_braking_stops_without_reversing(braking):
    b = braking
    assert np.all(b.v >= 0.0)
    st = stop_metrics(b)
    assert st.v_brake > 8.0                                   # it was moving at brake onset
    assert 0.5 < st.time < 5.0 and st.distance > 0.0
    assert b.v[-1] < 1e-6 and np.all(b.v[b.t > 5.0 + st.time] < 1e-3)
    after = b.t >= 5.0
    assert np.all(b.V[after] == 0.0) and np.all(b.V[~after] == CarParams().battery.V_batt)
    rolling = after & (b.omega_f > 0) & (b.omega_b > 0)      # held wheels: the torque that acts
    assert rolling.sum() > 100 and np.allclose((b.M_brakef + b.M_brakeb)[rolling], 500.0)
    assert np.all((b.M_brakef + b.M_brakeb)[after] <= 500.0 + 1e-9)
    # decelerates while moving, from the first step on (at 5.0 s itself the tyre slips,
    # which are states, still push: the brake acts on the wheels, the wheels on the road)
    assert np.all(b.a[(b.t > 5.0) & (b.v > 0.1)] < 0.0)
    assert st.min_slip_f > -0.5 and st.min_slip_b > -0.5      # 500 N*m: no wheel locks


def test_full_brake_torque_locks_the_front_wheels():
    # why Fig 20/21 brake with 500 N*m and not M_brake_max: at 550 N*m the fronts lock, with
    # the paper's IX (the default here); the whole car's balance loads them enough to roll
    st = stop_metrics(accel_brake(CarParams().brakes.M_brake_max))
    assert st.min_slip_f < -0.99
    assert st.distance > stop_metrics(accel_brake()).distance
    v2 = stop_metrics(accel_brake(CarParams().brakes.M_brake_max, params=CarParams()))
    assert v2.min_slip_f > -0.5 and v2.distance < st.distance


def test_main_writes_every_figure_and_csv(tmp_path, capsys):
    out = tmp_path / "figs"
    assert main(["--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "onset ratio" in text and "spike" in text and "stops" in text
    for name in FIGURES:
        png, csv_path = out / f"{name}.png", out / f"{name}.csv"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert 5_000 < png.stat().st_size < 150_000
        with open(csv_path) as fh:
            rows = list(csv.reader(fh))
        assert rows[0][0] == "t" and len(rows) > 100
        assert all(np.isfinite(float(v)) for v in rows[-1])
    assert len(list(out.iterdir())) == 2 * len(FIGURES)
    with open(out / "fig17_tractive_force.csv") as fh:
        header = next(csv.reader(fh))
    assert {"F_tb_i12_4", "F_tb_i12_6", "F_tb_i12_8"} <= set(header)


def test_missing_matplotlib_names_the_plot_extra(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    monkeypatch.setitem(sys.modules, "matplotlib.figure", None)
    with pytest.raises(ImportError, match=r'pip install -e "\.\[plot\]"'):
        make_figures(tmp_path)
    assert main(["--out", str(tmp_path)]) == 2         # the command: one line, no traceback
    err = capsys.readouterr().err
    assert 'install the "plot" extra: pip install -e ".[plot]"' in err and len(
        err.strip().splitlines()) == 1


def test_module_is_runnable():
    r = subprocess.run([sys.executable, "-m", "agents", "paper", "--help"], capture_output=True,
                       text=True, timeout=60, check=False, cwd=Path(__file__).resolve().parents[1])
    assert r.returncode == 0 and "--out" in r.stdout
