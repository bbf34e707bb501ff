""""What changed for me": a page per dancer and one for the stage manager, from a diff of two show versions.

A dancer's page, in the storyboard's style (:mod:`rehearse.render.storyboard`: the stage from above,
audience at the bottom, wings, centre line and the 1 m spike grid): only the measures that changed for
them; on the stage their old marks as dashed rings joined by a dashed line and their new marks as
their coloured circle with the facing triangle, an arrow from each old mark to its new one and the
measure numbers; beside it a table, one row per run of measures: the measures, the new counts (beats
of the new meter, the tempo and the time of the first downbeat) and what changed (marks, facing,
path, step, groups).  A dancer with no change gets a page with one line: "no change".  The stage
manager's page lists the song's changes and every changed cue (old and new trigger).

:func:`show_marks` gives a show's marks (its stored plan, or one evaluated when it has none);
:func:`changes` is the diff the command and the interface show; :func:`render_change_sheets`
writes the pages (PDF and PNG each: a dancer is handed their own file).
"""

from __future__ import annotations

import re
import textwrap
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..show.versions import Change, DancerDiff, Marks, ShowDiff, diff_shows, stored_marks
from ..stage.errors import StageError
from ..stage.plan import evaluate
from .storyboard import INK, MUTED, PAGE, WARN, draw_dancer, draw_stage

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from ..show.document import Show

MAX_ROWS = 22  # table rows a page holds; the rest are counted ("rehearse show diff" lists them all)


def show_marks(show: Show, fps: float = 30.0) -> Marks:
    """The show's marks: its stored plan's, or a plan evaluated now (:func:`rehearse.stage.plan.evaluate`)
    when it stores none; ``Marks.source`` says which."""
    marks = stored_marks(show)
    if marks is not None:
        return marks
    plan = evaluate(show, fps=fps)
    return Marks.from_samples(plan.dancers, plan.times, plan.positions, plan.facing,
                              plan.times[plan.measure_frame], "evaluated")


def changes(old: Show, new: Show) -> ShowDiff:
    """The measure-aligned diff of two versions of a show, marks from each one's plan (stored, or evaluated
    when it has none): what ``rehearse show diff`` prints and the interface shows."""
    return diff_shows(old, new, show_marks(old), show_marks(new))


def _rows(changes_: tuple[Change, ...]) -> list[tuple[str, int | None, int | None, list[Change]]]:
    """(kind, first, last, changes): group changes and runs of consecutive measures of one kind of change."""
    rows: list[tuple[str, int | None, int | None, list[Change]]] = []
    for c in changes_:
        kind = "mark" if c.kind in ("mark", "facing", "path") else c.kind
        if c.kind == "step":
            a, b = c.data["measures"]
            rows.append((kind, a, b, [c]))
        elif rows and rows[-1][0] == kind and kind == "mark" and rows[-1][2] is not None and c.measure == rows[-1][2] + 1:
            k, a, _, cs = rows[-1]
            rows[-1] = (k, a, c.measure, cs + [c])
        else:
            rows.append((kind, c.measure, c.measure, [c]))
    return sorted(rows, key=lambda r: (r[1] if r[1] is not None else -1, r[0] != "mark"))


def _counts_text(show: Show, first: int | None, last: int | None) -> str:
    """The new counts of measures first..last: beats of the meter, tempo, time of the first downbeat."""
    if first is None:
        return "whole show"
    tm = show.music.tempo_map
    if first < 1:
        return "start"
    m = min(first, tm.measure_count)
    meter = tm.meter_at_measure(m)
    t = float(tm.measure_start_s(m)) - float(tm.measure_start_s(1))
    bpm = float(np.atleast_1d(tm.bpm_at_tick(tm.measure_beat_to_ticks(m, 1.0)))[0])
    n = meter.numerator
    return f"{n} counts{' each' if last and last > first else ''} ({meter.text}, {bpm:.0f} bpm) from {int(t // 60)}:{t % 60:04.1f}"


