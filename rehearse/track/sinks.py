"""What watches a tracked video frame by frame (:data:`~rehearse.track.pipeline.FrameSink`): the annotated
video (``--annotate``), PosiStageNet for lighting and media servers (``--psn``), and the live per-measure
comparison with the plan (``--live``, lighting late dancers' spike marks).

Positions in stage metres (x to stage left, y upstage), times in seconds of the video's clock; show time is
video time + an offset in seconds.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

from rehearse.drivers.camera import Frame
from rehearse.drivers.floor import SpikeMarks, encode_clear, encode_target
from rehearse.drivers.psn import PsnSender, Tracker
from rehearse.drivers.sim import SimSpikeMarks

from ..show.document import Show
from ..show.plan import StoredPlan
from ..stage.plan import sample
from .annotate import Annotator
from .calibration import FloorCalibration
from .live import LiveComparer
from .pipeline import FrameSink, PlanAt, TrackError
from .tracking import TrackPoint

log = logging.getLogger(__name__)

PSN_GROUP, PSN_PORT = "236.10.10.10", 56565
PLANNED_ID = 500  # PSN tracker id of dancer i's planned position: 500 + i (tracked: i)
DEFAULT_STAGE_M = (12.0, 8.0)  # the grid drawn without a show: 12 × 8 m


def plan_sampler(plan: StoredPlan) -> PlanAt:
    """``t -> positions (n, 2) m`` of a show's stored ``plan`` (names markerless tracks, planned PSN trackers)."""
    _, times, pos, fac = plan.samples()
    # stage.plan.sample works on the two samples around t (synthetic.sample_plan unwraps the whole facing
    # track on every call: ≈ 8 ms a frame for 20 dancers over 3 minutes, on the live --psn path)
    return lambda t: sample(times, pos, fac, t)[0][0]


class AnnotateSink:
    """``--annotate``: the frames with tracks, ids and the grid of a ``width`` × ``depth`` m stage to MP4."""

    def __init__(self, path: str, width: float, depth: float) -> None:
        self.path, self.size = path, (width, depth)
        self.annotator: Annotator | None = None

    def open(self, calibration: FloorCalibration, fps: float) -> None:
        try:
            self.annotator = Annotator(self.path, calibration, fps, *self.size)
        except OSError as exc:
            raise TrackError(str(exc)) from None

    def __call__(self, frame: Frame, points: list[TrackPoint]) -> None:
        if self.annotator is None:
            raise TrackError(f"{self.path}: the annotated video was not opened before the first frame")
        self.annotator.write(frame.image, points)

    def close(self) -> None:
        if self.annotator is not None:
            self.annotator.close()


class PsnSink:
    """``--psn``: each frame's tracked positions (tracker i = dancer i, else 1000 + order of appearance) and,
    with a plan, the planned ones (tracker 500 + i) as PosiStageNet; x, y = stage metres, z = 0; status =
    the track's confidence."""

    def __init__(self, target: str, interface: str | None, names: list[str] | None, plan_at: PlanAt | None,
                 offset_s: float) -> None:
        """``target`` ``GROUP:PORT``; ``plan_at``: :func:`plan_sampler` of the show's plan, or None (no planned
        trackers); ``offset_s``: show time (s) at the video's time 0."""
        group, _, port = target.rpartition(":")
        try:
            self.sender = PsnSender("rehearse track", group or PSN_GROUP, int(port), interface)
        except (ValueError, OSError) as exc:
            raise TrackError(f"--psn {target}: expected GROUP:PORT that can be sent to ({exc})") from None
        self.ids = {n: i for i, n in enumerate(names or [])}
        self.names = {i: n for n, i in self.ids.items()}
        self.plan_at = plan_at
        if self.plan_at is not None:
            self.names |= {PLANNED_ID + i: f"{n} (plan)" for n, i in self.ids.items()}
        self.offset_s = offset_s

    def _id(self, name: str) -> int:
        if name not in self.ids:
            self.ids[name] = 1000 + sum(1 for v in self.ids.values() if v >= 1000)
            self.names[self.ids[name]] = name
        return self.ids[name]

    def __call__(self, frame: Frame, points: list[TrackPoint]) -> None:
        out = [Tracker(self._id(p.id), pos=(p.x, p.y, 0.0), status=p.confidence) for p in points]
        if self.plan_at is not None:
            planned = self.plan_at(frame.time_s + self.offset_s)
            out += [Tracker(PLANNED_ID + i, pos=(float(x), float(y), 0.0), status=1.0)
                    for i, (x, y) in enumerate(planned)]
        try:
            self.sender.send(out, int(round(frame.time_s * 1e6)), self.names)
        except OSError as exc:
            raise TrackError(f"--psn: cannot send: {exc}") from None

    def close(self) -> None:
        self.sender.close()


