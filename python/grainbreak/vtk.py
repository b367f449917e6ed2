"""VTK time series of a World, written frame by frame so that a long run loses no data.

Each frame is one ``.vtu`` file of the bodies (triangulated faces, cell data ``body`` and
``fragment``), one of the contact points (vertex cells with ``normal``, ``force`` in N, ``gap``,
``status``) and, when the world has bonds, one of the bond points (``intact``, ``force`` in N,
``normal``); a ``.pvd`` collection per kind is rewritten after every frame, so ParaView can open a
run while it goes on.
"""
from __future__ import annotations

import os
from pathlib import Path

import meshio
import numpy as np

__all__ = ["VtkSeries", "body_mesh"]


def body_mesh(world, bodies=None):
    """Triangulated surfaces of ``bodies`` (default all): (points #P by 3, triangles #T by 3, body #T)."""
    bodies = range(world.num_bodies) if bodies is None else bodies
    points, triangles, owner = [], [], []
    offset = 0
    for i in bodies:
        vertices = world.body_vertices(i)
        for face in world.body_faces(i):
            for k in range(1, len(face) - 1):
                triangles.append((offset + face[0], offset + face[k], offset + face[k + 1]))
                owner.append(i)
        points.append(vertices)
        offset += len(vertices)
    return (np.concatenate(points) if points else np.zeros((0, 3)),
            np.asarray(triangles, dtype=np.int64).reshape(-1, 3), np.asarray(owner, dtype=np.int64))


class VtkSeries:
    """Writes ``<directory>/<name>_bodies_NNNNN.vtu``, ``<name>_contacts_NNNNN.vtu`` and two ``.pvd`` files.

    ``body_data``: optional callable ``world -> dict[name, (N,) array]`` of extra per-body fields.
    """

    def __init__(self, directory, name="run", body_data=None):
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.name = name
        self.body_data = body_data
        self._frames: list[tuple[float, str, str]] = []

    def write(self, world):
        """Appends the world's current state as a frame; returns the frame index."""
        k = len(self._frames)
        bodies_file = f"{self.name}_bodies_{k:05d}.vtu"
        contacts_file = f"{self.name}_contacts_{k:05d}.vtu"
        bonds_file = f"{self.name}_bonds_{k:05d}.vtu" if world.num_bonds else None
        points, triangles, owner = body_mesh(world)
        cell_data = {"body": [owner], "fragment": [world.fragment_labels()[owner]]}
        if self.body_data is not None:
            for key, values in self.body_data(world).items():
                cell_data[key] = [np.asarray(values)[owner]]
        meshio.write(self.directory / bodies_file,
                     meshio.Mesh(points, [("triangle", triangles)], cell_data=cell_data), binary=True)
        c = world.contacts()
        n = len(c["gap"])
        dt = world.dt
        forces = (c["normal"] * c["impulse"][:, :1] + c["tangent1"] * c["impulse"][:, 1:2]
                  + c["tangent2"] * c["impulse"][:, 2:3]) / dt
        meshio.write(self.directory / contacts_file,
                     meshio.Mesh(c["point"].reshape(-1, 3), [("vertex", np.arange(n).reshape(-1, 1))],
                                 point_data={"normal": c["normal"], "force": forces, "gap": c["gap"],
                                             "status": c["status"].astype(np.int32)}), binary=True)
        if bonds_file:
            b = world.bonds()
            n = len(b["area"])
            meshio.write(self.directory / bonds_file,
                         meshio.Mesh(b["point"].reshape(-1, 3), [("vertex", np.arange(n).reshape(-1, 1))],
                                     point_data={"intact": b["intact"].astype(np.int32), "force": b["impulse"] / dt,
                                                 "normal": b["normal"], "bond": b["bond"].astype(np.int32)}),
                         binary=True)
        self._frames.append((world.time, bodies_file, contacts_file, bonds_file))
        self._write_collections()
        return k

    @property
    def times(self):
        """Simulated time of every frame written so far (s)."""
        return [frame[0] for frame in self._frames]

    def resume(self, times, bonds=True):
        """Continues a series whose first ``len(times)`` frames (at these times) are on disk, e.g.
        after a checkpoint: later frames are numbered on from there and the ``.pvd`` files list
        only these and the new ones."""
        self._frames = [(float(t), f"{self.name}_bodies_{k:05d}.vtu", f"{self.name}_contacts_{k:05d}.vtu",
                         f"{self.name}_bonds_{k:05d}.vtu" if bonds else None) for k, t in enumerate(times)]
        if self._frames:
            self._write_collections()

    def _write_collections(self):
        for kind, column in (("bodies", 1), ("contacts", 2), ("bonds", 3)):
            if self._frames[-1][column] is None:
                continue
            lines = ['<?xml version="1.0"?>',
                     '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">',
                     "  <Collection>"]
            lines += [f'    <DataSet timestep="{frame[0]:.9g}" part="0" file="{frame[column]}"/>'
                      for frame in self._frames if frame[column] is not None]
            lines += ["  </Collection>", "</VTKFile>", ""]
            path = self.directory / f"{self.name}_{kind}.pvd"
            tmp = path.with_suffix(".pvd.tmp")
            tmp.write_text("\n".join(lines))
            os.replace(tmp, path)
