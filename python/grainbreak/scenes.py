"""Scene builders shared by the tests, the benchmarks and the demos (one place, one meaning)."""
from __future__ import annotations

import itertools

import numpy as np

from .world import World

__all__ = ["rotation_matrix", "regular_tetrahedron", "box_vertices", "open_box", "incline", "box_stack", "drop", "load_npz", "cube_tetrahedra",
           "bonded_blocks", "impact_grain_mesh", "grain_impact", "grain_crushing"]


def regular_tetrahedron(edge=1.0, center=(0.0, 0.0, 0.0)):
    """#4 by 3 vertices of a regular tetrahedron with the given edge length, centroid at ``center``."""
    v = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], dtype=float)
    return v * (edge / (2 * np.sqrt(2))) + np.asarray(center, dtype=float)


def box_vertices(center, half_extents):
    """#8 by 3 corners of an axis-aligned box."""
    c = np.asarray(center, dtype=float)
    h = np.asarray(half_extents, dtype=float)
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
    return c + signs * h


def open_box(world, inner, thickness, floor_z=0.0, material="wall"):
    """Fixed floor and four walls around an inner section ``inner = (Lx, Ly, H)`` centred on x = y = 0.

    Returns the body indices (floor, -x, +x, -y, +y).
    """
    lx, ly, hz = inner
    t = thickness
    bodies = [world.add_box((0, 0, floor_z - t / 2), (lx / 2 + t, ly / 2 + t, t / 2), fixed=True, material=material)]
    for sign in (-1, 1):
        bodies.append(world.add_box((sign * (lx / 2 + t / 2), 0, floor_z + hz / 2), (t / 2, ly / 2 + t, hz / 2),
                                    fixed=True, material=material))
    for sign in (-1, 1):
        bodies.append(world.add_box((0, sign * (ly / 2 + t / 2), floor_z + hz / 2), (lx / 2, t / 2, hz / 2),
                                    fixed=True, material=material))
    return bodies


def incline(angle, friction, dt=1e-3, g=9.81, size=0.1, density=1000.0, theta=0.5, **world_args):
    """A cube resting on a fixed floor, gravity tilted by ``angle`` (rad) about y: the incline test.

    Returns (world, block index). The slope runs along +x.
    """
    gravity = (g * np.sin(angle), 0.0, -g * np.cos(angle))
    world = World(dt, gravity=gravity, theta=theta, friction=friction, **world_args)
    world.add_box((0, 0, -0.5 * size), (5 * size, 5 * size, 0.5 * size), fixed=True)
    block = world.add_box((0, 0, 0.5 * size), (0.5 * size,) * 3, density=density)
    return world, block


def box_stack(count, size=0.1, density=1000.0, dt=1e-3, friction=0.5, **world_args):
    """``count`` equal cubes stacked on a fixed floor, touching exactly. Returns (world, [boxes bottom to top])."""
    world = World(dt, friction=friction, **world_args)
    world.add_box((0, 0, -0.5 * size), (2 * size, 2 * size, 0.5 * size), fixed=True)
    boxes = [world.add_box((0, 0, (k + 0.5) * size), (0.5 * size,) * 3, density=density) for k in range(count)]
    return world, boxes