class LiveSink:
    """``--live``: prints each measure's deltas (and late arrivals) on stdout as the video plays."""

    def __init__(self, show: Show, show_path: str, offset_s: float, tolerance_m: float,
                 marks: str | None = None) -> None:
        """``show``: the loaded show read from ``show_path``; ``marks``: the spike-mark floor's serial port, or
        ``sim`` (None: no floor)."""
        if show.plan is None or not show.plan.measures:
            raise TrackError(f"{show_path}: no plan stored; run `rehearse plan {show_path} --write` first")
        self.live = LiveComparer(show.plan, offset_s, tolerance_m)
        self.colours = {d.id: d.colour for d in show.dancers}
        self.marks: SpikeMarks | SimSpikeMarks | None = None
        if marks:
            self.marks = SimSpikeMarks() if marks == "sim" else SpikeMarks(marks)
            self.marks.start()

    def __call__(self, frame: Frame, points: list[TrackPoint]) -> None:
        for line in self.live.update(frame.time_s, points):
            print(line, flush=True)
        if self.marks is not None and self.live.corrections:
            lines = [encode_target(d, xy[0], xy[1], self.colours.get(d, "#ffffff")) if op == "show" and xy
                     else encode_clear(d) for op, d, xy in self.live.corrections]
            if not self.marks.send_lines(lines):  # a lost device is retried with the next correction
                log.warning(f"spike marks: {self.marks.health.state}: {self.marks.health.detail}")
        self.live.corrections.clear()  # sent, or nowhere to send them

    def close(self) -> None:
        if self.marks is not None:
            self.marks.close()


@dataclass(frozen=True)
class Watchers:
    """Which sinks a tracking run feeds: ``annotate`` (the MP4 path), ``psn`` (``GROUP:PORT``) on
    ``psn_interface``, ``live`` against the plan of the show read from ``show_path`` (``marks``: the
    spike-mark floor); ``offset_s`` is show time (s) at the video's time 0, ``tolerance_m`` the live
    on-the-mark distance."""

    annotate: str | None = None
    psn: str | None = None
    psn_interface: str | None = None
    live: bool = False
    show_path: str | None = None
    marks: str | None = None
    offset_s: float = 0.0
    tolerance_m: float = 0.3


def open_sinks(watch: Watchers, show: Show | None, names: list[str] | None, plan_at: PlanAt | None) -> list[FrameSink]:
    """The sinks ``watch`` asks for, in the order they see each frame: annotate, PSN, live."""
    sinks: list[FrameSink] = []
    if watch.annotate:
        stage = (show.stage.width, show.stage.depth) if show is not None else DEFAULT_STAGE_M
        sinks.append(AnnotateSink(watch.annotate, *stage))
    if watch.psn:
        sinks.append(PsnSink(watch.psn, watch.psn_interface, names, plan_at, watch.offset_s))
    if watch.live:
        if show is None:
            raise TrackError("track: --live compares with the plan: give --show SHOW.json")
        sinks.append(LiveSink(show, watch.show_path or "", watch.offset_s, watch.tolerance_m, watch.marks))
    return sinks

