"""grainbreak: crushable polyhedral grains under Non-Smooth Contact Dynamics.

The compiled core (``grainbreak._core``) is re-exported here; pure-Python modules add scene
builders, output and analysis. See MODEL.md in the project docs for the physics.
"""
from ._core import ConvergenceWarning, convex_hull, mass_properties
from .world import World
from . import scenes, vtk

__version__ = "0.1.0"

__all__ = ["World", "ConvergenceWarning", "convex_hull", "mass_properties", "scenes", "vtk"]
