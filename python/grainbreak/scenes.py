"""Scene builders shared by the tests, the benchmarks and the demos (one place, one meaning)."""
from __future__ import annotations

import itertools

import numpy as np

from .world import World

__all__ = ["rotation_matrix", "regular_tetrahedron", "box_vertices", "open_box", "incline", "box_stack", "box_pyramid", "drop", "size_range_pile", "deposited_pile", "grain_pile", "load_npz", "cube_tetrahedra",
           "bonded_blocks", "bonded_tetrahedron_pairs", "overlapping_cubes", "impact_grain_mesh", "grain_impact", "grain_crushing"]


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


def open_box(world, inner, thickness, floor_z=0.0, material="wall", floor_material=None):
    """Fixed floor and four walls around an inner section ``inner = (Lx, Ly, H)`` centred on x = y = 0.

    floor_material: the floor's material (default ``material``, the walls').
    Returns the body indices (floor, -x, +x, -y, +y).
    """
    lx, ly, hz = inner
    t = thickness
    bodies = [world.add_box((0, 0, floor_z - t / 2), (lx / 2 + t, ly / 2 + t, t / 2), fixed=True,
                            material=material if floor_material is None else floor_material)]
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


def box_pyramid(base=20, size=0.1, spacing=0.0, density=1000.0, dt=1e-3, friction=0.5, **world_args):
    """A 2-D pyramid of equal cubes on a fixed floor: rows of ``base``, base - 1, ..., 1 cubes along
    x, each row centred on the one below, so that every cube above the floor rests on two; cubes
    of a row ``spacing`` apart (m; 0: touching), rows touching exactly.

    Returns (world, [boxes, bottom row first, -x to +x in each row]).
    """
    world = World(dt, friction=friction, **world_args)
    pitch = size + spacing
    world.add_box((0, 0, -0.5 * size), (0.5 * base * pitch + size, 2 * size, 0.5 * size), fixed=True)
    boxes = [world.add_box(((j - (base - row - 1) / 2) * pitch, 0, (row + 0.5) * size), (0.5 * size,) * 3,
                           density=density)
             for row in range(base) for j in range(base - row)]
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


def size_range_pile(n=24, min_size=1e-3, max_size=0.1, seed=0, dt=1e-4, friction=0.4, density=2600.0, **world_args):
    """Tetrahedra and boxes whose sizes (tetrahedron edge, box length) span ``min_size`` to
    ``max_size`` geometrically (every ratio in between), in random order and orientation, one per
    cell of a lattice of pitch 1.3 max_size above the floor of a fixed open box, dropped from rest.

    Returns (world, falling bodies, their sizes #n).
    """
    rng = np.random.default_rng(seed)
    world = World(dt, friction=friction, **world_args)
    sizes = rng.permutation(np.geomspace(min_size, max_size, n))
    per_side = int(np.ceil(np.sqrt(n / 3)))
    pitch = 1.3 * max_size
    open_box(world, (per_side * pitch, per_side * pitch, 4 * max_size), thickness=max_size)
    bodies = []
    for k, size in enumerate(sizes):
        layer, cell = divmod(k, per_side * per_side)
        ix, iy = divmod(cell, per_side)
        center = np.array([(ix - (per_side - 1) / 2) * pitch, (iy - (per_side - 1) / 2) * pitch,
                           (0.5 + layer) * pitch]) + rng.uniform(-0.1, 0.1, 3) * (pitch - size)
        local = regular_tetrahedron(edge=size) if k % 2 == 0 else box_vertices((0, 0, 0), (0.5 * size, 0.35 * size, 0.25 * size))
        bodies.append(world.add_polyhedron(local @ rotation_matrix(rng.normal(size=4)).T + center, density))
    return world, bodies, sizes


