"""Figures of the oedometer (paper Figs. 4-9) from results files, with matplotlib (Agg).

:func:`plot` reads one results file per cohesion and writes one PNG per figure; curves are the
running medians of the raw series (the paper's "median values", window from the parameters),
recomputed here so that a killed run plots too.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from . import granulometry, results
from .oedometer import EXPERIMENT, read_curves

__all__ = ["plot", "breakage_at_stress"]


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _median(curves, key, window):
    return granulometry.running_median(np.nan_to_num(curves[key]), min(window, _odd(len(curves[key]))))


def _odd(n):
    return max(1, n if n % 2 else n - 1)


def breakage_at_stress(curves, stress, window):
    """B_r (median) when the median sigma_v (top) first reaches ``stress`` (Pa); NaN if never."""
    sigma = _median(curves, "stress_v_top", window)
    br = _median(curves, "breakage_ratio", window)
    hit = np.flatnonzero(sigma >= stress)
    return float(br[hit[0]]) if len(hit) else math.nan


def _label(params):
    return f"c = {params['cohesion'] / 1e3:g} kPa"


def plot(paths, out_dir=None, stresses=None):
    """Writes fig4_sample.png ... fig9_breakage_ratio.png for the results files ``paths`` (one per
    cohesion). out_dir: default the first file's folder. stresses: the two sigma_v (Pa) of Fig. 9
    (default: 1/3 and 2/3 of the way, in log, through the range every run reached).
    Returns the list of PNG paths."""
    plt = _pyplot()
    paths = [Path(p) for p in paths]
    if not paths:
        raise ValueError("plot: give at least one results file")
    runs = []
    for p in paths:
        params, curves = read_curves(p)
        runs.append((p, params, curves))
    runs.sort(key=lambda r: r[1]["cohesion"])
    out_dir = Path(out_dir) if out_dir is not None else paths[0].parent
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []

    def save(fig, name):
        fig.tight_layout()
        target = out_dir / name
        fig.savefig(target, dpi=120)
        plt.close(fig)
        written.append(target)

    # Figs. 5-7: the three cohesions on one plot.
    specs = [("fig5_void_ratio.png", "stress_v_top", "void_ratio", "vertical stress $\\sigma_v$ (kPa)", "void ratio e",
              True),
             ("fig6_stress_strain.png", "strain_v", "stress_v_top", "vertical strain $\\varepsilon_v$",
              "vertical stress $\\sigma_v$ (kPa)", False),
             ("fig7_bonds.png", "strain_v", "bonds_remaining", "vertical strain $\\varepsilon_v$",
              "remaining cohesive bonds (%)", False)]
    for name, xk, yk, xl, yl, logx in specs:
        fig, ax = plt.subplots(figsize=(5.5, 4))
        for _, params, curves in runs:
            w = params["median_window"]
            x, y = _median(curves, xk, w), _median(curves, yk, w)
            if xk.startswith("stress"):
                x = x / 1e3
            if yk.startswith("stress"):
                y = y / 1e3
            if yk == "bonds_remaining":
                y = 100 * y
            keep = x > 0 if logx else slice(None)
            ax.plot(x[keep], y[keep], label=_label(params))
        if logx:
            ax.set_xscale("log")
        ax.set_xlabel(xl)
        ax.set_ylabel(yl)
        ax.legend()
        ax.grid(alpha=0.3)
        save(fig, name)

    # Fig. 8: GSD at several strains, of the strongest cohesion (the paper shows 1e4 kPa), and one
    # figure per cohesion beside it.
    for path, params, curves in runs:
        save(_gsd_figure(plt, path, params), f"fig8_gsd_c{params['cohesion']:.0e}.png")
    path, params, curves = runs[-1]
    save(_gsd_figure(plt, path, params), "fig8_gsd.png")

    # Fig. 9: B_r against cohesion at two stresses.
    if stresses is None:
        reached = [np.nanmax(_median(c, "stress_v_top", p["median_window"])) for _, p, c in runs]
        lo = max(1e2, min(np.nanmin(np.where(_median(c, "stress_v_top", p["median_window"]) > 0,
                                             _median(c, "stress_v_top", p["median_window"]), np.inf))
                          for _, p, c in runs))
        hi = min(reached)
        if not hi > lo:
            hi = lo * 10
        stresses = [lo * (hi / lo) ** (1 / 3), lo * (hi / lo) ** (2 / 3)]
    fig, ax = plt.subplots(figsize=(5.5, 4))
    cohesions = [p["cohesion"] / 1e3 for _, p, _ in runs]
    for stress in stresses:
        ax.plot(cohesions, [breakage_at_stress(c, stress, p["median_window"]) for _, p, c in runs], "o-",
                label=f"$\\sigma_v$ = {stress / 1e3:.3g} kPa")
    ax.set_xscale("log")
    ax.set_xlabel("intra-granular cohesion (kPa)")
    ax.set_ylabel("breakage ratio $B_r$")
    ax.legend()
    ax.grid(alpha=0.3)
    save(fig, "fig9_breakage_ratio.png")

    # Fig. 4: the sample at the end of the strongest run, subgrains coloured by fragment.
    with results.open_results(path, EXPERIMENT) as h5:
        if "final" in h5:
            tets, labels = h5["final"]["tet_vertices"][()], h5["final"]["fragment"][()]
            title = "end of compression"
        else:
            from .oedometer import _load_meshes

            meshes = _load_meshes(h5, "sample/deposited")
            tets = np.concatenate([m.points[m.tets] for m in meshes])
            labels = np.repeat(np.arange(len(meshes)), [m.n_tets for m in meshes])
            title = "after deposition"
    save(_sample_figure(plt, tets, labels, f"{_label(params)}, {title}"), "fig4_sample.png")
    return written


def _sample_figure(plt, tets, labels, title):
    """3-D view of the subgrains' faces (tets #S by 4 by 3), coloured by fragment label."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    faces = tets[:, [[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]]].reshape(-1, 3, 3)
    rng = np.random.default_rng(0)
    palette = plt.get_cmap("tab20")(rng.permutation(20) % 20)
    colours = palette[np.repeat(labels, 4) % 20]
    fig = plt.figure(figsize=(6, 6))
    ax = fig.add_subplot(projection="3d")
    ax.add_collection3d(Poly3DCollection(faces, facecolors=colours, edgecolors=(0, 0, 0, 0.15), linewidths=0.2))
    lo, hi = tets.reshape(-1, 3).min(axis=0), tets.reshape(-1, 3).max(axis=0)
    span = float((hi - lo).max())
    mid = 0.5 * (lo + hi)
    for axis, m in zip("xyz", mid):
        getattr(ax, f"set_{axis}lim")(m - span / 2, m + span / 2)
        getattr(ax, f"set_{axis}label")(f"{axis} (m)")
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=20, azim=35)
    ax.set_title(title)
    return fig


