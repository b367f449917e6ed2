"""VTK output: written frame by frame, readable, with the fields ParaView users need."""
import xml.etree.ElementTree as ET

import meshio
import numpy as np

from grainbreak import scenes
from grainbreak.cli import run_demo
from grainbreak.vtk import VtkSeries


def test_series_of_bonded_blocks_has_fragments_and_bond_fields(tmp_path):
    world, lower, upper, interface = scenes.bonded_blocks(0.1, cohesion_n=1e4, lower_fixed=False)
    series = VtkSeries(tmp_path, "blocks")
    series.write(world)
    for k in interface:
        world.break_bond(k)
    world.step()
    series.write(world)
    # Each frame is on disk as soon as it is written, and the collections list every frame.
    for kind in ("bodies", "contacts", "bonds"):
        files = [d.get("file") for d in ET.parse(tmp_path / f"blocks_{kind}.pvd").getroot().iter("DataSet")]
        assert files == [f"blocks_{kind}_00000.vtu", f"blocks_{kind}_00001.vtu"]
    bodies = meshio.read(tmp_path / "blocks_bodies_00001.vtu")
    fragment = bodies.cell_data["fragment"][0]
    body = bodies.cell_data["body"][0]
    assert set(fragment[np.isin(body, lower)]) != set(fragment[np.isin(body, upper)])
    bonds = meshio.read(tmp_path / "blocks_bonds_00001.vtu")
    b = world.bonds()
    np.testing.assert_array_equal(bonds.point_data["intact"], b["intact"].astype(np.int32))
    np.testing.assert_allclose(bonds.point_data["force"], b["impulse"] / world.dt)
    np.testing.assert_allclose(bonds.points, b["point"])


def test_demo_runs_and_writes_a_series(tmp_path, capsys):
    world = run_demo(out_dir=tmp_path, duration=0.01, frames=2, n_tetrahedra=3, n_boxes=2)
    out = capsys.readouterr().out
    assert "ms per step" in out and "VTK series" in out
    assert (tmp_path / "drop_bodies.pvd").exists()
    frames = list(ET.parse(tmp_path / "drop_bodies.pvd").getroot().iter("DataSet"))
    assert len(frames) == 3
    mesh = meshio.read(tmp_path / frames[-1].get("file"))
    assert set(mesh.cell_data["body"][0]) == set(range(world.num_bodies))
