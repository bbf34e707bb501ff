"""rehearse.track.sinks: which watchers a tracking run feeds, and what they refuse before the first frame."""

from __future__ import annotations

import pytest

from rehearse.music.timeline import TempoMap
from rehearse.show.document import new_show
from rehearse.track.pipeline import TrackError
from rehearse.track.sinks import AnnotateSink, LiveSink, Watchers, open_sinks


def test_the_annotated_video_gets_the_shows_stage_grid_or_twelve_by_eight() -> None:
    show = new_show(TempoMap.constant(120, (4, 4), 4), dancers=2)
    [sink] = open_sinks(Watchers(annotate="out.mp4"), show, ["d1", "d2"], None)
    assert isinstance(sink, AnnotateSink) and sink.size == (show.stage.width, show.stage.depth)
    [bare] = open_sinks(Watchers(annotate="out.mp4"), None, None, None)
    assert bare.size == (12.0, 8.0)
    assert open_sinks(Watchers(), show, None, None) == []  # nothing asked: nothing watches


def test_live_needs_a_show_with_a_stored_plan() -> None:
    show = new_show(TempoMap.constant(120, (4, 4), 4), dancers=2)  # new: no plan yet
    with pytest.raises(TrackError, match="no plan stored; run `rehearse plan show.json --write` first"):
        LiveSink(show, "show.json", 0.0, 0.3)
    with pytest.raises(TrackError, match="give --show SHOW.json"):
        open_sinks(Watchers(live=True), None, None, None)
