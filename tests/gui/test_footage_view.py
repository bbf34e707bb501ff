"""Steps mode: a clip's reference video plays beside its figure, in sync while looping and while scrubbing."""

from __future__ import annotations

import shutil

import pytest

from rehearse.drivers.sim_stream_camera import number_card, read_number
from rehearse.footage import FootageWriter, read_footage
from rehearse.library import StepLibrary

pytestmark = pytest.mark.timeout(120)


@pytest.fixture
def filmed_library(demo_files, tmp_path):
    """A copy of the demo library whose first clip has 30 fps video: frame n shows the number n."""
    lib_dir = tmp_path / "steps"
    shutil.copytree(demo_files[1], lib_dir)
    with StepLibrary.open(lib_dir) as lib:
        clip = lib.clips()[0]
        seconds = clip.frames * clip.frame_time
        writer = FootageWriter(tmp_path / "take.footage", 30.0, (192, 96))
        for n in range(int(seconds * 30) + 1):
            writer.write(number_card(n), n / 30)
        writer.close()
        lib.add_footage(clip.id, read_footage(tmp_path / "take.footage"), 0.0)
    return lib_dir, clip


def steps_window(qtbot, show_copy, lib_dir):
    """The main window on ``lib_dir``, shown at 1500x920 and in steps mode, warnings silenced."""
    from rehearse.gui.window import MainWindow

    w = MainWindow(show_copy, lib_dir)
    w.warn = lambda text: None
    w.resize(1500, 920)
    qtbot.addWidget(w)
    w.show()
    qtbot.waitExposed(w)
    w.set_mode("steps")
    return w


def test_the_video_follows_the_figure_and_the_slider_scrubs_both(qtbot, show_copy, filmed_library, out_dir) -> None:
    lib_dir, clip = filmed_library
    w = steps_window(qtbot, show_copy, lib_dir)
    pane = w.clip_footage
    w.steps_panel.tree.setCurrentItem(w.steps_panel.item_for(clip.id))  # the user picks the clip
    assert pane.video.isVisible() and pane.footage is not None
    qtbot.waitUntil(lambda: w.clip_view.frame > 10, timeout=10_000)  # looping: the video keeps up
    w.clip_view.play(False)
    k = w.clip_view.frame
    assert pane.slider.value() == k and read_number(pane.image) == int(k * clip.frame_time * 30 + 1e-6)
    pane.slider.setValue(200)  # the user drags the slider: the loop stops, the figure and the video go there
    assert not w.clip_view.timer.isActive() and w.clip_view.frame == 200
    assert read_number(pane.image) == int(200 * clip.frame_time * 30 + 1e-6)
    qtbot.wait(50)
    w.grab().save(str(out_dir / "steps-mode-with-video.png"))
    other = next(c for c in w.library.clips() if c.id != clip.id)  # a clip without video hides the pane
    w.show_clip(other.id)
    assert not pane.video.isVisible() and pane.footage is None
    w.editor.undo.setClean()
    w.editor.discard_autosave()


def test_a_video_only_clip_is_listed_under_its_step_and_its_video_scrubs(qtbot, show_copy, demo_files, tmp_path,
                                                                        out_dir) -> None:
    """Takes filmed without the suit: listed under their step as video only, shown without a figure, scrubbed."""
    from rehearse.library.footage import import_video_take
    from rehearse.music.timeline import TempoMap

    lib_dir = tmp_path / "steps"
    shutil.copytree(demo_files[1], lib_dir)
    tm = TempoMap.constant(120, measures=2)  # 2 s measures
    writer = FootageWriter(tmp_path / "filmed.footage", 30.0, (192, 96), clock="song")
    for n in range(120):
        writer.write(number_card(n), n / 30)
    writer.close()
    with StepLibrary.open(lib_dir) as lib, read_footage(tmp_path / "filmed.footage") as footage:
        import_video_take(lib, footage, tm, "filmed", [(1, 1), (2, 2)], [{"step": "salsa basic"}, {"step": "cross"}])
    w = steps_window(qtbot, show_copy, lib_dir)
    panel = w.steps_panel
    assert "2 video only (not synthesizable)" in panel.source.text()
    item = panel.item_for("filmed.m002")
    assert item.parent().text(0) == "video only (not synthesizable)" and item.parent().parent().text(0) == "cross"
    assert panel.item_for("cross").text(1) == "0"  # no motion clip of it: nothing to synthesize from
    panel.tree.setCurrentItem(panel.item_for("filmed.m001"))
    pane = w.clip_footage
    assert pane.video.isVisible() and pane.footage is not None and w.clip_view.figures == []
    assert "video only, not synthesizable" in w.statusBar().currentMessage()
    pane.slider.setValue(45)  # the user scrubs: frame 45 of the clip's 60 (its measure, 2 s at 30 fps)
    assert read_number(pane.image) == 45
    qtbot.wait(50)
    w.grab().save(str(out_dir / "steps-mode-video-only.png"))
    w.editor.undo.setClean()
    w.editor.discard_autosave()
