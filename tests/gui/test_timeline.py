"""The authoring timeline (rehearse/gui/timeline.py): measures a recording's analysis is unsure of are shown."""

from __future__ import annotations

from rehearse.music.beats import MEASURE_LOW_CONFIDENCE, analyse_file
from rehearse.music.click import click_audio, click_track, wav_bytes
from rehearse.music.timeline import TempoMap
from rehearse.show.document import new_show, save_show

SR = 22_050


def test_measures_the_analysis_is_unsure_of_get_a_band_in_the_header(qtbot, tmp_path, out_dir):
    from rehearse.gui.window import MainWindow

    tm = TempoMap.constant(110, (3, 4), 24)
    y = click_audio(click_track(tm), SR)
    a, b = (int(float(tm.measure_start_s(m)) * SR) for m in (9, 13))
    y[a:b] = 0.0  # measures 9-12 fall silent: nothing there says where their beats are
    song = tmp_path / "song.wav"
    song.write_bytes(wav_bytes(y, SR))
    res = analyse_file(song)
    show = new_show(res.tempo_map, 2, "unsure", song_path="song.wav")
    save_show(show, tmp_path / "show.json")
    w = MainWindow(tmp_path / "show.json")
    w.ask = lambda question: True
    w.warn = lambda text: None
    w.resize(1200, 700)
    qtbot.addWidget(w)
    w.show()
    qtbot.waitExposed(w)
    view = w.timeline
    unsure = [m for m, _ in view.unsure_measures]
    expected = [i + 1 for i, c in enumerate(res.measure_confidence) if c < MEASURE_LOW_CONFIDENCE]
    assert unsure == expected and set(range(10, 12)) <= set(unsure)  # the silent stretch, at least
    w.grab().save(str(out_dir / "timeline-unsure.png"))
    # a tempo file beside the song pins the measures: nothing is unsure any more
    (tmp_path / "song.tempo.toml").write_text('[[section]]\nbpm = 110\nmeter = "3/4"\nmeasures = 24\n')
    view.rebuild()
    assert view.unsure_measures == []