def deposited_pile(n_grains=6, box=(0.09, 0.09), subgrain_range=(4, 6), seed=0, density=2600.0, friction=0.5,
                   wall_friction=0.0):
    """Tetrahedral meshes (meshing.TetMesh) of ``n_grains`` grains of the paper's generator, deposited
    at rest in a box of inner section ``box`` (m): oedometer.prepare_sample with the "tiny" preset's
    settings, gmsh meshing each grain into about ``subgrain_range`` tetrahedra, the rigid whole grains
    dropped and deposited until at rest. gmsh's meshes depend on the process (meshing.mesh_polyhedron):
    store them (TetMesh points, tets) to rebuild the same pile elsewhere."""
    from . import oedometer  # local: oedometer imports this module

    params = oedometer.preset("tiny", n_grains=n_grains, box=tuple(box), subgrain_range=tuple(subgrain_range),
                              seed=seed, density=density, friction=friction, plate_friction=friction,
                              wall_friction=wall_friction)
    return oedometer.prepare_sample(params)["deposited"]


def grain_pile(meshes, box=(0.09, 0.09), density=2600.0, cohesion=1e5, friction=0.5, wall_friction=0.0,
               plate_thickness=0.01, dt=1e-3, **world_args):
    """A pile of breakable grains under a free plate: a fixed open box of inner section ``box`` (m;
    floor material "plate", walls "wall"), a plate of thickness ``plate_thickness`` (a hair narrower
    than the box, so that it never rubs on the walls) laid on the highest grain, and each mesh of
    ``meshes`` (e.g. :func:`deposited_pile`) rebuilt as bonded subgrains (World.add_grain: rigid
    Mohr-Coulomb bonds c_n = c_t = ``cohesion`` Pa, the paper's model), under gravity (0, 0, -9.81).
    Friction ``friction`` grain-grain and grain-plate, ``wall_friction`` grain-wall; other World
    settings (tolerance, criterion, ...) from ``world_args``, the World's defaults otherwise.

    Returns (world, plate index).
    """
    world_args.setdefault("gravity", (0.0, 0.0, -9.81))
    world = World(dt, friction=friction, **world_args)
    world.set_pair_friction("grain", "grain", friction)
    world.set_pair_friction("grain", "plate", friction)
    world.set_pair_friction("grain", "wall", wall_friction)
    top = max(float(m.points[:, 2].max()) for m in meshes)
    lx, ly = box
    open_box(world, (lx, ly, top + 2 * plate_thickness + 0.05), 0.04, material="wall", floor_material="plate")
    t = plate_thickness
    plate = world.add_box((0.0, 0.0, top + 0.5 * t), (0.5 * lx * (1 - 1e-4), 0.5 * ly * (1 - 1e-4), 0.5 * t),
                          density=density, material="plate")
    for mesh in meshes:
        world.add_grain(mesh, density, cohesion, material="grain")
    return world, plate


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


def bonded_tetrahedron_pairs(cohesions, edge=0.05, density=2000.0, dt=1e-3, friction=0.5, **world_args):
    """One bonded pair of tetrahedra per cohesion c_n (Pa), side by side along x (3 edges apart):
    a fixed lower tetrahedron and a free upper one sharing a horizontal equilateral face of edge
    ``edge`` at z = 0 (area A = sqrt(3)/4 edge^2), each apex on the face's normal through its
    centroid, so that a vertical force on the upper body's centre of mass loads the face through
    its centroid: the three bond points' impulses are then determinate (MODEL.md §5) and the face
    breaks in tension at c_n A. Gravity is off unless given.

    Returns (world, lower bodies, upper bodies, bond indices, A).
    """
    world_args.setdefault("gravity", (0.0, 0.0, 0.0))
    world = World(dt, friction=friction, **world_args)
    face = edge * np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, np.sqrt(3) / 2, 0.0]])
    face -= face.mean(axis=0)
    apex = np.array([0.0, 0.0, edge * np.sqrt(2.0 / 3.0)])
    lower, upper, bonds = [], [], []
    for k, cohesion in enumerate(cohesions):
        shift = np.array([3.0 * edge * k, 0.0, 0.0])
        lower.append(world.add_polyhedron(np.vstack([face, -apex]) + shift, density, fixed=True))
        upper.append(world.add_polyhedron(np.vstack([face, apex]) + shift, density))
        bonds.append(world.add_bond(lower[-1], upper[-1], float(cohesion)))
    return world, lower, upper, bonds, np.sqrt(3.0) / 4.0 * edge ** 2


