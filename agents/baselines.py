"""Every baseline driver by name, for every format and car: tuned ones from the cache (or tuned
now), the untuned circuit drivers with their class defaults.

    >>> pol = get_baseline("traction", "Sprint")          # tuned (cache or tune now)
    >>> pol = get_baseline("strong", "Eco")               # the best tuned one of the format
    >>> a = pol(obs)                                      # Policy interface (agents.drivers.policy)

* ``idle``: no voltage, no brake; ``full``: V = V_max throughout.
* Straight formats: ``constant``, ``traction``, ``pulse_glide``
  (``agents.drivers.straight_baselines``).
* Circuit formats (SilesiaRace, SilesiaLap, SilesiaStop, or any track / lap count / stop zone
  through the config; ``agents.drivers.circuit_baselines``): ``constant`` (constant voltage, plus
  the stop manoeuvre where a stop is due), ``adaptive_cruise`` (set speed = f x distance left /
  time left, corner and stop limits, PI on the voltage), ``launch_cruise`` (launch, cruise,
  roll-down to the line and into the stop zone) and ``pulse_glide`` (the hill- and corner-aware
  one); ``plan_tracker`` and ``replan`` (``agents.plan_drivers``, untuned).
* ``strong``: the best tuned family of the format.

Tuning and its cache: ``agents.drivers.tuned``.
"""

from __future__ import annotations

import difflib

from agents.drivers import tuned
from agents.drivers.policy import ConstantPolicy
from agents.drivers.tuned import CIRCUIT_FORMATS, decoder_for, is_circuit, task_config, tuned_policy
from agents.plan_drivers.plan_tracker import PlanTracker, freewheel_tracker
from agents.plan_drivers.replan import ReplanDriver

#: names get_baseline accepts; "strong" = the best tuned controller of the format
BASELINES = ("idle", "full", "constant", "traction", "pulse_glide", "adaptive_cruise",
             "launch_cruise", "plan_tracker", "replan", "strong")
#: circuit drivers that are not tuned: their parameters are the defaults of their class
UNTUNED = ("plan_tracker", "replan")


def get_baseline(name, fmt, params=None, config=None, *, cache_dir=None, tune_missing=True,
                 save=True, budget="default"):
    """A baseline Policy by name for a format and car (tuned ones from the cache or tuned now).

    name: idle, full, constant (best constant voltage), traction, pulse_glide, strong.
    """
    if name not in BASELINES:
        close = difflib.get_close_matches(str(name), BASELINES, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ValueError(f"baseline = {name!r}: unknown{hint} (valid: {', '.join(BASELINES)})")
    cfg = task_config(fmt, config)
    if name == "idle":
        return ConstantPolicy(-1.0, -1.0, name="idle")
    if name == "full":
        return ConstantPolicy(1.0, -1.0, name="full")
    kw = dict(cache_dir=cache_dir, tune_missing=tune_missing, save=save, budget=budget)
    if name in UNTUNED:
        if not is_circuit(fmt):
            raise ValueError(f"baseline = {name!r}: a circuit driver (formats "
                             f"{', '.join(CIRCUIT_FORMATS)}), not {fmt}")
        pol = build(name, {}, decoder_for(cfg, params))
        pol.tuned = {"params": {}}                    # its class's defaults
        return pol
    return tuned_policy(name, fmt, params, cfg, **kw)


def build(name, params_dict, decoder):
    """A Policy from a driver's parameter dict: a tuned family's, or an untuned driver's."""
    if name == "plan_tracker":
        if decoder.params.powertrain.freewheel:
            return freewheel_tracker(decoder, **params_dict)
        return PlanTracker(decoder, **params_dict)
    if name == "replan":
        return ReplanDriver(decoder, **params_dict)
    return tuned.build(name, params_dict, decoder)

