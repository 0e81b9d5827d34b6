"""Step-size study: fixed-step RK4 against a stiff reference solver (Radau)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from agents.cli import need, prog, tool
from agents.design.step_size_study import (
    BRAKE_FROM,
    BRAKE_TORQUE,
    SLIP_TOL,
    STATE_SCALE,
    T_SPLIT,
    T_WINDOW,
    braking_reference,
    braking_scan,
    convergence,
    errors,
    largest_meaningful_dt,
    launch_reference,
    markdown_table,
    plot,
    rk4_run,
    rows_at,
    self_error,
    stiffness,
    table_crossings,
    v_eps_effect,
    v_eps_table,
    window_reference,
    write_csv,
)
from mvm_env.params import CarParams
from mvm_env.physics import DEFAULT_DT


def say(*a):
    print(*a, flush=True)


@tool("step-size-study")
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog=prog("step-size-study"),
                                 description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True, help="output folder for convergence.csv/.png")
    ap.add_argument("--no-v-eps", action="store_true", help="skip the v_eps comparison")
    args = ap.parse_args(argv)
    need("matplotlib")                    # the plot comes last, after minutes of solves
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    params = CarParams()
    ref = launch_reference(params)
    floor = self_error(ref, launch_reference(params, rtol=1e-10))
    wref = window_reference(ref, params)
    floor_w = self_error(wref, window_reference(ref, params, rtol=1e-13))
    stiff = stiffness(ref, params)
    rows = convergence(params=params, ref=ref, wref=wref, stiff=stiff)
    write_csv(rows, out / "convergence.csv")
    dt_max = largest_meaningful_dt(ref, params)
    kinks = table_crossings(ref, params)
    scale = ", ".join(f"{v:g}" for v in STATE_SCALE)
    say(f"## RK4 convergence: launch at {ref.V} V, i12 = {params.powertrain.i12:g}, "
         f"{ref.t_end:g} s from exact rest (v_eps = {params.tyre.v_eps} m/s)\n")
    say(f"Reference: Radau rtol = {ref.rtol:g}, atol = rtol x ({scale}) for (x, v, omega_f, "
         f"omega_b, I), the first {T_SPLIT * 1e3:g} ms separately; {ref.n_steps} steps, "
         f"{ref.n_rhs} RHS calls, {ref.seconds:.1f} s. Against rtol = 1e-10: max|dv| = "
         f"{floor[1]:.1e} m/s, max|dx| = {floor[0]:.1e} m, max|dI| = {floor[4]:.1e} A. "
         f"t(100 m) = {ref.time_to(100.0):.4f} s.\n")
    say(f"Smooth window {T_WINDOW:g}-{ref.t_end:g} s: the last lookup-table node is crossed at "
         f"t = {kinks[-1][2]:.2f} s ({kinks[-1][0]} = {kinks[-1][1]:g}); RK4 restarted from the "
         f"reference state at {T_WINDOW:g} s, against Radau rtol = {wref.rtol:g} (self-error "
         f"against 1e-13: max|dx| = {floor_w[0]:.0e} m, max|dI| = {floor_w[4]:.0e} A).\n")
    say(markdown_table(rows, floor_w))
    say(f"\nStiffest point of the launch: t = {stiff.t_star * 1e3:.2f} ms (front wheels just "
         f"released), v = {stiff.v_star:.2e} m/s, F_nf = {stiff.F_nf_star:.0f} N, slip_f = "
         f"{stiff.slip_f_star:.4f}: lambda = {stiff.lam_star.real:.0f}{stiff.lam_star.imag:+.0f}j "
         f"1/s; mu'(s) F_nf R^2 / (J_f max(v, v_eps)) = {stiff.lam_formula:.0f} 1/s; "
         f"max|lambda| = {stiff.rho_max:.0f} 1/s.")
    say(f"RK4 stability limit dt_stab = {stiff.dt_stab:.3e} s (2.785 / max|lambda| = "
         f"{stiff.dt_stab_real:.3e} s); on the window {stiff.window(T_WINDOW):.2e} s (motor "
         f"current at top speed). Largest dt that still tracks the launch (front slip within "
         f"{SLIP_TOL} of the reference): {dt_max:.3e} s. The wheel spin is a physical "
         f"instability: max Re(lambda) = +{stiff.lam_unstable:.0f} 1/s.")
    say(f"\nBraking to rest from the launch state at {BRAKE_FROM:g} s (V = 0), stiffest point "
         f"(v <= v_eps, front wheels rolling) per braking torque:\n")
    say("| M_brake [N*m] | v [m/s] | slip_f | F_nf [N] | lambda [1/s] | dt_stab [s] "
         "| dt_stab / DEFAULT_DT |\n|---|---|---|---|---|---|---|")
    worst = None
    scan = braking_scan(ref, params)
    for M, st in scan:
        say(f"| {M:g} | {st.v_star:.3f} | {st.slip_f_star:.3f} | {st.F_nf_star:.0f} "
             f"| {st.lam_star.real:.0f} | {st.dt_stab:.3e} | {st.dt_stab / DEFAULT_DT:.2f} |")
        worst = (M, st) if worst is None or st.dt_stab < worst[1].dt_stab else worst
    plot(rows, stiff, floor, out / "convergence.png", worst[1].dt_stab)
    bref = braking_reference(ref, params, brake=worst[0])
    eb = errors(rk4_run(DEFAULT_DT, params, 0.0, bref.t_end, y0=bref.state(bref.t0),
                        t0=bref.t0, brake=bref.M_brake), bref)
    say(f"\nDEFAULT_DT = {DEFAULT_DT:g} s: launch max|dv| = {rows_at(rows).dv:.1e} m/s, "
         f"max|dx| = {rows_at(rows).dx:.1e} m; braking at {worst[0]:g} N*m max|dv| = "
         f"{eb[1]:.1e} m/s, max|dx| = {eb[0]:.1e} m; margin dt_stab / DEFAULT_DT = "
         f"{stiff.dt_stab / DEFAULT_DT:.2f} (launch), {worst[1].dt_stab / DEFAULT_DT:.2f} "
         f"(braking); run time of the 20 s launch {rows_at(rows).seconds:.2f} s.")
    if not args.no_v_eps:
        say(f"\n### Effect of the slip-denominator floor v_eps (braking at {BRAKE_TORQUE:g} "
             "N*m)\n")
        say(v_eps_table(v_eps_effect(params=params)))
    say(f"\nwrote {out / 'convergence.csv'} and {out / 'convergence.png'} "
         f"({time.perf_counter() - t_start:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