def _row_text(kind: str, cs: list[Change]) -> str:
    """What a table row says changed: a step, the song's new measures, or a run of marks (the largest move)."""
    if kind == "step":
        return cs[0].text.split(": ", 1)[-1]
    if kind == "added_measures":
        return "the song's new measures: " + cs[0].text.split(": ", 1)[-1]
    if kind != "mark" or len(cs) == 1:
        return cs[0].text
    moved = [c.data.get("moved_m", 0.0) for c in cs]
    if not any(moved):
        return f"{', '.join(sorted({c.kind for c in cs}))} changed at every measure end"
    big = cs[int(np.argmax(moved))]
    last = cs[-1]
    ends = f"; new mark at m{last.measure}: {last.text.split(' -> ')[-1]}" if " -> " in last.text else ""
    return f"marks moved up to {max(moved):.2f} m (most at m{big.measure}: {big.text.split(': ', 1)[-1]}){ends}"


def _span_text(a: int | None, b: int | None) -> str:
    """Measures a..b as a table names them ("m3", "m3–5", "start", "show")."""
    if a is None:
        return "show"
    if a == 0:
        return "start"
    return f"m{a}" if a == b else f"m{a}–{b}"


def _song_line(diff: ShowDiff) -> str:
    """One line on the song's changes (the first three)."""
    if not diff.song:
        return "The song did not change."
    return "Song: " + "; ".join(c.text for c in diff.song[:3]) + (" ..." if len(diff.song) > 3 else "")


def dancer_page(diff: ShowDiff, old: Show, new: Show, dancer: str, titles: tuple[str, str]) -> Figure:
    """A dancer's "what changed for me" page (a matplotlib Figure)."""
    import matplotlib.pyplot as plt  # lazy: matplotlib costs ~1 s at import; only the sheets draw

    dd: DancerDiff = diff.dancers[dancer]
    show = new if dd.status != "removed" else old
    d = show.dancer(dancer)
    fig = plt.figure(figsize=PAGE)
    fig.text(0.04, 0.955, f"What changed for you — {d.name} ({d.id})", fontsize=15, weight="bold", color=INK)
    fig.text(0.04, 0.918, f"{new.title}  ·  {titles[0]} → {titles[1]}  ·  marks from the {diff.marks['old']} / "
                          f"{diff.marks['new']} plan; measures of the new song", fontsize=9, color=MUTED)
    if dd.status != "same" or not (dd.changes or dd.in_added):
        line = {"added": "You are new in this version of the show: your whole part is new (see the storyboard).",
                "removed": "You are no longer in this version of the show."}.get(dd.status, "No change for you.")
        fig.text(0.04, 0.84, line, fontsize=13, color=INK)
        return fig
    fig.text(0.04, 0.885, _song_line(diff), fontsize=9, color=WARN if diff.song else MUTED)
    ax = fig.add_axes((0.03, 0.14, 0.5, 0.70))
    draw_stage(ax, new)
    r = float(d.attributes.get("radius_m", 0.3)) if isinstance(d.attributes.get("radius_m"), (int, float)) else 0.3
    rows = _rows(dd.changes) + [("added_measures", c.measure, c.data["measures"][1], [c]) for c in dd.in_added]
    rows.sort(key=lambda r: (r[1] if r[1] is not None else -1, r[0] != "mark"))
    for kind, a, b, cs in rows:
        if kind == "mark":
            _draw_moved_marks(ax, cs, d.colour, d.id[:3], r, _span_text(a, b))
    fig.text(0.04, 0.10, "dashed rings and line: your old marks  ·  coloured: your new marks (triangle: facing)  ·  "
                         "arrows: old → new", fontsize=8, color=MUTED)
    _change_table(fig.add_axes((0.55, 0.06, 0.43, 0.80)), rows, new)
    return fig


