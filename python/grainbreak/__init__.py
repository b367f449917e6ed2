"""grainbreak: crushable polyhedral grains under Non-Smooth Contact Dynamics.

The compiled core (``grainbreak._core``) is re-exported here; pure-Python modules add scene
builders, output and analysis. See docs/MODEL.md for the physics.
"""
from ._core import ConvergenceWarning, convex_hull, mass_properties
from .fclib import FrictionProblem, frictional_error
from .world import World
from . import scenes, vtk

__version__ = "0.1.0"

__all__ = ["World", "ConvergenceWarning", "FrictionProblem", "frictional_error", "convex_hull",
           "mass_properties", "scenes", "vtk"]
