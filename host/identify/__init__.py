"""Identification of the arm and its servos from logged runs (docs/method.md §16)."""

from myoarm.host.identify.base import BaseParameters, base_parameters
from myoarm.host.identify.fit import Identification, Run, fitted_arm, identify, parameter_table

__all__ = ["BaseParameters", "Identification", "Run", "base_parameters", "fitted_arm",
           "identify", "parameter_table"]
