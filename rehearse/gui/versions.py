"""The File menu's show versions: what changed since an earlier version (with the dancers' sheets) and
the show re-fitted to another stage, as `rehearse show diff` and `rehearse show refit` do on the CLI.

Both work on the show being edited.  The comparison opens a window of the changes, per dancer and
measure, with a button that writes the "what changed for me" sheets (PDF and PNG) into a folder; the
refit writes the re-fitted show to a new file, opens it, and shows what could not be kept.
"""

from __future__ import annotations

from pathlib import Path

from PySide6.QtWidgets import QDialog, QFileDialog, QHBoxLayout, QLabel, QPlainTextEdit, QPushButton, QVBoxLayout

from ..render.changesheets import changes, render_change_sheets
from ..show.document import Show, load_show, save_show
from ..show.versions import ShowDiff
from ..stage.refit import RefitReport, refit
from ..stage.venue import Venue, load_venue, venue_from_size


class ReportDialog(QDialog):
    """A read-only page of lines (a diff, a refit report), with an optional action button beside Close."""

    def __init__(self, parent, title: str, heading: str, lines: list[str]) -> None:
        super().__init__(parent)
        self.setWindowTitle(title)
        self.resize(820, 560)
        lay = QVBoxLayout(self)
        self.heading = QLabel(heading)
        self.heading.setWordWrap(True)
        lay.addWidget(self.heading)
        self.text = QPlainTextEdit("\n".join(lines))
        self.text.setReadOnly(True)
        lay.addWidget(self.text, 1)
        self.buttons = QHBoxLayout()
        self.buttons.addStretch(1)
        close = QPushButton("Close")
        close.clicked.connect(self.accept)
        self.buttons.addWidget(close)
        lay.addLayout(self.buttons)

    def add_button(self, text: str, slot) -> QPushButton:
        b = QPushButton(text)
        b.clicked.connect(slot)
        self.buttons.insertWidget(self.buttons.count() - 1, b)
        return b


class ChangesDialog(ReportDialog):
    """What changed from ``old`` to ``new``, per dancer and measure; "Write Sheets…" writes the pages."""

    def __init__(self, parent, diff: ShowDiff, old: Show, new: Show, titles: tuple[str, str]) -> None:
        n = sum(1 for d in diff.dancers.values() if d.changed)
        heading = (f"{titles[0]} → {titles[1]}: no change" if diff.empty else
                   f"{titles[0]} → {titles[1]}: changes for {n} of {len(diff.dancers)} dancers")
        super().__init__(parent, "What changed", heading, diff.lines())
        self.diff, self.old, self.new, self.titles, self._heading = diff, old, new, titles, heading
        self.add_button("Write Sheets…", self._sheets_dialog)

    def write_sheets(self, folder: str | Path, dancers: list[str] | None = None) -> list[Path]:
        """The stage manager's page and one per dancer (or only ``dancers``'), PDF and PNG, into ``folder``;
        the files written."""
        written = render_change_sheets(self.diff, self.old, self.new, folder, titles=self.titles, dancers=dancers)
        self.heading.setText(f"{self._heading} — {len(written)} sheet files in {folder}")  # the last write's
        return written

    def _sheets_dialog(self) -> None:
        folder = QFileDialog.getExistingDirectory(self, "Write the change sheets into")
        if folder:
            self.write_sheets(folder)


def compare_shows(old_path: str | Path, new: Show) -> tuple[ShowDiff, Show]:
    """The diff from the show at ``old_path`` to ``new`` (the one being edited), and the old show read."""
    old = load_show(old_path)
    return changes(old, new), old


def venue_for(text: str) -> Venue:
    """A venue from what a user types: a size such as ``10x6`` (metres) or a venue TOML file."""
    text = text.strip()
    return load_venue(text) if text.lower().endswith(".toml") else venue_from_size(text)


def refit_show(show: Show, venue: Venue, out: str | Path) -> tuple[Path, RefitReport]:
    """``show`` re-fitted to ``venue`` and saved to ``out`` (the original file is not touched)."""
    fitted, report = refit(show, venue)
    return save_show(fitted, out), report


__all__ = ["ChangesDialog", "ReportDialog", "compare_shows", "refit_show", "venue_for"]
