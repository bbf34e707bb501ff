"""Pictures and video of a show: the core computes, this package draws and encodes.

Every module here does I/O (matplotlib pages, PNG and PDF files, MP4 video through OpenCV);
the packages below it (``show``, ``music``, ``stage``, ``synth``) hand it plain arrays and
dataclasses.  Every name loads on first use (``rehearse --help`` never imports matplotlib or cv2):

* :func:`render` (storyboard: section pages, spike sheets, running order; PDF and PNG),
  :func:`write_video` (the plan seen from above, MP4) and :func:`write_group_motion_outputs`
  (both, after planning and storing the plan);
* :func:`render_preview` (the synthesized dancers seen from the house, MP4) with
  :func:`house_camera`, and :func:`demo_preview`;
* :func:`render_change_sheets` (what changed for each dancer and for the stage manager);
* :func:`plot_timeline` (a song's measures, tempo and markers, PNG);
* :func:`render_midi_to_wav`, :func:`recording_for` (a song's recording: fluidsynth for MIDI) and
  :func:`mux_audio` (the recording under a video, ffmpeg).
"""

from __future__ import annotations

from .._lazy import lazy_exports

_EXPORTS = {
    **dict.fromkeys(("render", "spike_sheet", "running_order", "section_page"), ".storyboard"),
    **dict.fromkeys(("write_video",), ".plan_video"),
    **dict.fromkeys(("write_group_motion_outputs",), ".group_motion"),
    **dict.fromkeys(("render_preview", "house_camera", "Camera", "PreviewError", "demo_preview"), ".preview"),
    **dict.fromkeys(("render_change_sheets", "changes"), ".changesheets"),
    **dict.fromkeys(("plot_timeline",), ".timeline_plot"),
    **dict.fromkeys(("render_midi_to_wav", "recording_for", "mux_audio"), ".sound"),
}

TYPE_CHECKING = False  # type checkers read it as True; importing typing would cost ~6 ms
if TYPE_CHECKING:
    from .changesheets import changes, render_change_sheets
    from .group_motion import write_group_motion_outputs
    from .plan_video import write_video
    from .preview import Camera, PreviewError, demo_preview, house_camera, render_preview
    from .sound import mux_audio, recording_for, render_midi_to_wav
    from .storyboard import render, running_order, section_page, spike_sheet
    from .timeline_plot import plot_timeline

__all__ = [
    "render", "spike_sheet", "running_order", "section_page", "write_video", "write_group_motion_outputs",
    "render_preview", "house_camera", "Camera", "PreviewError", "demo_preview", "render_change_sheets", "changes",
    "plot_timeline", "render_midi_to_wav", "recording_for", "mux_audio",
]

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
