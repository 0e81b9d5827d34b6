"""Drivers that need no optimum: the policy interface, rollouts, the tracking law, the
straight and circuit baselines, their tuning and its cache."""
