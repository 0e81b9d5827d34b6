"""The env's reference runs of docs/env.md: python tests/reference_runs.py (the controllers of
tests/test_rewards.py)."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from test_rewards import CONTROLLERS, run  # noqa: E402

PULSE = "pulse 9 / glide 6 m/s"
ROWS = [("Sprint", "full", "full voltage"), ("Sprint", "pulse-glide", PULSE),
        ("Sprint", "idle", "idle"), ("TimeTrial", "full", "full voltage"),
        ("EnergyBudget", "full", "full voltage (cut when spent)"),
        ("EnergyBudget", "pulse-glide", PULSE), ("Eco", "pulse-glide", PULSE),
        ("Eco", "full", "full voltage"), ("Eco", "12 V", "constant 12 V")]

print("| format | controller | result | return |\n|---|---|---|---|")
for fmt, key, label in ROWS:
    r = run(fmt, CONTROLLERS[fmt][key])
    race = r["race"]
    if fmt in ("TimeTrial", "EnergyBudget"):
        res = f"{race['distance']:.1f} m, {race['energy_Wh']:.1f} Wh"
    elif race["finished"]:
        res = f"{race['time']:.2f} s, {race['energy_Wh']:.1f} Wh"
    else:
        res = f"DNF at {race['distance']:.1f} m"
    print(f"| {fmt} | {label} | {res} | {r['G']:.3f} |")
