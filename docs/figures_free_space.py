"""The side-view figure of docs/free-space.md (docs/free_space_band.png); needs matplotlib (not a dependency)."""
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Rectangle

fig, axes = plt.subplots(2, 1, figsize=(10, 6.4), sharex=True, gridspec_kw={"height_ratios": [3, 1]})
ax = axes[0]
lo, hi, cam, end, res = 0.1, 1.2, (0.0, 2.0), (8.0, 0.0), 0.25
ax.axhspan(lo, hi, color="#cfe8cf", label="robot's height band [min_obstacle_height, max_obstacle_height]")
ax.add_patch(Rectangle((2.0, 0.0), 1.0, 0.9, color="#8c6d4f", label="box (top 0.9 m)"))
ax.add_patch(Rectangle((4.0, 0.72), 1.0, 0.05, color="#5b4a8a", label="table top (0.75 m, in the band)"))
ax.plot([cam[0], end[0]], [cam[1], end[1]], color="k", lw=1.5)
ax.plot(*cam, "s", color="tab:blue", ms=10, label="sensor")
ax.plot(*end, "o", color="tab:green", ms=8, label="observed floor point")
xs = np.arange(0, 8.0 + 1e-9, res)
for x in xs:
    ax.axvline(x, color="0.85", lw=0.5, zorder=0)
ax.axhline(0, color="k", lw=1)
ax.set_ylabel("height above the floor (m)")
ax.set_ylim(-0.1, 2.3)
ax.legend(loc="upper right", fontsize=8)
ax.annotate("over the table the ray is inside the band: a visit\n(the table top's own points must outvote it)",
            (4.5, 0.95), (3.15, 0.2), fontsize=8, arrowprops={"arrowstyle": "->"})
ax.set_title("Band free space, side view: a ray clears a cell only where its 3D segment crosses the band there")
ax.annotate("over the box the ray is above the band:\nno visit (footprint: a visit)", (2.6, 1.35), (0.3, 0.45),
            fontsize=8, arrowprops={"arrowstyle": "->"})
ax.annotate("near the floor point the ray is\nbelow the band: no visit\n(the end cell is classified as before)",
            (7.8, 0.04), (6.0, 0.55), fontsize=8, arrowprops={"arrowstyle": "->"})
ax2 = axes[1]
for x in xs[:-1]:
    t0, t1 = (x - cam[0]) / (end[0] - cam[0]), (x + res - cam[0]) / (end[0] - cam[0])
    z0, z1 = cam[1] + t0 * (end[1] - cam[1]), cam[1] + t1 * (end[1] - cam[1])
    band = max(z0, z1) >= lo and min(z0, z1) <= hi
    last = x + res >= end[0] - 1e-9
    ax2.add_patch(Rectangle((x, 0.55), res, 0.4, color="0.6", ec="w"))
    ax2.add_patch(Rectangle((x, 0.05), res, 0.4, color=("tab:green" if band or last else "0.9"), ec="w"))
ax2.text(-0.05, 0.75, "footprint", ha="right", va="center", fontsize=9)
ax2.text(-0.05, 0.25, "band", ha="right", va="center", fontsize=9)
ax2.set_yticks([])
ax2.set_ylim(0, 1)
ax2.set_xlim(-0.9, 8.3)
ax2.set_xlabel("distance along the ray (m); the Bresenham cells of the ray, visited (coloured) or not (pale)")
fig.tight_layout()
fig.savefig("/work/main/docs/free_space_band.png", dpi=110)

# -- the column rule (free_space: column), docs/free_space_column.png
fig, axes = plt.subplots(2, 1, figsize=(10, 6.4), sharex=True, gridspec_kw={"height_ratios": [3, 1]})
ax = axes[0]
lo, hi, n_slabs, cam, end, res = 0.1, 1.2, 10, (0.0, 1.49), (8.0, 0.0), 0.25
slab = (hi - lo) / n_slabs
ax.axhspan(lo, hi, color="#cfe8cf", label=f"band {lo} … {hi} m, {n_slabs} slabs (band_slabs)")
for s in range(1, n_slabs):
    ax.axhline(lo + s * slab, color="#9cc79c", lw=0.6, zorder=1)
ax.add_patch(Rectangle((2.0, 0.0), 1.0, 0.9, color="#8c6d4f", label="kitchen island (top 0.9 m)", zorder=2))
top_slab = int((0.88 - lo) // slab)
ax.add_patch(Rectangle((2.0, lo + top_slab * slab), 1.0, slab, fill=False, ec="tab:red", lw=1.5, zorder=3,
                       label="the top's slab: hit by its own points (occupied)"))
ax.plot([2.3, 2.75], [0.88, 0.88], "x", color="tab:red", ms=8, mew=2, zorder=4, label="points on the island top")
ax.plot([cam[0], end[0]], [cam[1], end[1]], color="k", lw=1.5)
ax.plot([cam[0], 2.5], [1.0 + 0.49, 0.88], color="tab:red", lw=0.8, ls="--")
ax.plot(*cam, "s", color="tab:blue", ms=10, label="camera (1.49 m, as 7-Scenes)")
ax.plot(*end, "o", color="tab:green", ms=8, label="observed floor point")
for x in np.arange(0, 8.0 + 1e-9, res):
    ax.axvline(x, color="0.85", lw=0.5, zorder=0)
ax.axhline(0, color="k", lw=1)
ax.set_ylabel("height above the floor (m)")
ax.set_ylim(-0.1, 1.9)
ax.legend(loc="upper right", fontsize=8)
ax.annotate("over the island the ray is at 1.12 … 0.93 m: inside the band,\nabove the top: it clears "
            "only the slabs it crosses there", (2.5, 1.03), (3.2, 0.35), fontsize=8,
            arrowprops={"arrowstyle": "->"})
ax.set_title("Column free space, side view: a cell is as free as its most occupied slab (OctoMap's projection)")
ax2 = axes[1]
for x in np.arange(0, 8.0, res):
    over = 2.0 <= x < 3.0
    ax2.add_patch(Rectangle((x, 0.55), res, 0.4, color="0.95", ec="0.6" if over else "w"))
    ax2.add_patch(Rectangle((x, 0.05), res, 0.4, color="0.1" if over else "0.95", ec="w"))
ax2.text(2.5, 0.75, "band: free (passes outvote the hits)", ha="center", va="center", fontsize=8)
ax2.text(2.5, 0.25, "column: occupied", ha="center", va="center", fontsize=8, color="w")
ax2.text(-0.05, 0.75, "band", ha="right", va="center", fontsize=9)
ax2.text(-0.05, 0.25, "column", ha="right", va="center", fontsize=9)
ax2.set_yticks([])
ax2.set_ylim(0, 1)
ax2.set_xlim(-0.9, 8.3)
ax2.set_xlabel("distance along the ray (m); the island's cells after its top was seen once and passed over "
               "three times")
fig.tight_layout()
fig.savefig("/work/main/docs/free_space_column.png", dpi=110)
