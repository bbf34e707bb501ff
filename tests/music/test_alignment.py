"""Aligning a recording with its MIDI file (rehearse/music/alignment.py, `rehearse align`).

The recording is a fluidsynth rendering of an expressive MIDI file (440 tempo changes);
the MIDI given to the aligner is the same notes at one flat tempo, 33 % slower. The
alignment must put the expressive measures back on the recording.
"""

from __future__ import annotations

import mido
import numpy as np
import pytest

from rehearse.cli import main
from rehearse.music.alignment import AlignmentError, align, midi_chroma
from rehearse.music.midifile import read_tempo_map
from rehearse.music.song import load_song_map, tempo_file_for
from rehearse.render.sound import render_midi_to_wav
from tests.conftest import BUNDLED, require_program

PIECE = "pianomidi_debussy_childrens_corner_4_timesig_changes.mid"


@pytest.fixture(scope="module")
def pair(shared_data, tmp_path_factory):
    """(recording of the expressive MIDI, the same notes at a flat 90 bpm, the expressive map)."""
    require_program("fluidsynth")
    d = tmp_path_factory.mktemp("align")
    src = shared_data / "midi" / PIECE
    wav = render_midi_to_wav(src, d / "song.wav")
    flat = mido.MidiFile(str(src))
    for track in flat.tracks:
        for i, msg in enumerate(track):
            if msg.type == "set_tempo":
                track[i] = msg.copy(tempo=666_667)
    flat.save(str(d / "song.mid"))
    return wav, d / "song.mid", read_tempo_map(src)


@pytest.mark.shared_data
def test_alignment_puts_the_expressive_measures_on_the_recording(pair):
    wav, flat, truth = pair
    res = align(wav, flat)
    m = np.arange(1, truth.measure_count)
    err = np.abs(np.asarray(res.tempo_map.measure_start_s(m)) - np.asarray(truth.measure_start_s(m)))
    unaligned = np.abs(np.asarray(read_tempo_map(flat).measure_start_s(m)) - np.asarray(truth.measure_start_s(m)))
    assert np.mean(err < 0.07) >= 0.75 and np.median(err) < 0.04  # measured: 82 % within 70 ms, median 22 ms
    assert np.median(unaligned) > 5.0  # the flat MIDI alone is seconds off
    assert [mt.text for mt in res.tempo_map.meters] == [mt.text for mt in truth.meters]  # 4/4 2/4 4/4 2/4 4/4
    assert res.cost < 0.3


@pytest.mark.shared_data
def test_rehearse_align_writes_the_tempo_file_every_command_reads(pair, tmp_path, capsys):
    wav, flat, truth = pair
    song = tmp_path / "song.wav"
    song.write_bytes(wav.read_bytes())
    assert main(["align", str(song), str(flat)]) == 0
    assert "wrote" in capsys.readouterr().err
    tm = load_song_map(song)
    assert tempo_file_for(song).exists() and tm.measure_count == truth.measure_count
    assert abs(float(tm.measure_start_s(60)) - float(truth.measure_start_s(60))) < 0.1  # measures 37-44 are the weak spot


def test_drums_alone_cannot_be_aligned_and_arguments_are_checked(tmp_path, capsys):
    with pytest.raises(AlignmentError, match="no pitched notes"):
        midi_chroma(BUNDLED / "midi" / "gmd_drummer1_funk-groove1_138_beat_4-4.mid")
    assert main(["align", str(BUNDLED / "midi" / "gmd_drummer1_funk-groove1_138_beat_4-4.mid"), "x.mid"]) == 2
    assert "first argument is the recording" in capsys.readouterr().err
