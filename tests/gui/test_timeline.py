"""The authoring timeline (rehearse/gui/timeline.py): measures a recording's analysis is unsure of are shown,
and what the analysis warned leads the window's warnings tab."""

from __future__ import annotations

from rehearse.music.beats import MEASURE_LOW_CONFIDENCE, analyse_file
from rehearse.music.click import click_audio, click_track, wav_bytes
from rehearse.music.timeline import TempoMap
from rehearse.show.document import new_show, save_show

SR = 22_050


def window_on(qtbot, tm: TempoMap, folder):
    """The interface on a two-dancer show of ``folder``/song.wav (its map ``tm``), shown and exposed."""
    from rehearse.gui.window import MainWindow

    save_show(new_show(tm, 2, "song", song_path="song.wav"), folder / "show.json")
    w = MainWindow(folder / "show.json")
    w.ask = lambda question: True
    w.warn = lambda text: None
    w.resize(1200, 700)
    qtbot.addWidget(w)
    w.show()
    qtbot.waitExposed(w)
    return w


def test_measures_the_analysis_is_unsure_of_get_a_band_in_the_header(qtbot, tmp_path, out_dir):
    tm = TempoMap.constant(110, (3, 4), 24)
    y = click_audio(click_track(tm), SR)
    a, b = (int(float(tm.measure_start_s(m)) * SR) for m in (9, 13))
    y[a:b] = 0.0  # measures 9-12 fall silent: nothing there says where their beats are
    song = tmp_path / "song.wav"
    song.write_bytes(wav_bytes(y, SR))
    res = analyse_file(song)
    w = window_on(qtbot, res.tempo_map, tmp_path)
    view = w.timeline
    unsure = [m for m, _ in view.unsure_measures]
    expected = [i + 1 for i, c in enumerate(res.measure_confidence) if c < MEASURE_LOW_CONFIDENCE]
    assert unsure == expected and set(range(10, 12)) <= set(unsure)  # the silent stretch, at least
    w.grab().save(str(out_dir / "timeline-unsure.png"))
    # a tempo file beside the song pins the measures: nothing is unsure any more
    (tmp_path / "song.tempo.toml").write_text('[[section]]\nbpm = 110\nmeter = "3/4"\nmeasures = 24\n')
    view.rebuild()
    assert view.unsure_measures == []


def test_what_the_songs_analysis_warned_leads_the_warnings_tab(qtbot, tmp_path, out_dir):
    """A click drowned in noise: the analysis is unsure of the meter and of where the measures fall. The
    interface says so where the plan's warnings are, not only on a console nobody sees; pinned, it is gone."""
    import numpy as np

    from rehearse.gui.window import settle

    tm = TempoMap.constant(120, (4, 4), 16)
    y = click_audio(click_track(tm), SR)
    y = y + 0.3 * float(np.max(np.abs(y))) * np.random.default_rng(0).standard_normal(len(y)).astype(np.float32)
    song = tmp_path / "song.wav"
    song.write_bytes(wav_bytes(y, SR))
    res = analyse_file(song)
    assert any("unsure where the measures fall" in w for w in res.warnings)
    w = window_on(qtbot, res.tempo_map, tmp_path)
    settle(w)
    items = [w.warnings.item(i).text() for i in range(w.warnings.count())]
    assert items[:len(res.warnings)] == [f"song  {text}" for text in res.warnings]
    assert w.tabs.tabText(3) == f"Warnings ({len(items)})"
    w.set_mode("steps")  # where steps are sequenced the song's warnings still show
    assert w.tabs.isTabVisible(3)
    w.tabs.setCurrentIndex(3)
    w.grab().save(str(out_dir / "warnings-song.png"))
    (tmp_path / "song.tempo.toml").write_text('[[section]]\nbpm = 120\nmeter = "4/4"\nmeasures = 16\n')
    w.editor.plan_changed.emit()
    assert not any(w.warnings.item(i).text().startswith("song  ") for i in range(w.warnings.count()))
    assert not w.tabs.isTabVisible(3)  # in the steps mode, with nothing the song warned of
