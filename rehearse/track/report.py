"""The rehearsal report: planned versus tracked as pictures and tables in one HTML page.

:func:`build_report` writes, into one folder, ``compare.json`` (the numbers, see
:func:`rehearse.track.compare.compare`), ``paths.png`` (every dancer's planned and
tracked path over the stage), ``paths_by_dancer.png`` (the same, one small stage per
dancer), ``error.png`` (each dancer's distance from the plan over time, measure
ends marked), ``measures.png`` (error per dancer per measure as a grid) and
``index.html``, which shows them with the summary table, the swaps, the
near-misses and the per-measure errors.  The page needs nothing but the images
beside it.  :func:`demo_tracked_rehearsal` is the demo's tracked rehearsal.
"""

from __future__ import annotations

import html
import io
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..files import staging, write_atomic
from ..show.document import Show, load_show
from .compare import CompareError, Track, compare_with_timeline, read_tracked_csv
from .pipeline import track_video
from .rows import csv_text
from .synthetic import render_show

LATE = "#d62728"  # late or missed marks, in every picture
FIGURES = ("paths.png", "paths_by_dancer.png", "error.png", "measures.png")


@dataclass
class ReportInputs:
    """What the pictures need: the show's stage and dancers, and the comparison's timeline."""

    ids: list[str]
    names: dict[str, str]
    colours: dict[str, str]
    stage: object  # rehearse.show.document.Stage
    times: np.ndarray  # (F,) s show time
    planned: np.ndarray  # (F, n, 2) m
    tracked: np.ndarray  # (F, n, 2) m, NaN untracked
    plan_times: np.ndarray  # all of the plan's frame times (s)
    plan_pos: np.ndarray  # (P, n, 2) m, the whole plan
    result: dict


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    return buf.getvalue()


def _draw_stage(ax, stage) -> None:
    """Stage outline, wings, 1 m grid and which side the audience is on, in stage metres."""
    from matplotlib.patches import Rectangle

    w, d = stage.width, stage.depth
    for x in np.arange(-np.floor(w / 2), np.floor(w / 2) + 1):
        ax.plot([x, x], [0, d], color="#e6e6e6", lw=0.6, zorder=0)
    for y in np.arange(0, np.floor(d) + 1):
        ax.plot([-w / 2, w / 2], [y, y], color="#e6e6e6", lw=0.6, zorder=0)
    ax.add_patch(Rectangle((-w / 2, 0), w, d, fill=False, ec="#444", lw=1.5, zorder=1))
    for wing in getattr(stage, "wings", []):
        ax.add_patch(Rectangle((wing.x - wing.width / 2, wing.y - wing.depth / 2), wing.width, wing.depth,
                               fc="#f2f2f2", ec="#bbb", lw=0.6, zorder=0))
    ax.text(0, -0.25, "audience", ha="center", va="top", fontsize=8, color="#666")
    ax.set_aspect("equal")
    half = w / 2 + max((wg.width for wg in getattr(stage, "wings", [])), default=0.0) + 0.3
    ax.set_xlim(-half, half)
    ax.set_ylim(-0.8, d + 0.4)
    ax.tick_params(labelsize=7)


