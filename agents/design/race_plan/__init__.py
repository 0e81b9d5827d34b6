"""The race plan for the team, on the real race: Shell Eco-marathon
Europe 2025, Silesia Ring, 11 laps within 35 min, from the circuit optimum
(``agents.optimal.circuit``: the paper's car, NLP; ``agents.optimal.dp``: the freewheel car,
DP with the rotor's spin-up).

    python -m agents race-plan           # everything, into out/race_plan/
    python -m agents race-plan --quick   # coarse grids, a few points (about a minute)
    python -m agents race-plan --out docs/race_plan --figures docs/figures   # the shipped pages

Modules: ``corners`` (corners from the curvature), ``plans`` (the lap optima as LapPlan),
``driver`` (the driver's table: segments, corner targets, time checkpoints), ``figure``,
``energy`` (energy per lap of the 11-lap race), ``gears`` (the i12 sweep), ``sensitivity``
(dJ*/J* per condition), ``stages`` (the stages in order, for agents/cli/race_plan.py).
Nothing heavy is imported here. Details and the measured tables: docs/race_plan.md.
"""