def drop(n_tetrahedra=20, n_boxes=10, size=0.05, seed=0, dt=2e-4, friction=0.4, density=2600.0, **world_args):
    """Tetrahedra and boxes of random orientation dropped into a fixed open box (the demo scene).

    Bodies are placed on a jittered lattice above the floor so that none overlap at start.
    Returns (world, list of falling bodies).
    """
    rng = np.random.default_rng(seed)
    world = World(dt, friction=friction, **world_args)
    count = n_tetrahedra + n_boxes
    per_side = int(np.ceil(np.sqrt(count / 2)))
    pitch = 1.8 * size
    inner = (per_side * pitch + size, per_side * pitch + size, 4 * size)
    open_box(world, inner, thickness=size)
    bodies = []
    for k in range(count):
        layer, cell = divmod(k, per_side * per_side)
        ix, iy = divmod(cell, per_side)
        center = np.array([(ix - (per_side - 1) / 2) * pitch, (iy - (per_side - 1) / 2) * pitch,
                           1.5 * size + layer * pitch]) + rng.uniform(-0.1, 0.1, 3) * size
        rotation = rotation_matrix(rng.normal(size=4))
        if k < n_tetrahedra:
            local = regular_tetrahedron(edge=1.2 * size)
        else:
            local = box_vertices((0, 0, 0), (0.5 * size, 0.35 * size, 0.25 * size))
        bodies.append(world.add_polyhedron(local @ rotation.T + center, density,
                                           velocity=rng.normal(0, 0.05, 3)))
    return world, bodies


def rotation_matrix(q):
    """3 by 3 rotation of the unit quaternion q = (w, x, y, z) (the World's orientation layout)."""
    w, x, y, z = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def load_npz(path, **overrides):
    """A World from a neutral scene file (plain arrays, e.g. LMGC90's Aqueduc_PR exported).

    Layout (all SI, world coordinates): ``vertices`` (#V by 3) and ``vertex_offsets`` (#B+1) give
    each body's vertices; ``density`` (#B,), ``fixed`` (#B,) and optional ``is_plane`` (#B,);
    scalars ``dt``, ``theta``, ``gravity`` (3,), ``tolerance``, ``alert_distance``, ``friction``
    (default pair coefficient), optional ``friction_block_block`` / ``friction_block_plane``, and
    ``nlgs_iter_per_check`` x ``nlgs_max_checks`` (the sweep limit). Bodies flagged ``is_plane``
    get material ``"plane"``, the others ``"block"``. Keyword ``overrides`` replace World settings.

    Returns (world, info) where info holds ``nb_steps`` and the arrays read.
    """
    import numpy as np  # local: keeps the module's import light

    try:
        data = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise ValueError(f"{path}: not a readable .npz scene ({exc})") from exc
    required = ["vertices", "vertex_offsets", "density", "fixed", "dt", "theta", "gravity"]
    missing = [k for k in required if k not in data.files]
    if missing:
        raise ValueError(f"{path}: missing arrays {missing}")
    vertices = np.asarray(data["vertices"], dtype=float)
    offsets = np.asarray(data["vertex_offsets"], dtype=np.int64)
    n = len(offsets) - 1
    if n < 1 or offsets[0] != 0 or offsets[-1] != len(vertices) or np.any(np.diff(offsets) < 0):
        raise ValueError(f"{path}: vertex_offsets do not partition vertices")
    for key in ("density", "fixed"):
        if len(data[key]) != n:
            raise ValueError(f"{path}: {key} has {len(data[key])} entries for {n} bodies")
    is_plane = np.asarray(data["is_plane"], dtype=bool) if "is_plane" in data.files else np.zeros(n, dtype=bool)
    scalar = lambda key, default=None: float(data[key]) if key in data.files else default  # noqa: E731
    max_iterations = 1000
    if "nlgs_iter_per_check" in data.files and "nlgs_max_checks" in data.files:
        max_iterations = int(data["nlgs_iter_per_check"]) * int(data["nlgs_max_checks"])
    settings = dict(dt=scalar("dt"), gravity=tuple(np.asarray(data["gravity"], dtype=float)),
                    theta=scalar("theta"), friction=scalar("friction", 0.3),
                    alert=scalar("alert_distance"), tolerance=scalar("tolerance", 1e-4),
                    max_iterations=max_iterations)
    settings.update(overrides)
    world = World(**settings)
    if "friction_block_block" in data.files:
        world.set_pair_friction("block", "block", scalar("friction_block_block"))
    if "friction_block_plane" in data.files:
        world.set_pair_friction("block", "plane", scalar("friction_block_plane"))
    fixed = np.asarray(data["fixed"], dtype=bool)
    density = np.asarray(data["density"], dtype=float)
    for i in range(n):
        world.add_polyhedron(vertices[offsets[i]:offsets[i + 1]], density[i], fixed=bool(fixed[i]),
                             material="plane" if is_plane[i] else "block")
    info = {"nb_steps": int(data["nb_steps"]) if "nb_steps" in data.files else None,
            "is_plane": is_plane, "fixed": fixed}
    return world, info


