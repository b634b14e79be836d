"""Plots for the benchmark, drawn with numpy only (no matplotlib).

A tiny raster canvas: a built-in 5x7 bitmap font (upper case, digits and a
few symbols; lower case is drawn as upper case), lines, markers, log-log axes
with decade ticks, a legend, and image panels. PNGs are written through
``pipeline/outputs.write_image_file`` (OpenImageIO, shipped with bpy), so the
benchmark needs nothing beyond the project's environment. Canvas arrays are
(h, w, 3) float in [0, 1], TOP-DOWN rows (row 0 at the top), the way one
thinks about a figure; ``save_png`` flips them for the writer, which expects
Blender's bottom-up rows.
"""
from __future__ import annotations

import math

import numpy as np

# 5x7 glyphs, one string of 7 rows of 5 pixels each ("#" = ink).
_GLYPHS = {
    " ": ".....|.....|.....|.....|.....|.....|.....",
    "A": ".###.|#...#|#...#|#####|#...#|#...#|#...#",
    "B": "####.|#...#|#...#|####.|#...#|#...#|####.",
    "C": ".###.|#...#|#....|#....|#....|#...#|.###.",
    "D": "####.|#...#|#...#|#...#|#...#|#...#|####.",
    "E": "#####|#....|#....|####.|#....|#....|#####",
    "F": "#####|#....|#....|####.|#....|#....|#....",
    "G": ".###.|#...#|#....|#.###|#...#|#...#|.####",
    "H": "#...#|#...#|#...#|#####|#...#|#...#|#...#",
    "I": ".###.|..#..|..#..|..#..|..#..|..#..|.###.",
    "J": "..###|...#.|...#.|...#.|...#.|#..#.|.##..",
    "K": "#...#|#..#.|#.#..|##...|#.#..|#..#.|#...#",
    "L": "#....|#....|#....|#....|#....|#....|#####",
    "M": "#...#|##.##|#.#.#|#.#.#|#...#|#...#|#...#",
    "N": "#...#|#...#|##..#|#.#.#|#..##|#...#|#...#",
    "O": ".###.|#...#|#...#|#...#|#...#|#...#|.###.",
    "P": "####.|#...#|#...#|####.|#....|#....|#....",
    "Q": ".###.|#...#|#...#|#...#|#.#.#|#..#.|.##.#",
    "R": "####.|#...#|#...#|####.|#.#..|#..#.|#...#",
    "S": ".####|#....|#....|.###.|....#|....#|####.",
    "T": "#####|..#..|..#..|..#..|..#..|..#..|..#..",
    "U": "#...#|#...#|#...#|#...#|#...#|#...#|.###.",
    "V": "#...#|#...#|#...#|#...#|#...#|.#.#.|..#..",
    "W": "#...#|#...#|#...#|#.#.#|#.#.#|#.#.#|.#.#.",
    "X": "#...#|#...#|.#.#.|..#..|.#.#.|#...#|#...#",
    "Y": "#...#|#...#|.#.#.|..#..|..#..|..#..|..#..",
    "Z": "#####|....#|...#.|..#..|.#...|#....|#####",
    "0": ".###.|#...#|#..##|#.#.#|##..#|#...#|.###.",
    "1": "..#..|.##..|..#..|..#..|..#..|..#..|.###.",
    "2": ".###.|#...#|....#|...#.|..#..|.#...|#####",
    "3": "#####|...#.|..#..|...#.|....#|#...#|.###.",
    "4": "...#.|..##.|.#.#.|#..#.|#####|...#.|...#.",
    "5": "#####|#....|####.|....#|....#|#...#|.###.",
    "6": "..##.|.#...|#....|####.|#...#|#...#|.###.",
    "7": "#####|....#|...#.|..#..|.#...|.#...|.#...",
    "8": ".###.|#...#|#...#|.###.|#...#|#...#|.###.",
    "9": ".###.|#...#|#...#|.####|....#|...#.|.##..",
    ".": ".....|.....|.....|.....|.....|.##..|.##..",
    ",": ".....|.....|.....|.....|.##..|..#..|.#...",
    "-": ".....|.....|.....|#####|.....|.....|.....",
    "+": ".....|..#..|..#..|#####|..#..|..#..|.....",
    "=": ".....|.....|#####|.....|#####|.....|.....",
    "(": "...#.|..#..|.#...|.#...|.#...|..#..|...#.",
    ")": ".#...|..#..|...#.|...#.|...#.|..#..|.#...",
    "[": ".###.|.#...|.#...|.#...|.#...|.#...|.###.",
    "]": ".###.|...#.|...#.|...#.|...#.|...#.|.###.",
    "/": ".....|....#|...#.|..#..|.#...|#....|.....",
    ":": ".....|.##..|.##..|.....|.##..|.##..|.....",
    "^": "..#..|.#.#.|#...#|.....|.....|.....|.....",
    "%": "##...|##..#|...#.|..#..|.#...|#..##|...##",
    "*": ".....|..#..|#.#.#|.###.|#.#.#|..#..|.....",
    "_": ".....|.....|.....|.....|.....|.....|#####",
    "<": "...#.|..#..|.#...|#....|.#...|..#..|...#.",
    ">": ".#...|..#..|...#.|....#|...#.|..#..|.#...",
    "'": "..#..|..#..|.#...|.....|.....|.....|.....",
    "?": ".###.|#...#|....#|...#.|..#..|.....|..#..",
    "#": ".#.#.|.#.#.|#####|.#.#.|#####|.#.#.|.#.#.",
    "~": ".....|.....|.#...|#.#.#|...#.|.....|.....",
}
_FONT = {k: np.array([[c == "#" for c in row] for row in v.split("|")], bool) for k, v in _GLYPHS.items()}
_FONT["x"] = np.array([[c == "#" for c in row] for row in
                       ".....|.....|#...#|.#.#.|..#..|.#.#.|#...#".split("|")], bool)  # times sign
