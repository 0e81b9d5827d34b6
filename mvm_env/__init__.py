"""mvm-env: the University of Debrecen electric prototype race car as a Gymnasium environment."""

from .params import CarParams, ParameterError
from .simulate import PhysicsError, Telemetry, simulate

__all__ = ["CarParams", "ParameterError", "PhysicsError", "Telemetry", "simulate"]
__version__ = "0.1.0"
