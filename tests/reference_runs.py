"""The README's reference runs of the env: python tests/reference_runs.py (controllers of test_rewards)."""
import sys; sys.path.insert(0, str(__import__("pathlib").Path(__file__).parent))
from test_rewards import CONTROLLERS, run
rows = [("Sprint", "full", "full voltage"), ("Sprint", "pulse-glide", "pulse 9 / glide 6 m/s"), ("Sprint", "idle", "idle"),
        ("TimeTrial", "full", "full voltage"), ("EnergyBudget", "full", "full voltage (cut when spent)"),
        ("EnergyBudget", "pulse-glide", "pulse 9 / glide 6 m/s"), ("Eco", "pulse-glide", "pulse 9 / glide 6 m/s"),
        ("Eco", "full", "full voltage"), ("Eco", "12 V", "constant 12 V")]
print("| format | controller | result | return |\n|---|---|---|---|")
for fmt, key, label in rows:
    r = run(fmt, CONTROLLERS[fmt][key]); race = r["race"]
    if fmt in ("TimeTrial", "EnergyBudget"):
        res = f"{race['distance']:.1f} m, {race['energy_Wh']:.1f} Wh"
    elif race["finished"]:
        res = f"{race['time']:.2f} s, {race['energy_Wh']:.1f} Wh"
    else:
        res = f"DNF at {race['distance']:.1f} m"
    print(f"| {fmt} | {label} | {res} | {r['G']:.3f} |")