def cube_tetrahedra(origin, size):
    """The 6 tetrahedra (6 by 4 by 3 vertices) of the Kuhn subdivision of an axis-aligned cube.

    Every tetrahedron holds the main diagonal; faces x, y or z = const are split along their
    diagonal parallel to (1, 1, 0)-type directions, the same way on opposite faces, so that two
    stacked cubes meet on conforming triangles.
    """
    origin = np.asarray(origin, dtype=float)
    tets = []
    for perm in itertools.permutations(range(3)):
        corner = np.zeros(3)
        vertices = [corner.copy()]
        for axis in perm:
            corner[axis] = 1.0
            vertices.append(corner.copy())
        tets.append(origin + size * np.array(vertices))
    return np.array(tets)


def bonded_blocks(size=0.1, cohesion_n=1e4, cohesion_t=None, cells=1, internal_factor=100.0, density=2000.0,
                  dt=1e-3, friction=0.5, lower_fixed=True, stiffness_n=None, stiffness_t=None, **world_args):
    """Two cubes stacked on z (lower one at z in [-size, 0]), each cut into cells^3 sub-cubes of 6
    tetrahedra (Kuhn), so that the interface z = 0 (area size^2) is split into 2 cells^2 triangles.

    Tetrahedra inside each cube are bonded with ``internal_factor`` times the cohesion (rigid
    bonds); the two cubes are bonded across the interface with ``cohesion_n`` / ``cohesion_t``,
    elastic-brittle if ``stiffness_n`` / ``stiffness_t`` (N/m^3) are given (World.add_bond).
    Gravity is off unless given. Returns (world, lower tets, upper tets, interface bond indices).
    """
    world_args.setdefault("gravity", (0.0, 0.0, 0.0))
    world = World(dt, friction=friction, **world_args)
    step = size / cells
    corners = [np.array([i, j, k]) * step for i in range(cells) for j in range(cells) for k in range(cells)]
    lower = [world.add_polyhedron(t, density, fixed=lower_fixed)
             for c in corners for t in cube_tetrahedra(c + (0, 0, -size), step)]
    upper = [world.add_polyhedron(t, density) for c in corners for t in cube_tetrahedra(c, step)]
    strong_t = None if cohesion_t is None else internal_factor * cohesion_t
    centers = world.positions
    near = lambda i, j: np.linalg.norm(centers[i] - centers[j]) < 1.5 * step  # noqa: E731
    for group in (lower, upper):
        for i, j in itertools.combinations(group, 2):
            if near(i, j):
                _bond_if_shared(world, i, j, internal_factor * cohesion_n, strong_t)
    interface = []
    for i in lower:
        for j in upper:
            k = _bond_if_shared(world, i, j, cohesion_n, cohesion_t, stiffness_n, stiffness_t) if near(i, j) else None
            if k is not None:
                interface.append(k)
    return world, lower, upper, interface


def _bond_if_shared(world, i, j, cohesion_n, cohesion_t, stiffness_n=None, stiffness_t=None):
    try:
        return world.add_bond(i, j, cohesion_n, cohesion_t, stiffness_n, stiffness_t)
    except ValueError as exc:
        if "share no face" in str(exc):
            return None
        raise


