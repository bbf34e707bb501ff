"""A picture of a song's timeline: measures, meters, tempo curve and markers (matplotlib, PNG/PDF)."""

from __future__ import annotations

import os

import numpy as np

from ..music.timeline import TempoMap


def plot_timeline(tm: TempoMap, path: str | os.PathLike, title: str | None = None) -> None:
    """Draw ``tm`` to ``path`` (format from the suffix): tempo over time, bar lines, meters, markers."""
    import matplotlib  # lazy: matplotlib costs ~1 s at import; only the plot draws

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    measures = tm.measures
    starts = np.array([m.start_s for m in measures])
    end = starts[-1] + measures[-1].duration_s
    fig, (ax_t, ax_m) = plt.subplots(2, 1, figsize=(14, 5.5), sharex=True, gridspec_kw={"height_ratios": [3, 1.4]})
    # Tempo as a step curve sampled densely enough to show every change.
    tick_knots = np.array([t.tick for t in tm.tempos] + [tm.end_of_measures_tick])
    secs = np.asarray(tm.ticks_to_seconds(tick_knots))
    bpms = [t.bpm for t in tm.tempos]
    ax_t.step(secs, bpms + [bpms[-1]], where="post", color="#4363d8", lw=1.4)
    ax_t.set_ylabel("tempo (quarter-note bpm)")
    lo, hi = min(bpms), max(bpms)
    pad = max(5.0, 0.1 * (hi - lo))
    ax_t.set_ylim(lo - pad, hi + pad * 2.5)
    for k in tm.markers:
        t = float(tm.ticks_to_seconds(k.tick))
        colour = "#e6194b" if k.kind == "marker" else "#f58231"
        ax_t.axvline(t, color=colour, lw=1.0, ls="--")
        ax_t.text(t, hi + pad * 2.3, f" {k.text}", rotation=90, va="top", ha="left", fontsize=8, color=colour)
    ax_t.set_title(title or f"{os.path.basename(tm.source) or 'song'}: {tm.measure_count} measures, {tm.duration_s:.1f} s")
    ax_t.grid(axis="y", alpha=0.3)
    # Measures: a bar line each, labelled every few, meter text where it changes.
    every = max(1, int(np.ceil(len(measures) / 40)))
    ax_m.vlines(starts, 0, 1, color="#333333", lw=0.6)
    ax_m.vlines([end], 0, 1, color="#333333", lw=1.6)
    last_meter = None
    for m in measures:
        if (m.index - 1) % every == 0:
            ax_m.text(m.start_s, 1.05, str(m.index), fontsize=7, ha="left", va="bottom")
        meter = (m.numerator, m.denominator)
        if meter != last_meter:
            ax_m.text(m.start_s, 0.5, f" {m.numerator}/{m.denominator}", fontsize=9, va="center", color="#911eb4",
                      fontweight="bold")
            last_meter = meter
        if m.short:
            ax_m.axvspan(m.start_s, m.start_s + m.duration_s, color="#f58231", alpha=0.25)
    ax_m.set_ylim(0, 1.5)
    ax_m.set_yticks([])
    ax_m.set_ylabel("measures")
    ax_m.set_xlabel("time (s)")
    ax_m.set_xlim(min(0.0, starts[0]), end)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