def _draw_moved_marks(ax: Axes, cs: list[Change], colour: str, label: str, r: float, when: str) -> None:
    """One run of mark changes on the stage: the old marks dashed, the new ones in ``colour``, an arrow from
    each old mark to its new one, the last of each drawn as the dancer (radius ``r`` m) and ``when`` beside it."""
    olds = np.array([c.data["old"] for c in cs])
    news = np.array([c.data["new"] for c in cs])
    if len(cs) > 1:
        ax.plot(olds[:, 0], olds[:, 1], color=MUTED, lw=1.0, ls=(0, (3, 2)), zorder=3)
        ax.plot(news[:, 0], news[:, 1], color=colour, lw=1.8, alpha=0.9, zorder=3)
    for o, n in zip(olds, news, strict=True):
        if np.hypot(*(n[:2] - o[:2])) > 0.05:
            ax.annotate("", n[:2], o[:2], arrowprops={"arrowstyle": "->", "color": INK, "lw": 0.7}, zorder=4)
    last_old, last_new = olds[-1], news[-1]
    draw_dancer(ax, last_old[0], last_old[1], last_old[2], colour, "", r, ghost=True)
    draw_dancer(ax, last_new[0], last_new[1], last_new[2], colour, label, r)
    ax.annotate(when, last_new[:2], xytext=(8, 8), textcoords="offset points", fontsize=7.5,
                color=INK, weight="bold", zorder=8,
                bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.8})


def _change_table(tab: Axes, rows: list[tuple[str, int | None, int | None, list[Change]]], new: Show) -> None:
    """The page's table on ``tab``: per row the measures, the new counts and what changed (MAX_ROWS of them)."""
    tab.axis("off")
    tab.set_xlim(0, 1)
    tab.set_ylim(0, 1)
    cols = [(0.0, "when"), (0.12, "new counts"), (0.43, "what changed")]
    for x, h in cols:
        tab.text(x, 0.99, h, fontsize=9, weight="bold", color=INK, va="top")
    step = min(0.08, 0.92 / max(min(len(rows), MAX_ROWS), 1))
    for j, (kind, a, b, cs) in enumerate(rows[:MAX_ROWS]):
        y = 0.94 - j * step
        tab.text(0.0, y, _span_text(a, b), fontsize=8, color=INK, va="top", weight="bold")
        tab.text(0.12, y, _wrap(_counts_text(new, a, b), 27), fontsize=7, color=INK, va="top")
        tab.text(0.43, y, _wrap(_row_text(kind, cs), 50, 4), fontsize=7, color=INK, va="top")
    if len(rows) > MAX_ROWS:
        tab.text(0.0, 0.94 - MAX_ROWS * step, f"... and {len(rows) - MAX_ROWS} more (rehearse show diff lists them "
                                              "all)", fontsize=7.5, color=WARN, va="top")


def _wrap(text: str, width: int, lines: int = 3) -> str:
    """``text`` wrapped at ``width`` characters, at most ``lines`` lines."""
    return "\n".join(textwrap.wrap(text, width)[:lines])


