"""Single-grain crushing (paper §3, MODEL.md §7): the breakage force of a grain under a growing load.

The upper plate of scenes.grain_crushing is pushed down by a force that grows linearly in time
(the paper's "increasing downward vertical load"); the breakage force is the peak of the plate's
contact reaction before the plate has dropped by ``max_drop`` (the grain has collapsed). A force-
driven plate, not a velocity-driven one: with rigid subgrains an imposed plate velocity jams the
fragments between the plates, and the reaction then grows without bound instead of peaking.

With the default load rate (proportional to the cohesion) the breakage force of the paper's 4 cm
grain of 16 tetrahedra is about 2.2e-3 m^2 x cohesion from 1e4 to 1e7 Pa (tests/test_crushing.py
checks the proportionality over a decade). The paper's Figure 3 grows more slowly (13 N at 1 kPa,
1500 N at 1e4 kPa, 15 grains each); see docs/design.md on the breaking rule, which decides this.
"""
from __future__ import annotations

import math
import warnings

import numpy as np

from ._core import ConvergenceWarning


def default_load_rate(world, grain, cohesion, steps=2000):
    """A load rate (N/s) that reaches cohesion x d^2 (d: the grain's largest extent, d^2 about
    the area a breaking face carries) in ``steps`` time steps: slow enough to be quasi-static,
    and proportional to the cohesion so that crushings at different cohesions compare."""
    points = np.concatenate([world.body_vertices(i) for i in grain])
    d = float(np.max(np.ptp(points, axis=0)))
    return cohesion * d * d / (steps * world.dt)


def breakage_force(world, grain, top_plate, load_rate, max_drop=1e-3, max_steps=400_000):
    """Load ``top_plate`` with F(t) = load_rate x t downwards (the time counted from the call)
    until it has dropped by ``max_drop`` (m) or ``max_steps`` steps have run.

    Returns a dict: force (N, the breakage force: the peak upward reaction on the plate if the
    grain collapsed, else NaN), peak (N, that peak in either case), load (N, the applied load at
    the peak), steps, unconverged (steps that reached the sweep limit, counted instead of
    warned), fragments (of the grain at the end), broken (fraction of the grain's bond points
    broken at the end), collapsed (False if max_steps ran out first).

    A grain may never collapse: rigid subgrains can carry any compression along a path of
    compressed bonds, and a bond breaks only where the bodies move (docs/design.md, with
    measurements).
    """
    if not (load_rate > 0) or not math.isfinite(load_rate):
        raise ValueError(f"load_rate must be finite and > 0 (N/s), got {load_rate!r}")
    if not (max_drop > 0):
        raise ValueError(f"max_drop must be > 0 (m), got {max_drop!r}")
    z0 = world.positions[top_plate][2]
    t0 = world.time
    peak = load_at_peak = 0.0
    steps = unconverged = 0
    collapsed = False
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        while steps < max_steps:
            load = load_rate * (world.time - t0)
            world.apply_force(top_plate, (0.0, 0.0, -load))
            world.step()
            steps += 1
            unconverged += not world.solver_stats["converged"]
            reaction = world.reaction(top_plate)[2]
            if reaction > peak:
                peak, load_at_peak = reaction, load
            if world.positions[top_plate][2] < z0 - max_drop:
                collapsed = True
                break
    intact = world.bonds()["intact"]
    return {"force": float(peak) if collapsed else math.nan, "peak": float(peak), "load": float(load_at_peak), "steps": steps, "unconverged": unconverged,
            "fragments": len(world.fragments(grain)["size"]), "broken": float(1.0 - intact.mean()) if intact.size else 0.0,
            "collapsed": collapsed}
