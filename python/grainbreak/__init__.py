"""grainbreak: crushable polyhedral grains under Non-Smooth Contact Dynamics."""
from . import _core

__version__ = "0.1.0"
from .fclib import FrictionProblem, frictional_error
