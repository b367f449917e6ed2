"""World.threads (thread_pool.hpp, docs/design.md Threads): detection and assembly on several
threads give the same bits as on one, for every count, and bad counts are refused."""
import multiprocessing
import os
import warnings

import numpy as np
import pytest

import grainbreak
from grainbreak import grains, meshing, scenes
from grainbreak.oedometer import state_hash

STATS = ("contacts", "bond_points", "broken_points", "pairs_tested", "pairs_reused", "warm_started", "iterations")


def bonded_pile(threads):
    """18 paper grains (2 cm, ~6 subgrains, 300 Pa) dropped in a box under a plate: 257 bodies,
    1 014 bond points, most of which break within 60 steps (fragment pairs, duplicate points)."""
    meshes = [meshing.mesh_polyhedron(v, 6) for v in grains.oedometer_grains(18, 0.02, seed=0)]
    meshes = [meshing.TetMesh(m.points + np.array([(i % 3 - 1) * 0.021, (i // 3 % 3 - 1) * 0.021,
                                                    0.012 + 0.02 * (i // 9)]), m.tets) for i, m in enumerate(meshes)]
    world, _ = scenes.grain_pile(meshes, box=(0.07, 0.07), cohesion=3e2, dt=1e-3, max_iterations=200,
                                 threads=threads)
    return world


def run(world, steps, threads=None):
    """Steps the world (threads: a list of counts to cycle through, one step each) and returns its
    state hash, the last step's counts and the fraction of bond points left intact."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", grainbreak.ConvergenceWarning)
        for k in range(steps):
            if threads:
                world.threads = threads[k % len(threads)]
            world.step()
    intact = world.bonds()["intact"]
    return state_hash(world), {key: world.solver_stats[key] for key in STATS}, intact.mean() if len(intact) else 1.0


def test_bonded_pile_same_bits_for_every_thread_count():
    first = run(bonded_pile(1), 40)
    assert first[1]["contacts"] > 1000 and 0 < first[2] < 0.5, first  # landed, and most bonds broke
    for threads in (2, 3):
        assert run(bonded_pile(threads), 40) == first, threads
    assert run(bonded_pile(1), 40, threads=[1, 3, 2]) == first  # counts changed from step to step


def _changing_counts(queue):
    reference = run(bonded_pile(1), 60)
    queue.put(all(run(bonded_pile(1), 60, threads=[1, 3, 2]) == reference for _ in range(8)))


def test_counts_changed_every_step_neither_hang_nor_differ():
    """A worker started after earlier loops (threads raised between steps) waits for the next loop:
    before that fix, 4 such runs crashed or hung in 1 of 3 tries (a stale worker's extra count let loops overlap)."""
    ctx = multiprocessing.get_context("fork")
    queue = ctx.Queue()
    child = ctx.Process(target=_changing_counts, args=(queue,))
    child.start()
    child.join(120)
    if child.is_alive():
        child.kill()
        pytest.fail("stepping with the thread count changed every step hung (120 s)")
    assert child.exitcode == 0 and queue.get(timeout=5)


def test_pile_same_bits_for_every_thread_count():
    def pile(threads):
        world, _ = scenes.drop(n_tetrahedra=60, n_boxes=30, seed=5, dt=1e-3, threads=threads)
        return run(world, 300)

    first = pile(1)
    assert first[1]["contacts"] > 50  # landed
    assert pile(2) == first and pile(3) == first


def test_still_structure_same_bits_for_every_thread_count(data_dir):
    """The aqueduct at rest (velocity criterion and stick polish): still pairs reuse their rows."""
    def aqueduct(threads):
        world, _ = scenes.load_npz(data_dir / "scenes" / "aqueduc_pr.npz", criterion="velocity", polish=True,
                                   threads=threads)
        return run(world, 15)

    first = aqueduct(1)
    assert first[1]["pairs_reused"] > 1000
    assert aqueduct(2) == first and aqueduct(3) == first


def test_threads_setting():
    world = grainbreak.World(1e-3)
    assert world.threads == 1  # the default
    world.threads = 3
    assert world.threads == 3
    world.threads = 0  # the hardware's
    assert 1 <= world.threads <= 256
    assert grainbreak.World(1e-3, threads=2).threads == 2
    for bad in (-1, 257):
        with pytest.raises(ValueError, match="threads"):
            world.threads = bad
        with pytest.raises(ValueError, match="threads"):
            grainbreak.World(1e-3, threads=bad)


def _step_in_child(world, queue):
    queue.put(run(world, 30))


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs fork()")
def test_world_with_threads_steps_in_a_forked_child():
    """A child forked from a process whose World has workers steps that World on its own thread
    (the workers are not in the child) instead of waiting for them forever, and gets the same bits."""
    world, _ = scenes.drop(n_tetrahedra=60, n_boxes=30, seed=5, dt=1e-3, threads=2)
    run(world, 200)
    context = multiprocessing.get_context("fork")
    queue = context.Queue()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # fork of a multi-threaded process (Python >= 3.12)
        child = context.Process(target=_step_in_child, args=(world, queue))
        child.start()
    result = queue.get(timeout=60)
    child.join(timeout=60)
    assert child.exitcode == 0
    assert result == run(world, 30)


def test_coloured_sweep_same_bits_for_every_thread_count():
    """World.coloured_sweep: colours solved in order, a colour's rows at once on the threads."""
    def coloured(threads):
        world = bonded_pile(threads)
        world.coloured_sweep = True
        return run(world, 40) + (world.solver_stats["colours"],)

    first = coloured(1)
    assert first[3] > 1 and first[1]["contacts"] > 1000
    assert coloured(2) == first and coloured(3) == first


def test_coloured_sweep_keeps_a_stack_at_rest():
    """A stack of 8 boxes under gravity stays where it stands with the coloured sweep, as with the
    assembly order (measured: 2.5e-9 and 2.8e-9 m after 300 steps; the cold first step of both ends
    at the sweep limit)."""
    for coloured in (False, True):
        world, boxes = scenes.box_stack(8, criterion="velocity", tolerance=1e-6, max_iterations=10_000, threads=2)
        world.coloured_sweep = coloured
        x0 = world.positions[boxes].copy()
        hash_, stats, _ = run(world, 300)
        assert stats["iterations"] < 10_000
        assert np.abs(world.positions[boxes] - x0).max() < 1e-7 * 0.1, coloured


def test_coloured_sweep_refuses_what_it_does_not_cover():
    def step(**kwargs):
        world, _ = scenes.drop(n_tetrahedra=4, n_boxes=2, seed=1, **kwargs)
        world.coloured_sweep = True
        return world

    world = step()
    world.row_order_seed = 3
    with pytest.raises(ValueError, match="row_order_seed"):
        world.step()
    world = step()
    world.set_solver(method="hybrid")
    with pytest.raises(ValueError, match="hybrid"):
        world.step()
    with pytest.raises(ValueError, match="rigid_fragments"):
        step(rigid_fragments=True).step()
