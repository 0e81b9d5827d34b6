"""How sharp is a race? Return changes from tiny action perturbations of the strong baseline.

    python benchmarks/rl_sensitivity.py                    # Sprint (default car)
    python benchmarks/rl_sensitivity.py --format Eco --episodes 64

Why RL struggles to improve on the tuned drivers (docs/experiments/straight_formats.md, "What
was tried"): the whole gap between the strong baseline and the reference optimum is ~1e-4 of the
return, while

* a constant perturbation far below what a policy network resolves (0.001 action units of
  voltage = 0.025 V, or a 0.2 N m brake drag) costs about as much, and
* Gaussian exploration noise around the baseline costs more than the gap in expectation
  (the launch sits on the wheel-spin cliff), so the stochastic policy's best mean is a
  more timid launch than the deterministic optimum.

Prints dJ = J(perturbed) - J(baseline) for deterministic perturbations, and E[J] - J for
noise of several standard deviations (``--episodes`` noisy episodes each).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

# the toolkit agents/ is not installed: import it from this checkout
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from agents.baselines import get_baseline  # noqa: E402
from agents.drivers.policy import BasePolicy  # noqa: E402
from agents.drivers.rollout import rollout  # noqa: E402
from mvm_env import CarParams  # noqa: E402


class Perturbed(BasePolicy):
    """base(obs) + offset (2,) + sigma (2,) * N(0, 1) per step, clipped to [-1, 1].

    The base's brake is first raised to a1 = 0, the edge of "no brake" (mvm_env.actions:
    M_brake = max(a1, 0) M_brake_max): the same car, but a brake perturbation now brakes.
    """

    def __init__(self, base, offset=(0.0, 0.0), sigma=0.0, seed=0):
        self.base, self.offset = base, np.asarray(offset, float)
        self.sigma = np.asarray(sigma, float)
        self.rng = np.random.default_rng(seed)
        self.name = "perturbed"

    def act(self, obs):
        a = self.base.act(obs).astype(np.float64)
        a[:, 1] = np.maximum(a[:, 1], 0.0)
        a = a + self.offset
        if np.any(self.sigma > 0):
            a = a + self.sigma * self.rng.standard_normal(a.shape)
        return np.clip(a, -1.0, 1.0)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--format", default="Sprint")
    ap.add_argument("--episodes", type=int, default=64, help="noisy episodes per sigma")
    a = ap.parse_args(argv)
    cfg = {"format": a.format}
    base = get_baseline("strong", a.format, tune_missing=False)
    car = CarParams()
    M_max, V_max = car.brakes.M_brake_max, car.battery.V_batt
    J0 = float(rollout(base, cfg)["return"][0])
    print(f"{a.format}: strong baseline ({base.name}) J = {J0:.6f}")
    print("| perturbation (every step) | dJ |\n|---|---|")
    for label, off in [(f"voltage -0.001 ({-0.0005 * V_max:.3f} V)", (-0.001, 0.0)),
                       (f"voltage +0.001 (+{0.0005 * V_max:.3f} V)", (0.001, 0.0)),
                       (f"brake +3.2e-4 ({3.2e-4 * M_max:.2f} N m)", (0.0, 3.2e-4)),
                       (f"brake +5e-6 ({5e-6 * M_max:.4f} N m)", (0.0, 5e-6))]:
        dJ = float(rollout(Perturbed(base, off), cfg)["return"][0]) - J0
        print(f"| {label} | {dJ:+.2e} |")
    print("\n| Gaussian noise on one component, std in action units | E[J] - J | s.e. |")
    print("|---|---|---|")
    for k, (unit, scale) in enumerate([("V", V_max / 2), ("N m brake", M_max)]):
        for sigma in (0.002, 0.005, 0.016, 0.05):
            sig = np.zeros(2)
            sig[k] = sigma
            r = rollout(Perturbed(base, sigma=sig), cfg, seeds=list(range(a.episodes)))["return"]
            print(f"| {sigma:g} ({sigma * scale:.2f} {unit}) | {r.mean() - J0:+.2e} | "
                  f"{r.std() / np.sqrt(len(r)):.1e} |")


if __name__ == "__main__":
    main()
