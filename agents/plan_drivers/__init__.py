"""Drivers that follow an optimum: the plan tracker (the nominal optimum closed loop) and the
re-planner (learns the day, re-solves the DP)."""