def impact_grain_mesh(max_size=0.04, n_subgrains=12, seed=3):
    """The grain of grain_impact (paper §2: 5 half-planes of 2 vertices, elongation 1) meshed into
    about ``n_subgrains`` tetrahedra: a TetMesh."""
    from .grains import random_polyhedron
    from .meshing import mesh_polyhedron

    return mesh_polyhedron(random_polyhedron(max_size, 1.0, 5, 2, seed=seed), n_subgrains)


def grain_impact(cohesion, speed=2.0, max_size=0.04, n_subgrains=12, seed=3, density=2600.0, friction=0.5,
                 dt=2e-5, tolerance=1e-4, mesh=None):
    """A breakable grain (paper §2: 5 half-planes of 2 vertices, elongation 1) meshed into about
    ``n_subgrains`` tetrahedra, just above a fixed plate and moving down at ``speed`` (m/s).

    mesh: a TetMesh to use instead of meshing (e.g. one impact_grain_mesh() for several
    cohesions: gmsh's mesh of this grain can change with the process's earlier gmsh calls, see
    meshing.mesh_polyhedron). Returns (world, grain body indices).
    """
    from .meshing import TetMesh

    if mesh is None:
        mesh = impact_grain_mesh(max_size, n_subgrains, seed)
    world = World(dt, friction=friction, tolerance=tolerance, max_iterations=5000)
    world.add_box((0, 0, -0.25 * max_size), (2.5 * max_size, 2.5 * max_size, 0.25 * max_size), fixed=True,
                  material="plate")
    lift = np.array([0.0, 0.0, mesh.points[:, 2].min() - 0.01 * max_size])
    _, bodies = world.add_grain(TetMesh(mesh.points - lift, mesh.tets), density, cohesion,
                                velocity=(0.0, 0.0, -speed))
    return world, bodies


def grain_crushing(mesh, cohesion, *, dt=2e-5, density=2700.0, friction=0.5, plate_half_extents=None,
                   plate_density=10.0, gravity=(0.0, 0.0, -9.81), tolerance=1e-6, max_iterations=5000,
                   breaking="status", row_order_seed=None, young_modulus=None):
    """Paper §3's single-grain crushing scene (crushing.crush runs it): a breakable grain between a
    fixed lower plate and an upper plate that may move along z only (x, y and rotations locked).

    mesh: the grain's TetMesh in world coordinates, used where it is: the lower plate's top face
    at its lowest z, the upper plate's bottom face at its highest z, both centred on the mesh's x-y
    centre (middle of its bounding box). plate_half_extents: (3,) m, default (1.5 d, 1.5 d, 0.01)
    with d the mesh's diameter (plates 3 d wide, 2 cm thick). cohesion: c_n = c_t (Pa); friction:
    every pair's Coulomb coefficient; young_modulus: elastic-brittle bonds (World.add_grain) when
    given. Returns (world, grain body indices, lower plate, upper plate).
    """
    from .grains import diameter
    from .world import World

    lo, hi = mesh.points.min(axis=0), mesh.points.max(axis=0)
    d = diameter(mesh.points)
    half = np.array([1.5 * d, 1.5 * d, 0.01]) if plate_half_extents is None else np.asarray(plate_half_extents, float)
    world = World(dt, gravity=tuple(gravity), friction=friction, tolerance=tolerance, max_iterations=max_iterations,
                  breaking=breaking)
    if row_order_seed is not None:
        world.row_order_seed = row_order_seed
    cx, cy = 0.5 * (lo[:2] + hi[:2])
    lower = world.add_box((cx, cy, lo[2] - half[2]), tuple(half), fixed=True, material="plate")
    upper = world.add_box((cx, cy, hi[2] + half[2]), tuple(half), density=plate_density, material="plate")
    world.impose_velocity(upper, linear=(0.0, 0.0, None), angular=(0.0, 0.0, 0.0))
    bond_args = {} if young_modulus is None else {"young_modulus": young_modulus}
    _, grain = world.add_grain(mesh, density, cohesion, **bond_args)
    return world, grain, lower, upper

