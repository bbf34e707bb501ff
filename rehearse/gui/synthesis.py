"""The synthesis panel: run ``rehearse synth`` as a child process, list what to record, preview the dancers.

The panel saves the show (synthesis reads the file), runs
``rehearse synth SHOW.json --library DIR --out DIR --seed N --feedback DIR/feedback.md``
with :class:`QProcess` so the window stays live, shows its stderr progress, and
when it ends lists the feedback (what the dancers should record) and loads the
BVH written for each dancer as stick figures that follow the music position.
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

from PySide6.QtCore import QProcess, Signal
from PySide6.QtWidgets import (
    QHBoxLayout,
    QLabel,
    QListWidget,
    QPlainTextEdit,
    QProgressBar,
    QPushButton,
    QSpinBox,
    QVBoxLayout,
    QWidget,
)

from ..errors import RehearseError
from ..motion.bvh import read_bvh
from .editing import ShowEditor
from .figure import FigureView, stage_figure

LIFT = 0.3  # upstage is drawn this much higher per metre of depth (a view from the house, above the floor)
_PROGRESS = (re.compile(r"(\d+)\s*/\s*(\d+)"), re.compile(r"(\d+(?:\.\d+)?)\s*%"))


def progress_of(line: str) -> float | None:
    """A fraction 0..1 from a progress line ("dancer 3/8 ...", "... 40%"), or None."""
    m = _PROGRESS[1].search(line)
    if m:
        return min(1.0, float(m.group(1)) / 100.0)
    m = _PROGRESS[0].search(line)
    if m and int(m.group(2)) > 0:
        return min(1.0, int(m.group(1)) / int(m.group(2)))
    return None


def feedback_lines(report: object, feedback_md: str = "") -> list[str]:
    """What to record, each line once, in order: every ``suggestions`` entry of the synth report's
    ``feedback`` list (:meth:`rehearse.synth.synthesis.DancerFeedback.to_json`) as "dancer: suggestion";
    without a report, the ``- [ ]`` lines of the ``--feedback`` Markdown (which repeats the same suggestions)."""
    out: list[str] = []
    items = report.get("feedback") if isinstance(report, dict) else None
    for f in items if isinstance(items, list) else []:
        if isinstance(f, dict) and isinstance(f.get("suggestions"), list):
            who = str(f.get("dancer") or "")
            out.extend(f"{who}: {s}" if who else s for s in f["suggestions"] if isinstance(s, str))
    if not out:
        out = [s[5:].strip() for s in map(str.strip, feedback_md.splitlines()) if s.startswith("- [ ]")]
    return list(dict.fromkeys(out))


def _report_scale(report: object) -> float | None:
    """Metres per file unit of the library the dancers were synthesized from, as the synth report records it
    (None: guess per motion)."""
    lib = report.get("library") if isinstance(report, dict) else None
    scale = lib.get("metres_per_unit") if isinstance(lib, dict) else None
    return float(scale) if isinstance(scale, int | float) and scale > 0 else None


class SynthPanel(QWidget):
    """Run synthesis; feedback list; preview of the synthesized dancers in step with the music position."""

    finished = Signal(bool)

    def __init__(self, editor: ShowEditor, library_dir=None) -> None:
        super().__init__()
        self.editor = editor
        self.library_dir: Path | None = Path(library_dir) if library_dir else None
        self.out_dir: Path | None = None
        self.process: QProcess | None = None
        self.status = QLabel()
        self.status.setWordWrap(True)
        self.run_btn = QPushButton("Synthesize")
        self.run_btn.clicked.connect(self.run)
        self.seed = QSpinBox()
        self.seed.setRange(0, 1_000_000)
        self.seed.setPrefix("seed ")
        self.bar = QProgressBar()
        self.bar.setRange(0, 100)
        self.log = QPlainTextEdit()
        self.log.setReadOnly(True)
        self.log.setMaximumBlockCount(500)
        self.log.setMaximumHeight(90)
        self.feedback = QListWidget()
        self.feedback.setToolTip("what the dancers should record so the show can be danced from the library")
        self.preview = FigureView(title="synthesized dancers (seen from the audience)")
        self.preview.setMinimumHeight(180)
        top = QHBoxLayout()
        top.addWidget(self.run_btn)
        top.addWidget(self.seed)
        lay = QVBoxLayout(self)
        lay.addWidget(self.status)
        lay.addLayout(top)
        lay.addWidget(self.bar)
        lay.addWidget(self.log)
        lay.addWidget(QLabel("To record:"))
        lay.addWidget(self.feedback, 1)
        lay.addWidget(self.preview, 2)
        self.update_status()

    def set_library(self, path) -> None:
        self.library_dir = Path(path) if path else None
        self.update_status()

    def update_status(self) -> None:
        if self.library_dir is None:
            self.status.setText("Open a step library to synthesize (File > Open Step Library…).")
            self.run_btn.setEnabled(False)
            return
        self.status.setText(f"library {self.library_dir}")
        self.run_btn.setEnabled(self.process is None)

    def command(self) -> list[str]:
        """The argument list of ``rehearse synth`` for the saved show."""
        show = self.editor.path
        if show is None:
            raise RehearseError("save the show first: synthesis reads it from its file")
        self.out_dir = show.with_name(show.stem + "-synth")
        return ["-m", "rehearse", "synth", str(show), "--library", str(self.library_dir), "--out",
                str(self.out_dir), "--seed", str(self.seed.value()), "--feedback", str(self.out_dir / "feedback.md")]

    def run(self) -> bool:
        """Save the show and start synthesis (False when it cannot start)."""
        if self.library_dir is None or self.process is not None:
            return False
        if self.editor.path is None:
            self.editor.message.emit("save the show first: synthesis reads it from its file")
            return False
        self.editor.save()
        self.feedback.clear()
        self.log.clear()
        self.bar.setValue(0)
        p = QProcess(self)
        p.setProgram(sys.executable)
        p.setArguments(self.command())
        p.readyReadStandardError.connect(self._stderr)
        p.readyReadStandardOutput.connect(lambda: self.log.appendPlainText(
            bytes(p.readAllStandardOutput().data()).decode(errors="replace").rstrip()))
        p.finished.connect(self._done)
        self.process = p
        self.run_btn.setEnabled(False)
        self.status.setText("synthesizing…")
        p.start()
        return True

    def _stderr(self) -> None:
        if self.process is None:
            return
        text = bytes(self.process.readAllStandardError().data()).decode(errors="replace")
        for line in text.splitlines():
            if line.strip():
                self.log.appendPlainText(line)
                frac = progress_of(line)
                if frac is not None:
                    self.bar.setValue(int(round(frac * 100)))

    def _done(self, code: int, _status=None) -> None:
        self.process = None
        ok = code == 0
        self.bar.setValue(100 if ok else self.bar.value())
        n = self.load_results(self.out_dir)
        if ok:
            self.status.setText(f"synthesis done: {n} dancers; press Space to watch them with the plan")
        elif code == 1:  # some dancers cannot be danced exactly: the list says what to record
            self.status.setText(f"{n} dancers synthesized; the others need new recordings (see the list)")
        else:
            self.status.setText(f"synthesis failed (exit {code}); see the log")
        self.run_btn.setEnabled(True)
        self.finished.emit(ok)

    def load_results(self, out_dir) -> int:
        """Feedback list and preview from a synthesis folder; returns the number of dancers loaded."""
        if out_dir is None or not Path(out_dir).is_dir():
            return 0
        out = Path(out_dir)
        report: object = {}
        if (out / "synth-report.json").is_file():
            try:
                report = json.loads((out / "synth-report.json").read_text(encoding="utf-8"))
            except (OSError, ValueError) as exc:
                self.log.appendPlainText(f"synth-report.json: {exc}")
        md = (out / "feedback.md").read_text(encoding="utf-8") if (out / "feedback.md").is_file() else ""
        self.feedback.clear()
        lines = feedback_lines(report, md)
        self.feedback.addItems(lines or ["nothing to record: every step can be danced from the library"])
        colours = {d.id: d.colour for d in self.editor.show.dancers}
        scale = _report_scale(report)
        figures = []
        for path in sorted(out.glob("*.bvh")):
            try:
                figures.append(stage_figure(read_bvh(path), colours.get(path.stem, "#555555"), path.stem, scale,
                                            lift=LIFT))
            except RehearseError as exc:
                self.log.appendPlainText(str(exc))
        st = self.editor.show.stage
        self.preview.set_stage(st.width, st.depth, LIFT)
        self.preview.set_figures(figures, centre=False)
        return len(figures)

    def set_time(self, seconds: float) -> None:
        """Follow the music position (synthesized frame 0 is the downbeat of measure 1)."""
        start = float(self.editor.show.music.tempo_map.measure_start_s(1))
        self.preview.set_time(max(0.0, seconds - start))
