"""grainbreak: crushable polyhedral grains under Non-Smooth Contact Dynamics.

The compiled core (``grainbreak._core``) is re-exported here; pure-Python modules add grain
generation (``grains``), meshing (``meshing``), analysis (``granulometry``), single-grain
crushing (``crushing``), the oedometer (``oedometer``), scene builders (``scenes``) and output (``vtk``). See docs/MODEL.md for the physics.
"""
from ._core import ConvergenceWarning, convex_hull, mass_properties
from .fclib import FrictionProblem, frictional_error
from .world import World
from .grains import oedometer_grains, random_polyhedron
from .meshing import TetMesh, mesh_polyhedron, read_tet_mesh, write_tet_mesh
from .granulometry import breakage_ratio, grain_size_distribution
from . import crushing, grains, granulometry, meshing, oedometer, results, scenes, vtk

__version__ = "0.1.0"

__all__ = ["World", "ConvergenceWarning", "FrictionProblem", "frictional_error", "convex_hull",
           "mass_properties", "random_polyhedron", "oedometer_grains", "TetMesh", "mesh_polyhedron",
           "read_tet_mesh", "write_tet_mesh", "breakage_ratio", "grain_size_distribution",
           "crushing", "grains", "granulometry", "meshing", "oedometer", "results", "scenes", "vtk"]
