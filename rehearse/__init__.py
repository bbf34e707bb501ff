"""rehearse: make dance shows on the music's measures.

The names a script or a notebook needs, in one place:

    import rehearse

    song = rehearse.TempoMap.constant(120, meter=(4, 4), measures=32)   # or rehearse.load_song_map("song.mid")
    show = rehearse.new_show(song, dancers=8)                           # or rehearse.load_show("show.json")
    take = rehearse.read_bvh("take.bvh")

- the song: :class:`TempoMap` (seconds <-> MIDI ticks <-> beats <-> (measure, beat)),
  :func:`read_tempo_map` (a MIDI file), :func:`load_song_map` (MIDI, tempo file or recording);
- motion capture: :class:`Skeleton`, :class:`Motion`, :func:`read_bvh`, :func:`write_bvh`,
  :func:`forward_kinematics`;
- steps: :class:`StepLibrary` (whole-measure clips, annotated) and its :class:`Clip`;
- the show document: :class:`Show`, :func:`new_show`, :func:`load_show`, :func:`save_show`;
- group motion: :func:`plan` (where every dancer is, sampled in time) giving a :class:`Plan`,
  and :func:`plan_json` (its JSON, which a show stores typed: ``rehearse.stage.plan.stored_plan``);
- synthesis: :func:`synthesize` every dancer's motion from the steps, the library and the plan,
  giving a :class:`Synthesis`;
- the cue list: a show's ``cues`` are :class:`Cue` objects (document order), ``show.cue_list`` the
  :class:`CueList` in number order; :func:`parse_cues` reads cue JSON into one;
- :class:`RehearseError`: the base of every error rehearse raises for bad input.

Units everywhere: metres, seconds, degrees; measures and beats are 1-based.  The stage
origin is centre stage on the front edge, x to stage left, y upstage; a facing of 0 degrees
looks at the audience, 90 to stage left.

Nothing is imported until first used (``import rehearse`` loads no numpy), so the
subpackages (:mod:`rehearse.music`, :mod:`rehearse.motion`, :mod:`rehearse.library`,
:mod:`rehearse.show`, :mod:`rehearse.stage`, :mod:`rehearse.synth`, :mod:`rehearse.cues`,
:mod:`rehearse.record`, :mod:`rehearse.track`) hold the rest of the public API.
"""

from __future__ import annotations

from ._lazy import lazy_exports

__version__ = "0.1.0"

# public name -> the module that holds it (":name" when the public name is an alias)
_EXPORTS = {
    "TempoMap": ".music.timeline",
    "read_tempo_map": ".music.midifile",
    "load_song_map": ".music.song",
    "Skeleton": ".motion.skeleton",
    "Motion": ".motion.skeleton",
    "read_bvh": ".motion.bvh",
    "write_bvh": ".motion.bvh",
    "forward_kinematics": ".motion.kinematics",
    "StepLibrary": ".library.steps",
    "Clip": ".library.steps",
    "Show": ".show.document",
    "new_show": ".show.document",
    "load_show": ".show.document",
    "save_show": ".show.document",
    "plan": ".stage.plan:evaluate",
    "Plan": ".stage.plan",
    "plan_json": ".stage.plan",
    "synthesize": ".synth.synthesis",
    "Synthesis": ".synth.synthesis",
    "CueList": ".show.cues",
    "Cue": ".show.cues",
    "parse_cues": ".show.cues",
    "RehearseError": ".errors",
}

TYPE_CHECKING = False  # type checkers read it as True; importing typing would cost ~6 ms
if TYPE_CHECKING:
    from .errors import RehearseError
    from .library.steps import Clip, StepLibrary
    from .motion.bvh import read_bvh, write_bvh
    from .motion.kinematics import forward_kinematics
    from .motion.skeleton import Motion, Skeleton
    from .music.midifile import read_tempo_map
    from .music.song import load_song_map
    from .music.timeline import TempoMap
    from .show.cues import Cue, CueList, parse_cues
    from .show.document import Show, load_show, new_show, save_show
    from .stage.plan import Plan, plan_json
    from .stage.plan import evaluate as plan
    from .synth.synthesis import Synthesis, synthesize

__all__ = [
    "TempoMap", "read_tempo_map", "load_song_map", "Skeleton", "Motion", "read_bvh", "write_bvh",
    "forward_kinematics", "StepLibrary", "Clip", "Show", "new_show", "load_show", "save_show", "plan", "Plan",
    "plan_json", "synthesize", "Synthesis", "CueList", "Cue", "parse_cues", "RehearseError",
]

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
