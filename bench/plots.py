"""Plots for the benchmarks, drawn with matplotlib (a development
dependency: ``requirements.txt``; nothing the extension ships uses it).

Two kinds of figure: error-versus-cost curves on log-log axes, one panel per
setting side by side with a shared legend (``loglog_figure``), and grids of
image panels, shadow values in grey and signed errors in a blue-white-red
map (``panel_grid`` of ``gray_panel`` / ``diverging_panel``). Image panels
are (h, w, 3) float RGB in [0, 1], TOP-DOWN rows (row 0 at the top), the way
one thinks about a figure; the lightmaps they are made from are Blender's
bottom-up rows, which ``gray_panel`` and ``diverging_panel`` flip.
``save_png`` writes a figure (or an RGB array) as a PNG.
"""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")  # files only, no display

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

GREY = (0.45, 0.45, 0.45)
PALETTE = [(0.12, 0.47, 0.71), (1.0, 0.5, 0.05), (0.17, 0.63, 0.17), (0.84, 0.15, 0.16), (0.58, 0.4, 0.74),
           (0.55, 0.34, 0.29), (0.89, 0.47, 0.76), (0.5, 0.5, 0.5), (0.74, 0.74, 0.13), (0.09, 0.75, 0.81)]
MARKERS = ("o", "s", "^", "v", "d", "+", "x")
DPI = 100


def loglog_figure(panels, xlabel, ylabel, title, legend_entries, panel_w=560, panel_h=420):
    """panels: [(panel title, [(xs, ys, colour, marker, connect)])] side by
    side on log-log axes; legend_entries: [(label, colour, marker)] drawn
    once under the panels. Points with a zero or missing coordinate are
    left out. Returns the figure."""
    n = max(1, len(panels))
    legend_h = 22 * len(legend_entries) + 30
    fig, axes = plt.subplots(1, n, figsize=(n * (panel_w + 140) / DPI, (panel_h + 150 + legend_h) / DPI),
                             dpi=DPI, squeeze=False)
    for ax, (ptitle, series) in zip(axes[0], panels):
        for xs, ys, colour, kind, connect in series:
            pts = [(x, y) for x, y in zip(xs, ys) if x and y and x > 0 and y > 0]
            if not pts:
                continue
            px, py = zip(*pts)
            ax.plot(px, py, color=colour, marker=kind, linestyle="-" if connect else "none", linewidth=2)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.grid(True, which="major", color="0.75")
        ax.grid(True, which="minor", color="0.9")
        ax.set_title(ptitle)
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
    fig.suptitle(title)
    handles = [plt.Line2D([], [], color=colour, marker=kind, linewidth=2) for _, colour, kind in legend_entries]
    fig.legend(handles, [label for label, _, _ in legend_entries], loc="lower left", frameon=True)
    fig.subplots_adjust(bottom=(legend_h + 60) / fig.get_figheight() / DPI, top=1 - 60 / fig.get_figheight() / DPI,
                        wspace=0.3)
    return fig


def gray_panel(values, scale=4):
    """(h, w) values in [0, 1], bottom-up rows -> top-down RGB, nearest-upscaled."""
    v = np.clip(np.asarray(values, float)[::-1], 0.0, 1.0)
    v = np.kron(v, np.ones((scale, scale)))
    return np.repeat(v[..., None], 3, axis=2)


def diverging_panel(err, limit, scale=4):
    """Signed error, bottom-up rows: blue (negative) - white - red (positive),
    saturating at +/- limit; NaN (not scored) drawn mid grey."""
    e = np.asarray(err, float)[::-1]
    nan = ~np.isfinite(e)
    t = np.clip(np.where(nan, 0.0, e) / limit, -1.0, 1.0)
    rgb = np.ones(e.shape + (3,))
    pos, neg = t > 0, t < 0
    rgb[pos] = np.stack([np.ones(pos.sum()), 1 - t[pos], 1 - t[pos]], axis=1)
    rgb[neg] = np.stack([1 + t[neg], 1 + t[neg], np.ones(neg.sum())], axis=1)
    rgb[nan] = GREY
    return np.kron(rgb, np.ones((scale, scale, 1)))


def panel_grid(rows, titles, row_labels, title, pad=12):
    """rows: lists of top-down RGB panels of one size (None: an empty cell);
    one title per column, one label per row. Returns the figure."""
    ph, pw = next(p for row in rows for p in row if p is not None).shape[:2]
    nr, nc = len(rows), len(titles)
    fig, axes = plt.subplots(nr, nc, figsize=(nc * (pw + pad) / DPI + 1.5, nr * (ph + pad + 26) / DPI + 0.8),
                             dpi=DPI, squeeze=False)
    for r, row in enumerate(rows):
        for c in range(nc):
            ax = axes[r][c]
            ax.set_xticks([])
            ax.set_yticks([])
            p = row[c] if c < len(row) else None
            if p is None:
                for spine in ax.spines.values():
                    spine.set_visible(False)
            else:
                ax.imshow(np.clip(p, 0.0, 1.0), interpolation="nearest")
                for spine in ax.spines.values():
                    spine.set_color(GREY)
            if r == 0:
                ax.set_title(titles[c])
            if c == 0 and row_labels:
                ax.set_ylabel(row_labels[r])
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def save_png(path, figure):
    """Write a figure (or a top-down RGB array) as a PNG (overwrites)."""
    if isinstance(figure, np.ndarray):
        plt.imsave(path, np.clip(figure, 0.0, 1.0))
    else:
        figure.savefig(path, dpi=DPI)
        plt.close(figure)
    return path