def stage_manager_page(diff: ShowDiff, new: Show, titles: tuple[str, str]) -> Figure:
    """The stage manager's page (a matplotlib Figure): the song's changes, the formations and motion segments
    changed, every changed cue, who has changes."""
    import matplotlib.pyplot as plt  # lazy: as in dancer_page

    fig = plt.figure(figsize=PAGE)
    fig.text(0.04, 0.955, "Stage manager — what changed", fontsize=15, weight="bold", color=INK)
    fig.text(0.04, 0.918, f"{new.title}  ·  {titles[0]} → {titles[1]}", fontsize=9, color=MUTED)
    y = 0.87
    fig.text(0.04, y, "Song", fontsize=11, weight="bold", color=INK)
    for c in diff.song[:6] or ():
        y -= 0.03
        fig.text(0.05, y, c.text, fontsize=8.5, color=WARN)
    if not diff.song:
        y -= 0.03
        fig.text(0.05, y, "no change", fontsize=8.5, color=MUTED)
    y -= 0.05
    fig.text(0.04, y, "Formations and motion segments", fontsize=11, weight="bold", color=INK)
    moves = [*diff.formations, *diff.segments]
    for move in moves[:4]:
        y -= 0.03
        fig.text(0.05, y, move.text, fontsize=8.5, color=WARN)
    if len(moves) > 4:
        y -= 0.03
        fig.text(0.05, y, f"... and {len(moves) - 4} more (`rehearse show diff` lists them)", fontsize=8, color=WARN)
    if not moves:
        y -= 0.03
        fig.text(0.05, y, "no change", fontsize=8.5, color=MUTED)
    y -= 0.05
    fig.text(0.04, y, "Cues", fontsize=11, weight="bold", color=INK)
    heads = [(0.05, "cue"), (0.11, "change"), (0.2, "label"), (0.5, "was"), (0.68, "now")]
    if diff.cues:
        y -= 0.03
        for x, h in heads:
            fig.text(x, y, h, fontsize=8.5, weight="bold", color=INK)
    else:
        y -= 0.03
        fig.text(0.05, y, "no change", fontsize=8.5, color=MUTED)
    for cue in diff.cues[:MAX_ROWS]:
        y -= 0.027
        what = cue.kind + (f" ({', '.join(cue.what)})" if cue.what else "")
        for (x, _), cell in zip(heads, [cue.number, what, cue.label[:44], cue.old or "", cue.new or ""], strict=True):
            fig.text(x, y, cell, fontsize=8, color=INK)
    if len(diff.cues) > MAX_ROWS:
        fig.text(0.05, y - 0.027, f"... and {len(diff.cues) - MAX_ROWS} more", fontsize=8, color=WARN)
    changed = [k for k, d in diff.dancers.items() if d.changed]
    same = [k for k, d in diff.dancers.items() if not d.changed]
    fig.text(0.04, 0.08, _wrap(f"Dancers with changes: {', '.join(changed) or 'none'}", 150), fontsize=8.5, color=INK)
    fig.text(0.04, 0.05, _wrap(f"No change: {', '.join(same) or 'none'}", 150), fontsize=8.5, color=MUTED)
    return fig


def _file_name(dancer: str) -> str:
    """A dancer id as a safe file name."""
    return re.sub(r"[^A-Za-z0-9._-]+", "_", dancer) or "dancer"


def render_change_sheets(diff: ShowDiff, old: Show, new: Show, out_dir: str | Path, dpi: int = 110,
                         titles: tuple[str, str] = ("old", "new"), dancers: Iterable[str] | None = None) -> list[Path]:
    """Write ``stage-manager.pdf/.png`` and ``<dancer id>.pdf/.png`` per dancer (or only ``dancers``) into
    ``out_dir`` (made if missing); returns the files written.  ``titles`` name the two versions on the
    pages (e.g. their file names).  A dancer neither show has is a StageError naming the known ones."""
    import matplotlib  # lazy: as in dancer_page

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    pages = [("stage-manager", lambda: stage_manager_page(diff, new, titles))]
    chosen = list(diff.dancers) if dancers is None else list(dict.fromkeys(dancers))
    unknown = [k for k in chosen if k not in diff.dancers]
    if unknown:
        raise StageError(f"--dancer: no dancer {', '.join(map(repr, unknown))} in either show (dancers: {', '.join(diff.dancers)})")
    pages += [(_file_name(k), lambda k=k: dancer_page(diff, old, new, k, titles)) for k in chosen]
    for name, make in pages:
        fig = make()
        try:
            fig.savefig(out / f"{name}.pdf")
            fig.savefig(out / f"{name}.png", dpi=dpi)
        finally:
            plt.close(fig)
        written += [out / f"{name}.pdf", out / f"{name}.png"]
    return written