_FONT["²"] = np.array([[c == "#" for c in row] for row in
                       ".##..|...#.|..#..|.###.|.....|.....|.....".split("|")], bool)

BLACK, GREY, LIGHT, WHITE = (0.0, 0.0, 0.0), (0.45, 0.45, 0.45), (0.88, 0.88, 0.88), (1.0, 1.0, 1.0)
PALETTE = [(0.12, 0.47, 0.71), (1.0, 0.5, 0.05), (0.17, 0.63, 0.17), (0.84, 0.15, 0.16), (0.58, 0.4, 0.74),
           (0.55, 0.34, 0.29), (0.89, 0.47, 0.76), (0.5, 0.5, 0.5), (0.74, 0.74, 0.13), (0.09, 0.75, 0.81)]
MARKERS = ("o", "s", "^", "v", "d", "+", "x")


def canvas(w, h, colour=WHITE):
    return np.ones((h, w, 3)) * np.asarray(colour, float)


def text_size(s, scale=2):
    return (6 * len(s) - 1) * scale, 7 * scale


def text(img, x, y, s, colour=BLACK, scale=2, anchor="left"):
    """Draw ``s`` with its top-left corner at (x, y); anchor left|center|right."""
    w, _ = text_size(s, scale)
    if anchor == "center":
        x -= w // 2
    elif anchor == "right":
        x -= w
    x, y = int(round(x)), int(round(y))
    for ch in s:
        g = _FONT.get(ch, _FONT.get(ch.upper(), _FONT["?"]))
        big = np.kron(g, np.ones((scale, scale), bool))
        h0, w0 = big.shape
        ys, xs = np.nonzero(big)
        ys, xs = ys + y, xs + x
        ok = (ys >= 0) & (ys < img.shape[0]) & (xs >= 0) & (xs < img.shape[1])
        img[ys[ok], xs[ok]] = colour
        x += 6 * scale