def _gsd_figure(plt, path, params):
    """Fig. 8 of one run: the GSD snapshots at up to 6 strains and the final-state curve."""
    with results.open_results(path, EXPERIMENT) as h5:
        snaps = [(h5["gsd"][k].attrs["strain_v"], h5["gsd"][k]["size"][()], h5["gsd"][k]["mass"][()])
                 for k in sorted(h5.get("gsd", {}).keys())]
        final = (h5["gsd_final_state"]["size"][()], h5["gsd_final_state"]["mass"][()]) \
            if "gsd_final_state" in h5 else None
    fig, ax = plt.subplots(figsize=(5.5, 4))
    picks = np.unique(np.linspace(0, len(snaps) - 1, min(6, len(snaps))).round().astype(int)) if snaps else []
    for k in picks:
        strain, size, mass = snaps[k]
        d, f = granulometry.grain_size_distribution(size, mass)
        ax.step(1e3 * d, 100 * f, where="post", label=f"$\\varepsilon_v$ = {strain:.3f}")
    if final is not None:
        d, f = granulometry.grain_size_distribution(*final)
        ax.step(1e3 * d, 100 * f, where="post", color="k", ls="--", label="final state (all subgrains)")
    ax.set_xscale("log")
    ax.set_xlabel("grain size d (mm)")
    ax.set_ylabel("passing (% of mass)")
    ax.set_title(_label(params))
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return fig

