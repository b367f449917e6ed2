"""The World: the compiled engine plus the grain-level operations that need Python (gmsh meshing)."""
from __future__ import annotations

import numpy as np

from . import _core

__all__ = ["World"]

#: NLGS stopping criteria a World offers (MODEL.md §6): World(..., criterion=...), set_solver(criterion=...).
CRITERIA = ("siconos", "velocity")


def _cross(a, b):
    """Row-wise a x b of two #N by 3 arrays (np.cross costs ~100 us of overhead on a few rows,
    which the crushing loop's kinetic-energy checks paid every 10 steps)."""
    a0, a1, a2 = a[:, 0], a[:, 1], a[:, 2]
    b0, b1, b2 = b[:, 0], b[:, 1], b[:, 2]
    return np.stack((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0), axis=1)


class World(_core.World):
    __doc__ = _core.World.__doc__

    def __init__(self, *args, threads=1, **kwargs):
        """The compiled World's arguments (the class docstring), and ``threads``: threads of each step's detection
        and assembly (:attr:`threads`; default 1, 0 the hardware's; any count gives the same bits)."""
        super().__init__(*args, **kwargs)
        self.threads = threads
        self._grains: list[np.ndarray] = []
        self._mass_inertia = (np.zeros(0), np.zeros((0, 3)))  # per body, extended as bodies are added

    def add_grain(self, grain, density, cohesion_n, cohesion_t=None, friction=None, n_subgrains=12,
                  material="grain", velocity=(0.0, 0.0, 0.0), young_modulus=None, poisson_ratio=0.25):
        """Adds a breakable grain: tetrahedral subgrains glued by a bond on every shared interior face.

        grain: a :class:`grainbreak.meshing.TetMesh` (used as is) or #V by 3 polyhedron vertices
        (meshed with gmsh into about ``n_subgrains`` tetrahedra). density (kg/m^3) of the subgrains;
        cohesion_n, cohesion_t (Pa, default cohesion_n): the bonds' Mohr-Coulomb strengths;
        friction: Coulomb coefficient between bodies of ``material`` (subgrain-subgrain contacts and
        broken bond points), default the World's friction.
        young_modulus (Pa): makes the bonds elastic-brittle (docs/design.md, Bonds), each with the
        stiffness per unit area of the material between the two subgrains' centroids, a distance L
        apart: k_n = E / L, k_t = k_n / (2 (1 + poisson_ratio)). None: rigid bonds (the default,
        the paper's model).

        Returns (grain id, body indices #T).
        """
        from .meshing import TetMesh, interior_faces, mesh_polyhedron

        if cohesion_n is None:
            raise ValueError("add_grain: cohesion_n is required (cohesion_t alone is not a Mohr-Coulomb bond)")
        if young_modulus is not None and not (np.isfinite(young_modulus) and young_modulus > 0):
            raise ValueError(f"add_grain: young_modulus must be finite and > 0 (Pa), got {young_modulus}")
        if not (np.isfinite(poisson_ratio) and -1.0 < poisson_ratio <= 0.5):
            raise ValueError(f"add_grain: poisson_ratio must be in (-1, 0.5], got {poisson_ratio}")
        mesh = grain if isinstance(grain, TetMesh) else mesh_polyhedron(np.asarray(grain, dtype=float), n_subgrains)
        if friction is not None:
            self.set_pair_friction(material, material, friction)
        bodies = np.array([self.add_polyhedron(mesh.tet_vertices(t), density, velocity=velocity, material=material)
                           for t in range(mesh.n_tets)], dtype=np.int64)
        pairs, _ = interior_faces(mesh)
        centroids = self.positions[bodies]
        for s, t in pairs:
            stiffness_n = stiffness_t = None
            if young_modulus is not None:
                stiffness_n = young_modulus / float(np.linalg.norm(centroids[t] - centroids[s]))
                stiffness_t = stiffness_n / (2.0 * (1.0 + poisson_ratio))
            self.add_bond(int(bodies[s]), int(bodies[t]), cohesion_n, cohesion_t, stiffness_n, stiffness_t)
        self._grains.append(bodies)
        return len(self._grains) - 1, bodies

    def dump_fclib(self, path, title: str | None = None) -> None:
        """Writes the last step's problem (W, q, mu) and the World's solution (r, u) as an fclib_local
        HDF5 file (:func:`grainbreak.fclib.write_fclib`), readable by
        :meth:`grainbreak.FrictionProblem.from_fclib` and fclib's tools.

        Points are ordered as in :meth:`local_problem`: bond points first, then those of
        :meth:`contacts`; unknowns (n, t1, t2) in each point's frame. W assembles the Delassus blocks
        J_a M^-1 J_b^T between points sharing a body (at the step's q_m). Bond points are written in
        shifted variables (MODEL.md §6): r~_n = r_n + c_n S h, q~ = q - W (c_n S h e_n), mu = c_t / c_n, so
        the file is a plain Coulomb problem whose solution gives the bonds' impulses back as
        r_n = r~_n - c_n S h. ValueError if the last step had no point.
        """
        from .fclib import CSRMatrix, write_fclib

        p = self.local_problem()
        n = p["mu"].size
        W = CSRMatrix(p["row_ptr"], p["col_index"], p["values"], (3 * n, 3 * n))
        description = (f"grainbreak World step {self.step_count} (t = {self.time:.9g} s, dt = {self.dt:.9g} s): "
                       f"{n} points, of which {int(np.count_nonzero(p['shift']))} intact bond points in "
                       "shifted variables")
        write_fclib(path, W, p["q"], p["mu"], r=p["r"], u=p["u"],
                    title=title or f"grainbreak step {self.step_count}", description=description)

    @property
    def grains(self):
        """Body indices of each grain added with add_grain (list of arrays)."""
        return list(self._grains)

    def fragments(self, bodies=None, sieve=False):
        """Fragments (MODEL.md §5): bodies connected by intact bond points.

        bodies: the bodies to consider (default: every body that is not fixed).
        Returns a dict: ``label`` (per considered body, fragments numbered 0..F-1), ``bodies`` (the
        considered body indices), and per fragment ``volume`` (m^3), ``mass`` (kg) and ``size`` (the
        volume-equivalent diameter (6 V / pi)^(1/3), m). With ``sieve=True`` also ``sieve_size``:
        the intermediate principal extent of the fragment's vertices
        (:func:`grainbreak.granulometry.sieve_size`).
        """
        if bodies is None:
            bodies = np.array([i for i in range(self.num_bodies) if not self.is_fixed(i)], dtype=np.int64)
        from .granulometry import fragment_sizes

        bodies = np.asarray(bodies, dtype=np.int64)
        _, label = np.unique(self.fragment_labels()[bodies], return_inverse=True)
        volumes = self.volumes[bodies]
        size, mass = fragment_sizes(label, volumes, masses=self.masses[bodies])
        result = {"label": label, "bodies": bodies, "volume": np.bincount(label, volumes), "mass": mass,
                  "size": size}
        if sieve:
            result["sieve_size"], _ = fragment_sizes(label, volumes, measure="sieve",
                                                     subgrain_points=[self.body_vertices(int(i)) for i in bodies])
        return result

    def kinetic_energy(self, bodies=None):
        """Translational + rotational kinetic energy (J) of ``bodies`` (default all; fixed bodies
        contribute nothing), the rotation in each body's principal frame."""
        masses, inertias = self._mass_inertia
        if len(masses) != self.num_bodies:  # bodies were added: masses and principal inertias never change
            masses = self.masses
            inertias = np.array([self.inertia(i) for i in range(self.num_bodies)]).reshape(-1, 3)
            self._mass_inertia = (masses, inertias)
        index = slice(None) if bodies is None else np.asarray(bodies, dtype=np.int64)
        v = self.velocities[index]
        w = self.angular_velocities[index]
        q = self.orientations[index]
        # w in the body frame, R^T w, R the rotation of the unit quaternion (w, x, y, z): the
        # rotation by the conjugate quaternion.
        qw, qv = q[:, :1], q[:, 1:]
        t = 2.0 * _cross(qv, w)
        w_body = w - qw * t + _cross(qv, t)
        return 0.5 * float((masses[index] * (v * v).sum(axis=1)).sum() + (inertias[index] * w_body * w_body).sum())
