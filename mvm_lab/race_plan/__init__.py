"""The race plan for the team (issue 11, "for the team, on the real race"): Shell Eco-marathon
Europe 2025, Silesia Ring, 11 laps within 35 min, from the circuit optimum
(``mvm_lab.optimal.circuit``: the paper's car, NLP; ``mvm_lab.optimal.qs``: the freewheel car,
DP with the rotor's spin-up).

    python -m mvm_lab.race_plan            # everything: docs/race_plan/*, docs/figures/*
    python -m mvm_lab.race_plan --quick    # coarse grids, a few points (about a minute)

Modules: ``corners`` (corners from the curvature), ``plans`` (the lap optima as LapPlan),
``driver`` (the driver's table: segments, corner targets, time checkpoints), ``figure``,
``energy`` (energy per lap of the 11-lap race), ``gears`` (the i12 sweep), ``sensitivity``
(dJ*/J* per condition), ``cli`` (the command). Nothing heavy is imported here. Details and the
measured tables: docs/race_plan.md.
"""
