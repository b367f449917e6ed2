"""grainbreak: crushable polyhedral grains under Non-Smooth Contact Dynamics."""
from . import _core
from .grains import (half_plane_layouts, hull_vertices, oedometer_grains, polyhedron_points, random_polyhedra,
                     random_polyhedron)

__version__ = "0.1.0"
