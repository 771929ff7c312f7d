"""The ``rgb_array`` picture of a query-selection episode, drawn on matplotlib's Agg canvas.

Three panels, one figure reused for every frame (no pyplot, no GUI backend):

- **Belief** over one pair of features (i, j): each sample w_m of the belief as a dot at
  (w_m[i], w_m[j]), its area proportional to the sample's weight; the mean direction as an
  arrow; the person's true w* as a star when known; for a 2-member query, its tie line (the
  w for which the two asked trajectories are worth the same: exact for d = 2, the
  projection of that plane otherwise). The pair is the two largest |w*| components when the
  true weights are known, else the two largest |mean| components: the features that decide
  the reward, named on the axes, and — with w* known — the same two for the whole episode,
  so a video shows the cloud closing in on the star. (A projection onto principal axes
  would show all d dimensions' spread, but its axes are mixtures that change every step.)
- **Asked query**: the d features of each member of the last slate asked, the member the
  person preferred in full colour, the others pale.
- **Alignment** Σ π_m cos(w_m, w*) after each query so far.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from prefgym.queries import EQUAL

_COLOURS = ("#2563eb", "#dc2626", "#16a34a", "#9333ea", "#ea580c", "#0891b2")


def feature_pair(mean: np.ndarray, truth: np.ndarray | None) -> tuple[int, int]:
    """The two features to draw the belief over: largest |w*| (when known), else |mean|."""
    order = np.argsort(-np.abs(mean if truth is None else truth), kind="stable")
    first, second = sorted(int(i) for i in order[:2])
    return first, second


SHOWN = "shown"
"""The answer :meth:`EpisodePicture.draw` takes for a demonstration (its features: the one
trajectory the person showed)."""


def preferred(answer: Any) -> int | None:
    """The slate position an answer prefers (a ranking's first), None for a skip or a tie."""
    if answer is None or answer == EQUAL:
        return None
    return int(answer[0]) if isinstance(answer, tuple) else int(answer)


class EpisodePicture:
    """Draws episode frames of one env as (height, width, 3) uint8 arrays.

    The axes, ticks and legends are drawn once; each frame restores them and draws only what
    changes (matplotlib's blitting: ~10× faster than redrawing the figure).

    Parameters
    ----------
    feature_names : sequence of str
        The d feature names.
    query_size : int
        K, trajectories per slate.
    budget : int
        Queries per episode (the alignment panel's x range).
    feature_bound : float
        The asked-query panel's y range is ±feature_bound.
    width, height : int
        Frame size in pixels.
    """

    def __init__(self, feature_names: Sequence[str], query_size: int, budget: int,
                 feature_bound: float, width: int = 640, height: int = 360) -> None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        from matplotlib.lines import Line2D
        from matplotlib.ticker import MaxNLocator

        self.names = list(feature_names)
        dim = len(self.names)
        dpi = 80
        self.figure = Figure(figsize=(width / dpi, height / dpi), dpi=dpi)
        self.canvas = FigureCanvasAgg(self.figure)
        grid = self.figure.add_gridspec(2, 2, width_ratios=(1, 1.25), left=0.07, right=0.98,
                                        bottom=0.17, top=0.86, wspace=0.22, hspace=0.55)
        moving = []

        def text(axes: Any, x: float, y: float, into: list, **style: Any) -> Any:
            into.append(axes.text(x, y, "", transform=axes.transAxes, animated=True,
                                  **{"fontsize": 8, "ha": "center", **style}))
            return into[-1]

        belief = self.figure.add_subplot(grid[:, 0], aspect="equal")
        belief.set(xlim=(-1.1, 1.1), ylim=(-1.1, 1.1), xticks=[-1, 0, 1], yticks=[-1, 0, 1])
        belief.tick_params(labelsize=8)
        circle = np.linspace(0, 2 * np.pi, 181)
        belief.plot(np.cos(circle), np.sin(circle), color="#cbd5e1", lw=1)
        self.samples = belief.scatter(np.zeros((0, 2)), np.zeros((0, 2)), s=[],
                                      color="#64748b", alpha=0.5, lw=0, animated=True)
        (self.tie,) = belief.plot([], [], color="#f59e0b", lw=2, ls="--", animated=True)
        (self.mean,) = belief.plot([], [], color="#2563eb", lw=2.5, marker="o",
                                   markevery=[1], animated=True)
        (self.truth,) = belief.plot([], [], color="#dc2626", marker="*", ms=14, ls="none",
                                    animated=True)
        moving += [self.samples, self.tie, self.mean, self.truth]
        self.belief_axes = belief
        self._labels: list = []  # drawn into the background once per feature pair
        text(belief, 0.5, -0.1, self._labels, va="top")
        text(belief, -0.11, 0.5, self._labels, va="center", rotation=90)
        text(belief, 0.5, 1.03, self._labels, va="bottom")
        key = [Line2D([], [], color="#64748b", marker="o", ls="none", alpha=0.5, label="sample"),
               Line2D([], [], color="#2563eb", lw=2.5, label="mean"),
               Line2D([], [], color="#dc2626", marker="*", ms=10, ls="none", label="true w*"),
               Line2D([], [], color="#f59e0b", ls="--", label="tie line of the query")]
        self.figure.legend(handles=key, loc="lower left", bbox_to_anchor=(0.0, 0.0), ncol=4,
                           fontsize=7, frameon=False, handlelength=1.5)

        bars = self.figure.add_subplot(grid[0, 1])
        width_each = 0.8 / query_size
        positions = np.arange(dim)
        colours = [_COLOURS[k % len(_COLOURS)] for k in range(query_size)]
        self.bars = [bars.bar(positions + (k - (query_size - 1) / 2) * width_each,
                              np.zeros(dim), width_each, color=colours[k], animated=True)
                     for k in range(query_size)]
        moving += [bar for group in self.bars for bar in group]
        bars.axhline(0, color="#94a3b8", lw=0.8)
        bars.set_ylim(-feature_bound, feature_bound)
        bars.set_xticks(positions, [name[:14] for name in self.names], fontsize=7,
                        rotation=15 if dim > 4 else 0, ha="right" if dim > 4 else "center")
        bars.tick_params(axis="y", labelsize=7)
        bars.legend(handles=[Line2D([], [], color=c, lw=5, label=f"option {k + 1}")
                             for k, c in enumerate(colours)],
                    loc="upper right", fontsize=6, ncol=query_size, frameon=False)
        self.query_title = text(bars, 0.5, 1.04, moving, va="bottom")
        self.query_axes = bars

        curve = self.figure.add_subplot(grid[1, 1])
        curve.set(xlim=(0, budget), ylim=(-1.05, 1.05), yticks=[-1, 0, 1])
        curve.xaxis.set_major_locator(MaxNLocator(integer=True))
        curve.tick_params(labelsize=7)
        curve.set_title("alignment Σ π·cos(w, w*) after each query", fontsize=8)
        curve.axhline(0, color="#e2e8f0", lw=0.8)
        (self.alignment,) = curve.plot([], [], color="#16a34a", lw=1.8, marker=".", ms=4,
                                       animated=True)
        moving.append(self.alignment)
        self.heading = self.figure.text(0.5, 0.95, "", ha="center", va="center", fontsize=11,
                                        animated=True)
        moving.append(self.heading)
        self._moving = moving
        self.canvas.draw()  # everything that never changes, once
        self._background = self.canvas.copy_from_bbox(self.figure.bbox)
        self._pair: tuple[int, int] | None = None
        self._labelled = self._background

    def draw(self, samples: np.ndarray, weights: np.ndarray, mean: np.ndarray,
             truth: np.ndarray | None, query: tuple[np.ndarray, Any] | None,
             alignments: Sequence[float], heading: str) -> np.ndarray:
        """One frame.

        Parameters
        ----------
        samples : ndarray (M, d)
            Belief samples of w; ``weights`` (M,) their normalised weights.
        mean : ndarray (d,)
            The belief's mean direction.
        truth : ndarray (d,) or None
            The person's true weights, when known.
        query : (ndarray (K, d), answer) or None
            The features of the last slate asked and the answer it got.
        alignments : sequence of float
            Alignment after each query so far (NaN when unknown).
        heading : str
            The figure's title line.
        """
        i, j = feature_pair(mean, truth)
        if self._pair != (i, j):  # the axis labels join the background until the pair changes
            texts = (f"w[{self.names[i]}]", f"w[{self.names[j]}]",
                     f"belief over ({self.names[i]}, {self.names[j]}), {len(weights)} samples")
            self.canvas.restore_region(self._background)
            for label, words in zip(self._labels, texts, strict=True):
                label.set_text(words)
                self.figure.draw_artist(label)
            self._labelled, self._pair = self.canvas.copy_from_bbox(self.figure.bbox), (i, j)
        self.samples.set_offsets(samples[:, [i, j]])
        self.samples.set_sizes(np.clip(weights * len(weights) * 8.0, 1.0, 120.0))
        self.mean.set_data([0.0, mean[i]], [0.0, mean[j]])
        self.truth.set_data(*(([truth[i]], [truth[j]]) if truth is not None else ([], [])))
        self._draw_query(query, i, j)
        finite = [(t + 1, a) for t, a in enumerate(alignments) if np.isfinite(a)]
        self.alignment.set_data([t for t, _ in finite], [a for _, a in finite])
        self.heading.set_text(heading)
        self.canvas.restore_region(self._labelled)
        for artist in self._moving:
            self.figure.draw_artist(artist)
        return np.asarray(self.canvas.buffer_rgba())[:, :, :3].copy()

    def _draw_query(self, query: tuple[np.ndarray, Any] | None, i: int, j: int) -> None:
        self.tie.set_data([], [])
        if query is None:
            for bars in self.bars:
                for bar in bars:
                    bar.set_height(0.0)
            self.query_title.set_text("no query asked yet")
            return
        features, answer = query
        shown = answer == SHOWN
        best = 0 if shown else preferred(answer)
        for k, bars in enumerate(self.bars):  # a smaller slate than the largest leaves bars out
            for bar, value in zip(bars, features[k] if k < len(features) else 0 * features[0],
                                  strict=True):
                bar.set_height(value)
                bar.set_alpha(1.0 if best in (None, k) else 0.3)
        said = ("skipped" if answer is None else "about equal" if answer == EQUAL
                else "ranked " + " > ".join(str(k + 1) for k in answer)
                if isinstance(answer, tuple) else f"prefers {best + 1}")
        self.query_title.set_text("a demonstration: features of the trajectory shown" if shown
                                  else f"asked query: features of each option ({said})")
        normal = features[0, [i, j]] - features[1, [i, j]] if len(features) == 2 else None
        if normal is not None and np.any(normal):
            direction = np.array([-normal[1], normal[0]]) / np.linalg.norm(normal)
            self.tie.set_data([-direction[0], direction[0]], [-direction[1], direction[1]])