def text_vertical(img, x, y, s, colour=BLACK, scale=2):
    """``s`` rotated 90 degrees counter-clockwise, centred vertically on y."""
    w, h = text_size(s, scale)
    tmp = canvas(w, h)
    text(tmp, 0, 0, s, colour, scale)
    rot = np.rot90(tmp)
    y0 = int(y - rot.shape[0] // 2)
    ink = rot.min(axis=2) < 1.0
    ys, xs = np.nonzero(ink)
    ys, xs = ys + y0, xs + int(x)
    ok = (ys >= 0) & (ys < img.shape[0]) & (xs >= 0) & (xs < img.shape[1])
    img[ys[ok], xs[ok]] = rot[ink][ok]


def line(img, x0, y0, x1, y1, colour=BLACK, width=1, dash=0):
    n = int(max(abs(x1 - x0), abs(y1 - y0)) * 2) + 2
    t = np.linspace(0.0, 1.0, n)
    if dash:
        t = t[(np.floor(t * np.hypot(x1 - x0, y1 - y0) / dash) % 2) == 0]
    xs, ys = x0 + t * (x1 - x0), y0 + t * (y1 - y0)
    r = width / 2.0
    for dx in np.arange(-r + 0.5, r, 1.0) if width > 1 else [0.0]:
        for dy in np.arange(-r + 0.5, r, 1.0) if width > 1 else [0.0]:
            xi, yi = np.rint(xs + dx).astype(int), np.rint(ys + dy).astype(int)
            ok = (yi >= 0) & (yi < img.shape[0]) & (xi >= 0) & (xi < img.shape[1])
            img[yi[ok], xi[ok]] = colour


def rect(img, x0, y0, x1, y1, colour=BLACK, fill=False):
    x0, y0, x1, y1 = int(x0), int(y0), int(x1), int(y1)
    if fill:
        img[max(0, y0):y1 + 1, max(0, x0):x1 + 1] = colour
    else:
        for a, b, c, d in ((x0, y0, x1, y0), (x0, y1, x1, y1), (x0, y0, x0, y1), (x1, y0, x1, y1)):
            line(img, a, b, c, d, colour)


def marker(img, x, y, kind="o", colour=BLACK, size=5):
    yy, xx = np.mgrid[-size:size + 1, -size:size + 1]
    if kind == "o":
        m = xx ** 2 + yy ** 2 <= size ** 2
    elif kind == "s":
        m = np.ones_like(xx, bool) & (np.abs(xx) <= size - 1) & (np.abs(yy) <= size - 1)
    elif kind == "^":
        m = (yy >= -size + 1) & (np.abs(xx) * 2 <= (yy + size))
    elif kind == "v":
        m = (yy <= size - 1) & (np.abs(xx) * 2 <= (size - yy))
    elif kind == "d":
        m = np.abs(xx) + np.abs(yy) <= size
    elif kind == "+":
        m = (np.abs(xx) <= 1) | (np.abs(yy) <= 1)
    else:  # x
        m = (np.abs(xx - yy) <= 1) | (np.abs(xx + yy) <= 1)
    ys, xs = np.nonzero(m)
    ys, xs = ys + int(round(y)) - size, xs + int(round(x)) - size
    ok = (ys >= 0) & (ys < img.shape[0]) & (xs >= 0) & (xs < img.shape[1])
    img[ys[ok], xs[ok]] = colour


def _fmt_decade(e):
    return f"1E{e}" if e not in (0, 1, 2, 3, -1) else {0: "1", 1: "10", 2: "100", 3: "1000", -1: "0.1"}[e]


class LogLogAxes:
    """A log-log plot area inside ``img`` at pixel box (x0, y0, x1, y1)."""

    def __init__(self, img, box, xlim, ylim, xlabel="", ylabel="", title=""):
        self.img, (self.x0, self.y0, self.x1, self.y1) = img, box
        self.lx = (math.floor(math.log10(xlim[0])), math.ceil(math.log10(xlim[1])))
        self.ly = (math.floor(math.log10(ylim[0])), math.ceil(math.log10(ylim[1])))
        if self.lx[0] == self.lx[1]:
            self.lx = (self.lx[0], self.lx[0] + 1)
        if self.ly[0] == self.ly[1]:
            self.ly = (self.ly[0], self.ly[0] + 1)
        for e in range(self.lx[0], self.lx[1] + 1):
            for k in range(1, 10):
                if e == self.lx[1] and k > 1:
                    break
                px = self.px(k * 10.0 ** e, None)[0]
                line(img, px, self.y0, px, self.y1, LIGHT if k > 1 else (0.75, 0.75, 0.75))
            px = self.px(10.0 ** e, None)[0]
            line(img, px, self.y1, px, self.y1 + 5, BLACK)
            text(img, px, self.y1 + 9, _fmt_decade(e), BLACK, 2, "center")
        for e in range(self.ly[0], self.ly[1] + 1):
            for k in range(1, 10):
                if e == self.ly[1] and k > 1:
                    break
                py = self.px(None, k * 10.0 ** e)[1]
                line(img, self.x0, py, self.x1, py, LIGHT if k > 1 else (0.75, 0.75, 0.75))
            py = self.px(None, 10.0 ** e)[1]
            line(img, self.x0 - 5, py, self.x0, py, BLACK)
            text(img, self.x0 - 9, py - 7, _fmt_decade(e), BLACK, 2, "right")
        rect(img, self.x0, self.y0, self.x1, self.y1, BLACK)
        if xlabel:
            text(img, (self.x0 + self.x1) / 2, self.y1 + 32, xlabel, BLACK, 2, "center")
        if ylabel:
            text_vertical(img, self.x0 - 82, (self.y0 + self.y1) / 2, ylabel, BLACK, 2)
        if title:
            text(img, (self.x0 + self.x1) / 2, self.y0 - 22, title, BLACK, 2, "center")

    def px(self, x, y):
        fx = None if x is None else (math.log10(x) - self.lx[0]) / (self.lx[1] - self.lx[0])
        fy = None if y is None else (math.log10(y) - self.ly[0]) / (self.ly[1] - self.ly[0])
        return (None if fx is None else self.x0 + fx * (self.x1 - self.x0),
                None if fy is None else self.y1 - fy * (self.y1 - self.y0))

    def series(self, xs, ys, colour, kind="o", connect=True, dash=0):
        pts = [self.px(x, y) for x, y in zip(xs, ys) if x and y and x > 0 and y > 0]
        if connect:
            for (a, b), (c, d) in zip(pts[:-1], pts[1:]):
                line(self.img, a, b, c, d, colour, width=2, dash=dash)
        for a, b in pts:
            marker(self.img, a, b, kind, colour)


def legend(img, x, y, entries, scale=2):
    """entries: [(label, colour, marker)]; drawn in a box at (x, y)."""
    w = max(text_size(e[0], scale)[0] for e in entries) + 40
    h = len(entries) * 9 * scale + 10
    rect(img, x, y, x + w, y + h, WHITE, fill=True)
    rect(img, x, y, x + w, y + h, GREY)
    for i, (label, colour, kind) in enumerate(entries):
        cy = y + 8 + i * 9 * scale + 3.5 * scale
        line(img, x + 6, cy, x + 26, cy, colour, width=2)
        marker(img, x + 16, cy, kind, colour)
        text(img, x + 34, cy - 3.5 * scale, label, BLACK, scale)


def loglog_figure(panels, xlabel, ylabel, title, legend_entries, panel_w=560, panel_h=420):
    """panels: [(panel title, [(xs, ys, colour, marker, connect)])] side by side."""
    left, right, top, bottom = 110, 30, 70, 70
    leg_h = len(legend_entries) * 18 + 20
    W = len(panels) * (panel_w + left + right)
    H = top + panel_h + bottom + leg_h + 10
    img = canvas(W, H)
    text(img, W / 2, 10, title, BLACK, 3 if text_size(title, 3)[0] < W - 20 else 2, "center")
    for k, (ptitle, series) in enumerate(panels):
        xs = [x for s in series for x in s[0] if x and x > 0]
        ys = [y for s in series for y in s[1] if y and y > 0]
        if not xs or not ys:
            continue
        ox = k * (panel_w + left + right) + left
        ax = LogLogAxes(img, (ox, top, ox + panel_w, top + panel_h), (min(xs), max(xs)), (min(ys), max(ys)),
                        xlabel, ylabel, ptitle)
        for xs_, ys_, colour, kind, connect in series:
            ax.series(xs_, ys_, colour, kind, connect)
    legend(img, left, top + panel_h + bottom - 8, legend_entries)
    return img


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
    """rows: list of lists of top-down RGB panels (same size); one title per column."""
    ph, pw = rows[0][0].shape[:2]
    label_w = max(text_size(s, 2)[0] for s in row_labels) + 20 if row_labels else 0
    W = label_w + len(titles) * (pw + pad) + pad
    H = 50 + len(rows) * (ph + pad + 26) + pad
    img = canvas(W, H)
    text(img, W / 2, 10, title, BLACK, 3, "center")
    for r, row in enumerate(rows):
        y = 50 + r * (ph + pad + 26) + 26
        if row_labels:
            text(img, 8, y + ph / 2 - 7, row_labels[r], BLACK, 2)
        for c, p in enumerate(row):
            x = label_w + pad + c * (pw + pad)
            if p is None:
                continue
            img[y:y + ph, x:x + pw] = p
            rect(img, x - 1, y - 1, x + pw, y + ph, GREY)
            if r == 0:
                text(img, x + pw / 2, y - 20, titles[c], BLACK, 2, "center")
    return img


def save_png(path, img):
    """Write a top-down canvas as an 8-bit PNG (overwrites)."""
    import bpy  # noqa: F401  (puts OpenImageIO on the path)

    from penumbra.pipeline.outputs import write_image_file

    return write_image_file(path, np.ascontiguousarray(img[::-1]), "png", bit_depth=8, overwrite=True)
