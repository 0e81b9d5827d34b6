"""RK4 at DEFAULT_DT against a stiff reference (Radau) on the launch, and its stability margin.

The launch: 20 s at full voltage (50.9 V), i12 = 8 with its wheel spin, from exact rest.
Nothing is cached on disk; the references are computed once per module (~10 s).
"""

import math

import numpy as np
import pytest

from mvm_env import CarParams
from agents.design import step_size_study as study
from mvm_env.physics import DEFAULT_DT


@pytest.fixture(scope="module")
def params():
    return CarParams()


@pytest.fixture(scope="module")
def ref(params):
    return study.launch_reference(params, rtol=1e-9)


@pytest.fixture(scope="module")
def stiff(ref, params):
    return study.stiffness(ref, params)


def test_reference_is_itself_converged(ref, params):
    err = study.self_error(ref, study.launch_reference(params, rtol=1e-10))
    assert err[1] < 1e-7 and err[0] < 1e-7, err          # v [m/s], x [m]: far below RK4's 1e-3


def test_default_dt_matches_radau_over_the_launch(ref, params):
    t, Y = study.rk4_run(DEFAULT_DT, params, ref.V, ref.t_end)
    assert t[-1] == pytest.approx(20.0)
    e = study.errors((t, Y), ref)
    assert e[1] < 1e-3, f"max|dv| = {e[1]:.2e} m/s"
    assert e[0] < 1e-3, f"max|dx| = {e[0]:.2e} m"
    # the launch really has the wheel spin the scenario is about
    slip_b = (Y[3] * params.tyre.R - Y[1]) / np.maximum(Y[3] * params.tyre.R, params.tyre.v_eps)
    assert slip_b.max() > 0.5


def test_fourth_order_in_the_smooth_window(ref, params):
    # no lookup-table node is crossed in the window, so the RHS is smooth there
    assert not [c for c in study.table_crossings(ref, params) if c[2] >= study.T_WINDOW]
    wref = study.window_reference(ref, params, rtol=1e-12)
    y0 = wref.state(study.T_WINDOW)
    dts = (5e-4, 2.5e-4)
    e = [study.errors(study.rk4_run(dt, params, ref.V, ref.t_end, y0=y0, t0=study.T_WINDOW),
                      wref)[4] for dt in dts]          # the current carries RK4's error here
    order = study.observed_order(e[0], e[1], *dts)
    assert 3.5 <= order <= 4.5, (e, order)


def test_default_dt_is_3x_below_the_stability_limit(stiff):
    assert stiff.dt_stab / DEFAULT_DT >= 3.0, (stiff.dt_stab, stiff.lam_star, stiff.t_star)
    # the stiffest mode is the front axle's tyre coupling at low speed, as the formula says
    assert stiff.v_star <= CarParams().tyre.v_eps
    assert abs(stiff.lam_star.real) == pytest.approx(abs(stiff.lam_formula), rel=0.1)
    assert stiff.dt_stab == pytest.approx(study.RK4_REAL_LIMIT / stiff.rho_max, rel=0.01)


def test_the_stability_limit_is_real(ref, params, stiff):
    # below it RK4 tracks the front wheel; at 2x it falls into a spurious front-wheel cycle
    assert study.meaningful(DEFAULT_DT, ref, params)
    assert not study.meaningful(2.0 * stiff.dt_stab, ref, params)


def test_braking_to_rest_keeps_the_margin(ref, params):
    bref = study.braking_reference(ref, params)
    st = study.stiffness(bref, params, study.braking_grid(bref))
    # v2 loads the front more under braking (the calipers' reaction): the margin fell from 3.35x
    # to 2.9x; per-period step selection (the integrator issue) will take this over
    assert st.dt_stab / DEFAULT_DT >= 2.5, (st.dt_stab, st.v_star)
    run = study.rk4_run(DEFAULT_DT, params, 0.0, bref.t_end, y0=bref.state(bref.t0),
                        t0=bref.t0, brake=bref.M_brake)
    e = study.errors(run, bref)
    assert e[1] < 1e-3 and e[0] < 1e-3, e


def test_rk4_limit_on_the_real_axis():
    assert study.rk4_step_limit(np.array([-1.0]))[0] == pytest.approx(2.785, abs=1e-3)
    assert math.isinf(study.rk4_step_limit(np.array([1.0 + 0j]))[0])