def _mark_arrays(inp: ReportInputs) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Measure-end times (M,) s, errors (M, n) m (NaN unknown) and measure indices (M,) from the result."""
    ms = inp.result["measures"]
    mt = np.array([m["time_s"] for m in ms])
    err = np.array([[np.nan if m["errors"][d] is None else m["errors"][d] for d in inp.ids] for m in ms])
    return mt, err.reshape(len(ms), len(inp.ids)), np.array([m["index"] for m in ms])


def paths_figure(inp: ReportInputs, focus: str | None = None, ax=None):
    """Planned (dashed) and tracked (solid) paths over the stage; marks as rings, late marks in red.

    With ``focus`` only that dancer is drawn strongly, the others faint (one panel of the small multiples).
    """
    from matplotlib.figure import Figure  # lazy: matplotlib costs 0.3 s at import; only the report draws

    fig = None
    if ax is None:
        fig = Figure(figsize=(11, 7.5))
        ax = fig.add_subplot()
    _draw_stage(ax, inp.stage)
    mt, _, mindex = _mark_arrays(inp)
    marks_at = np.clip(np.searchsorted(inp.plan_times, mt - 1e-9), 0, len(inp.plan_times) - 1)
    for j in range(len(inp.ids)):
        _draw_dancer_paths(ax, inp, j, marks_at, mindex, focus)
    if focus is None:
        _draw_swaps_and_near_misses(ax, inp)
        ax.set_title("Planned (dashed) and tracked (solid) paths; rings: marks at measure ends, filled red: late "
                     "or missed, orange X: near-miss, arrows: swaps", fontsize=9)
    else:
        r = inp.result["dancers"][focus]
        mean = "—" if r["mean_error_m"] is None else f"{r['mean_error_m'] * 100:.0f} cm"
        ax.set_title(f"{inp.names[focus]}: mean {mean}, {len(r['late_measures'])} late", fontsize=8)
    ax.set_xlabel("x (m, stage left →)", fontsize=8)
    ax.set_ylabel("y (m, upstage ↑)", fontsize=8)
    return fig


def _draw_dancer_paths(ax, inp: ReportInputs, j: int, marks_at: np.ndarray, mindex: np.ndarray,
                       focus: str | None) -> None:
    """Dancer ``j``'s planned and tracked paths; when drawn strongly (no focus, or the focus) also the marks
    (rings, late ones filled red, labelled when focused) and the name at the start."""
    d = inp.ids[j]
    strong = focus is None or focus == d
    c = inp.colours[d] if strong else "#cfcfcf"
    z = 3 if strong else 2
    ax.plot(inp.plan_pos[:, j, 0], inp.plan_pos[:, j, 1], ls=(0, (4, 3)), lw=1.0, color=c, alpha=0.9, zorder=z)
    ax.plot(inp.tracked[:, j, 0], inp.tracked[:, j, 1], lw=1.8 if strong else 0.8, color=c, alpha=0.85, zorder=z)
    if not strong:
        return
    marks = inp.plan_pos[marks_at, j]
    late = np.isin(mindex, inp.result["dancers"][d]["late_measures"])
    ax.scatter(marks[~late, 0], marks[~late, 1], s=36, facecolors="none", edgecolors=c, lw=1.2, zorder=4)
    ax.scatter(marks[late, 0], marks[late, 1], s=60, facecolors=LATE, edgecolors="k", lw=1.0, alpha=0.8, zorder=5)
    if focus is not None:
        _label_late_marks(ax, marks[late], mindex[late])
    ax.annotate(inp.names[d], inp.plan_pos[0, j], xytext=(-6, 6), textcoords="offset points", fontsize=8, color=c,
                fontweight="bold", zorder=6)


def _label_late_marks(ax, marks: np.ndarray, measures: np.ndarray) -> None:
    """One label per spot: a held mark missed at m10, m11, m12 reads "m10–m12"."""
    spots: list[tuple[np.ndarray, list[int]]] = []
    for p, k in zip(marks, measures, strict=True):
        if spots and np.linalg.norm(spots[-1][0] - p) < 0.05:
            spots[-1][1].append(int(k))
        else:
            spots.append((p, [int(k)]))
    for p, ks in spots:
        text = f"m{ks[0]}" if len(ks) == 1 else f"m{ks[0]}–m{ks[-1]}"
        ax.annotate(text, tuple(p), xytext=(4, 4), textcoords="offset points", fontsize=7)


def _draw_swaps_and_near_misses(ax, inp: ReportInputs) -> None:
    """An arrow per run of swapped measures between the two dancers, an orange X at each near-miss."""
    res = inp.result
    ms = {m["index"]: m["time_s"] for m in res["measures"]}
    for first, last, pair in swap_runs(res.get("swaps", [])):
        i, k = (inp.ids.index(x) for x in pair)
        f = int(np.clip(np.searchsorted(inp.times, ms[first]), 0, len(inp.times) - 1))
        p, q = inp.tracked[f, i], inp.tracked[f, k]
        ax.annotate("", p, q, arrowprops={"arrowstyle": "<->", "color": "k", "lw": 1.5}, zorder=7)
        span = f"m{first}" if first == last else f"m{first}–m{last}"
        ax.text(*(p + q) / 2, f" swap {span}", fontsize=8, zorder=7,
                bbox={"fc": "white", "ec": "none", "alpha": 0.8, "pad": 1})
    for e in res.get("near_misses", []):
        i, k = (inp.ids.index(x) for x in e["dancers"])
        f = int(np.clip(np.searchsorted(inp.times, e["start_s"]), 0, len(inp.times) - 1))
        mid = (inp.tracked[f, i] + inp.tracked[f, k]) / 2
        ax.scatter([mid[0]], [mid[1]], marker="X", s=60, color="#ff7f0e", edgecolors="k", lw=0.5, zorder=7)


def paths_small_multiples(inp: ReportInputs):
    """One small stage per dancer, that dancer's paths strong and the others faint."""
    from matplotlib.figure import Figure

    n = len(inp.ids)
    cols = min(n, 4)
    rows = int(np.ceil(n / cols))
    fig = Figure(figsize=(3.6 * cols, 2.8 * rows))
    axes = fig.subplots(rows, cols, squeeze=False)
    for k, ax in enumerate(axes.ravel()):
        if k < n:
            paths_figure(inp, focus=inp.ids[k], ax=ax)
            ax.set_xlabel("")
            ax.set_ylabel("")
        else:
            ax.set_axis_off()
    fig.tight_layout()
    return fig


