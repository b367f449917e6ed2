"""Renders docs/figures/impact.png: a grain before and after hitting a plate, coloured by fragment.

    .venv/bin/pip install matplotlib && .venv/bin/python docs/figures/render_impact.py

(matplotlib is needed only for this figure; grainbreak itself writes VTK for ParaView.)
"""
import pathlib
import warnings

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

import grainbreak  # noqa: E402
from grainbreak import scenes  # noqa: E402


def draw(ax, world, bodies, title):
    labels = world.fragment_labels()
    colours = plt.get_cmap("tab20")
    for i in bodies:
        v = world.body_vertices(i)
        faces = [v[f] for f in world.body_faces(i)]
        ax.add_collection3d(Poly3DCollection(faces, facecolor=colours(labels[i] % 20), edgecolor="k",
                                             linewidths=0.3, alpha=0.95))
    ax.set_xlim(-0.04, 0.04), ax.set_ylim(-0.04, 0.04), ax.set_zlim(0, 0.05)
    ax.set_box_aspect((1, 1, 0.625))
    ax.set_axis_off()
    ax.set_title(title, fontsize=10)


world, bodies = scenes.grain_impact(1e5, speed=2.0)
fig = plt.figure(figsize=(8, 4))
draw(fig.add_subplot(1, 2, 1, projection="3d"), world, bodies, "t = 0: one grain, 16 tetrahedra, 2 m/s")
with warnings.catch_warnings():
    warnings.simplefilter("ignore", grainbreak.ConvergenceWarning)
    world.step(2000)
n = len(world.fragments(bodies)["size"])
draw(fig.add_subplot(1, 2, 2, projection="3d"), world, bodies, f"t = 40 ms: {n} fragments (c = 100 kPa)")
fig.tight_layout()
out = pathlib.Path(__file__).with_name("impact.png")
fig.savefig(out, dpi=110)
print(out)