def overlapping_cubes(n=3, overlap=0.25, size=0.1, density=1000.0, dt=1e-3, friction=0.5, **world_args):
    """An n x n x n lattice of cubes at rest, each overlapping its neighbours (and the bottom layer
    the fixed floor) by ``overlap`` of its size along each axis: the initial-overlap stress case.

    Returns (world, [cubes]).
    """
    world = World(dt, friction=friction, **world_args)
    world.add_box((0, 0, -0.5 * n * size), (n * size, n * size, 0.5 * n * size), fixed=True)
    pitch = (1.0 - overlap) * size
    cubes = [world.add_box(((i - (n - 1) / 2) * pitch, (j - (n - 1) / 2) * pitch, (0.5 - overlap) * size + k * pitch),
                           (0.5 * size,) * 3, density=density)
             for i in range(n) for j in range(n) for k in range(n)]
    return world, cubes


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
                   breaking="status", row_order_seed=None, young_modulus=None, rigid_fragments=False,
                   bond_impulses="solver", criterion="siconos", polish=False):
    """Paper §3's single-grain crushing scene (crushing.crush runs it): a breakable grain between a
    fixed lower plate and an upper plate that may move along z only (x, y and rotations locked).

    mesh: the grain's TetMesh in world coordinates, used where it is: the lower plate's top face
    at its lowest z, the upper plate's bottom face at its highest z, both centred on the mesh's x-y
    centre (middle of its bounding box). plate_half_extents: (3,) m, default (1.5 d, 1.5 d, 0.01)
    with d the mesh's diameter (plates 3 d wide, 2 cm thick). cohesion: c_n = c_t (Pa); friction:
    every pair's Coulomb coefficient; young_modulus: elastic-brittle bonds (World.add_grain) when
    given; rigid_fragments: the World's rigid-fragment step (World(..., rigid_fragments=True));
    bond_impulses: which bond impulses the breaking rule reads (World(..., bond_impulses=...)).
    criterion, polish: the World's stopping criterion and stick polish, default "siconos" and False
    (not the World's defaults: the tolerance 1e-6 is crushing's, calibrated on Siconos' error).
    Returns (world, grain body indices, lower plate, upper plate).
    """
    from .grains import diameter
    from .world import World

    lo, hi = mesh.points.min(axis=0), mesh.points.max(axis=0)
    d = diameter(mesh.points)
    half = np.array([1.5 * d, 1.5 * d, 0.01]) if plate_half_extents is None else np.asarray(plate_half_extents, float)
    world = World(dt, gravity=tuple(gravity), friction=friction, tolerance=tolerance, max_iterations=max_iterations,
                  breaking=breaking, rigid_fragments=rigid_fragments, bond_impulses=bond_impulses,
                  criterion=criterion, polish=polish)
    if row_order_seed is not None:
        world.row_order_seed = row_order_seed
    cx, cy = 0.5 * (lo[:2] + hi[:2])
    lower = world.add_box((cx, cy, lo[2] - half[2]), tuple(half), fixed=True, material="plate")
    upper = world.add_box((cx, cy, hi[2] + half[2]), tuple(half), density=plate_density, material="plate")
    world.impose_velocity(upper, linear=(0.0, 0.0, None), angular=(0.0, 0.0, 0.0))
    bond_args = {} if young_modulus is None else {"young_modulus": young_modulus}
    _, grain = world.add_grain(mesh, density, cohesion, **bond_args)
    return world, grain, lower, upper