def error_figure(inp: ReportInputs):
    """Each dancer's distance from their planned position over show time (cm); measure ends as grey lines."""
    from matplotlib.figure import Figure

    n = len(inp.ids)
    mt, err, mindex = _mark_arrays(inp)
    tol = inp.result["settings"]["tolerance_m"] * 100
    e = np.linalg.norm(inp.tracked - inp.planned, axis=2) * 100  # (F, n) cm
    top = max(np.nanmax(e) if np.isfinite(e).any() else tol, tol) * 1.1
    fig = Figure(figsize=(11, 0.9 + 1.25 * n))
    axes = fig.subplots(n, 1, sharex=True, squeeze=False)[:, 0]
    for j, (d, ax) in enumerate(zip(inp.ids, axes, strict=True)):
        for t in mt:
            ax.axvline(t, color="#dddddd", lw=0.6, zorder=0)
        ax.axhline(tol, color="#999", ls="--", lw=0.8)
        ax.plot(inp.times, e[:, j], color=inp.colours[d], lw=1.3)
        untracked = ~np.isfinite(e[:, j])
        if untracked.any():
            ax.fill_between(inp.times, 0, top, where=untracked, color="#f4cccc", alpha=0.6, lw=0, step="mid")
        late = np.isin(mindex, inp.result["dancers"][d]["late_measures"])
        ax.scatter(mt[~late], err[~late, j] * 100, s=12, color=inp.colours[d], zorder=3)
        ax.scatter(mt[late], err[late, j] * 100, s=26, color=LATE, edgecolors="k", lw=0.6, zorder=4)
        ax.set_ylim(0, top)
        ax.set_ylabel(inp.names[d], rotation=0, ha="right", va="center", fontsize=8)
        ax.tick_params(labelsize=7)
    axes[-1].set_xlabel("show time (s); grey lines: measure ends", fontsize=8)
    step = max(1, len(mt) // 16)
    sec = axes[0].secondary_xaxis("top")
    sec.set_xticks(mt[::step], [f"m{k}" for k in mindex[::step]], fontsize=7)
    axes[0].set_title(f"Distance from the plan (cm); dashed: the {tol:.0f} cm tolerance, red dots: late marks, "
                      "pink: not tracked", fontsize=9, pad=18)
    fig.tight_layout()
    return fig


def measures_figure(inp: ReportInputs):
    """Error per dancer (rows) per measure end (columns) as colour, values in cm; late cells boxed."""
    from matplotlib.figure import Figure
    from matplotlib.patches import Rectangle

    mt, err, mindex = _mark_arrays(inp)
    n, M = len(inp.ids), len(mt)
    tol = inp.result["settings"]["tolerance_m"]
    fig = Figure(figsize=(min(2 + 0.45 * M, 24), 1.2 + 0.45 * n))
    ax = fig.add_subplot()
    from matplotlib import colormaps

    cmap = colormaps["RdYlGn_r"].with_extremes(bad="#eeeeee")  # grey: not tracked at that mark
    im = ax.imshow(np.ma.masked_invalid(err.T * 100), cmap=cmap, vmin=0, vmax=2 * tol * 100, aspect="auto")
    if M <= 40:
        for m in range(M):
            for j in range(n):
                v = err[m, j]
                ax.text(m, j, "—" if not np.isfinite(v) else f"{v * 100:.0f}", ha="center", va="center", fontsize=7)
    for j, d in enumerate(inp.ids):
        for k in inp.result["dancers"][d]["late_measures"]:
            m = int(np.nonzero(mindex == k)[0][0])
            ax.add_patch(Rectangle((m - 0.5, j - 0.5), 1, 1, fill=False, ec="k", lw=1.6))
    ax.set_yticks(range(n), [inp.names[d] for d in inp.ids], fontsize=8)
    step = max(1, M // 30)
    ax.set_xticks(range(0, M, step), [str(k) for k in mindex[::step]], fontsize=7)
    ax.set_xlabel("measure", fontsize=8)
    fig.colorbar(im, ax=ax, label="cm from the mark", fraction=0.03)
    ax.set_title("Distance from the mark at each measure end (cm); boxed: late or missed", fontsize=9)
    fig.tight_layout()
    return fig


def swap_runs(swaps: list[dict]) -> list[tuple[int, int, tuple[str, str]]]:
    """Swaps of the same pair at consecutive measures joined: ``(first measure, last measure, pair)``."""
    runs: dict[tuple[str, str], list[list[int]]] = {}
    for s in sorted(swaps, key=lambda s: s["measure"]):
        pair = (s["dancers"][0], s["dancers"][1])
        r = runs.setdefault(pair, [])
        if r and r[-1][1] == s["measure"] - 1:
            r[-1][1] = s["measure"]
        else:
            r.append([s["measure"], s["measure"]])
    return sorted((a, b, p) for p, rs in runs.items() for a, b in rs)


def _cm(v: float | None) -> str:
    return "—" if v is None else f"{v * 100:.0f}"


def report_html(inp: ReportInputs, title: str) -> str:
    """The report page: summary, pictures (``FIGURES`` beside it), swaps, near-misses, per-measure table."""
    res = inp.result
    e = html.escape
    rows = _dancer_rows(inp)
    swaps, near = _swap_items(inp), _near_miss_items(inp)
    head = "".join(f"<th>{e(inp.names[d])}</th>" for d in inp.ids)
    body = _measure_rows(inp)
    s = summary(res)
    tol = res["settings"]["tolerance_m"]
    return f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>{e(title)}: rehearsal report</title>
<style>
body{{font-family:system-ui,sans-serif;margin:2em;max-width:1200px;color:#222}}
table{{border-collapse:collapse;margin:1em 0}} td,th{{border:1px solid #ccc;padding:3px 8px;text-align:right}}
td:first-child,th:first-child{{text-align:left}} .bad{{background:#fbd5d5;font-weight:bold}}
img{{max-width:100%;border:1px solid #ddd;margin:0.5em 0}} .note{{color:#666;font-size:90%}}
</style></head><body>
<h1>{e(title)}: planned versus tracked</h1>
<p>{e(s)}</p>
<p class="note">Errors are distances (cm) between where a dancer was tracked and their planned mark at each
measure end. A mark is late when the dancer reached it more than {res['settings']['late_s']} s after the
measure ended, or did not come within {tol * 100:.0f} cm of it before the next measure end.</p>
<h2>Summary</h2>
<table><tr><th>dancer</th><th>mean error (cm)</th><th>max error (cm)</th><th>late measures</th><th>swaps</th>
<th>near-misses</th><th>tracked marks</th></tr>
{''.join(rows)}</table>
<h2>Paths</h2><img src="paths.png" alt="planned and tracked paths over the stage">
<img src="paths_by_dancer.png" alt="each dancer's planned and tracked path">
<h2>Error over time</h2><img src="error.png" alt="distance from the plan over time per dancer">
<h2>Measure by measure</h2><img src="measures.png" alt="error per dancer per measure">
<h2>Swaps</h2>{f'<ul>{swaps}</ul>' if swaps else '<p>None.</p>'}
<h2>Near-misses</h2>
<p class="note">Two dancers closer than {res['settings']['near_m'] * 100:.0f} cm where the plan keeps them apart.</p>
{f'<ul>{near}</ul>' if near else '<p>None.</p>'}
<h2>Errors per measure (cm)</h2>
<table><tr><th>measure</th><th>time (s)</th>{head}</tr>
{''.join(body)}</table>
<p class="note">Numbers: compare.json beside this page.</p>
</body></html>
"""


def _dancer_rows(inp: ReportInputs) -> list[str]:
    """The summary table's rows: per dancer mean and max error (cm), late measures, swaps, near-misses."""
    res, e = inp.result, html.escape
    rows = []
    for d in inp.ids:
        r = res["dancers"][d]
        late = ", ".join(str(k) for k in r["late_measures"]) or "none"
        rows.append(f"<tr><td style='border-left:6px solid {e(inp.colours[d])}'>{e(inp.names[d])} ({e(d)})</td>"
                    f"<td>{_cm(r['mean_error_m'])}</td><td>{_cm(r['max_error_m'])}</td>"
                    f"<td class='{'bad' if r['late_measures'] else ''}'>{e(late)}</td><td>{r['swaps']}</td>"
                    f"<td>{r['near_misses']}</td><td>{r['tracked_measures']}/{len(res['measures'])}</td></tr>")
    return rows


def _swap_items(inp: ReportInputs) -> str:
    """``<li>`` per run of swapped measures ('' when none)."""
    e = html.escape
    return "".join(f"<li>{'measure ' + str(a) if a == b else f'measures {a}–{b}'}: {e(inp.names[p[0]])} and "
                   f"{e(inp.names[p[1]])} stood on each other's marks</li>" for a, b, p in swap_runs(inp.result["swaps"]))


def _near_miss_items(inp: ReportInputs) -> str:
    """``<li>`` per near-miss: the measure, when (s) and how close (cm) ('' when none)."""
    e = html.escape
    return "".join(f"<li>measure {m['measure']}, {m['start_s']:.2f}–{m['end_s']:.2f} s: "
                   f"{e(inp.names[m['dancers'][0]])} and {e(inp.names[m['dancers'][1]])} came within "
                   f"{m['min_distance_m'] * 100:.0f} cm</li>" for m in inp.result["near_misses"])


def _measure_rows(inp: ReportInputs) -> list[str]:
    """The per-measure table's rows: each dancer's error (cm) at the measure end, late cells marked."""
    body = []
    for m in inp.result["measures"]:
        cells = "".join(f"<td class='{'bad' if d in m['late'] else ''}'>{_cm(m['errors'][d])}</td>" for d in inp.ids)
        body.append(f"<tr><td>{m['index']}</td><td>{m['time_s']:.2f}</td>{cells}</tr>")
    return body


def summary(res: dict) -> str:
    """One line: dancers, worst error, late marks, swaps, near-misses."""
    worst = [d["max_error_m"] for d in res["dancers"].values() if d["max_error_m"] is not None]
    late = sum(len(d["late_measures"]) for d in res["dancers"].values())
    w = f"worst error at a measure end {max(worst) * 100:.1f} cm" if worst else "no dancer tracked at a measure end"
    return (f"{len(res['dancers'])} dancers, {w}, {late} late marks, {len(res['swaps'])} swaps, "
            f"{len(res['near_misses'])} near-misses")


def build_report(show: Show, tracked: dict[str, Track], out_dir: str | Path, offset_s: float = 0.0,
                 progress: Callable[[int, int], None] | None = None, *, tolerance_m: float = 0.3, late_s: float = 0.25,
                 max_gap_s: float = 0.5, near_m: float = 0.5, timing: str = "offset") -> dict:
    """Compare ``tracked`` (tracked time 0 = show time ``offset_s``) with the plan of ``show`` (a loaded
    :class:`~rehearse.show.document.Show`); write the report folder.

    ``tolerance_m``, ``late_s``, ``max_gap_s``, ``near_m`` and ``timing`` are :func:`~rehearse.track.compare.compare`'s.
    ``progress(steps done, steps)`` is called after the comparison and after each figure and page.
    Returns the ``compare.json`` data.  A show without a plan raises :class:`~rehearse.track.compare.CompareError`
    (from :func:`~rehearse.track.compare.compare`, which needs the plan's measures).
    """
    if show.plan is None:
        raise CompareError("plan: no measures stored; run `rehearse plan SHOW.json --write` first")
    res, (ids, times, planned, trk) = compare_with_timeline(show.plan, tracked, offset_s, tolerance_m, late_s,
                                                            max_gap_s, near_m, timing)
    _, pt, ppos, _ = show.plan.samples()
    by = {d.id: d for d in show.dancers}
    inp = ReportInputs(ids, {d: by[d].name if d in by else d for d in ids},
                       {d: by[d].colour if d in by else "#808080" for d in ids}, show.stage, times, planned, trk,
                       pt, ppos, res)
    with staging(out_dir) as out:  # the page and its pictures arrive together, or the old report stays
        write_atomic(out / "compare.json", (json.dumps(res, indent=1) + "\n").encode("utf-8"))
        steps = 2 + len(FIGURES)
        say = progress or (lambda _done, _total: None)
        say(1, steps)
        for k, (name, make) in enumerate(zip(FIGURES, (paths_figure, paths_small_multiples, error_figure,
                                                        measures_figure), strict=True), start=2):
            write_atomic(out / name, _png(make(inp)))
            say(k, steps)
        write_atomic(out / "index.html", report_html(inp, show.title).encode("utf-8"))
        say(steps, steps)
    return res


def demo_tracked_rehearsal(show_path: Path, folder: Path) -> str:
    """The demo's tracked rehearsal: film the plan from above (synthetic), track it, write the HTML report.

    Writes ``folder``/overhead.mp4, calib.toml, tracked.csv and report/ (index.html, PNGs, compare.json);
    returns the one-line summary.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    video, calib, tracked = folder / "overhead.mp4", folder / "calib.toml", folder / "tracked.csv"
    render_show(show_path, video, calib)
    show = load_show(show_path)
    # what `rehearse track VIDEO --calib --show -o tracked.csv` and `rehearse compare` do, as a user would run them
    rows = track_video(str(video), str(calib), [d.id for d in show.dancers])
    write_atomic(tracked, csv_text(rows).encode("utf-8"))
    # the video starts at the plan's first sample: that is the offset a user would pass
    build_report(show, read_tracked_csv(tracked), folder / "report", offset_s=float(show.plan.t0_s) if show.plan else 0.0)
    res = json.loads((folder / "report" / "compare.json").read_text(encoding="utf-8"))
    return f"rehearsal: overhead video tracked and compared, {summary(res)} -> {folder.name}/report/index.html"
