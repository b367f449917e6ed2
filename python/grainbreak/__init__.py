"""grainbreak: crushable polyhedral grains under Non-Smooth Contact Dynamics."""
from . import _core
from .grains import (half_plane_layouts, hull_vertices, oedometer_grains, polyhedron_points, random_polyhedra,
                     random_polyhedron)
from .meshing import (MeshingError, TetMesh, boundary_faces, gmsh_session, interior_faces, mesh_mass_properties,
                      mesh_polyhedra, mesh_polyhedron, orient_tets, read_tet_mesh, tet_centroids, tet_inertias,
                      tet_volumes, validate_tet_mesh, write_tet_mesh)
from .granulometry import (BreakageRatio, breakage_ratio, distribution_area, fractal_area, fragment_labels,
                           fragment_sizes, grain_size_distribution, log_size_breakage, mean_log_size, passing_fraction,
                           running_median, sieve_size, volume_equivalent_diameter)

__version__ = "0.1.0"
