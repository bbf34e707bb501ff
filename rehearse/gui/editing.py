"""The open show: one :class:`ShowEditor` holds the document, its undo stack, autosave and the derived plan.

Every edit is a function applied to a copy of the document; the editor keeps the
JSON before and after as one :class:`QUndoCommand`, so undo and redo restore
exactly what was there (and an edit that leaves an invalid document is refused
with the show module's message).  The plan is derived and left out of the undo
snapshots: it is regenerated through :func:`rehearse.stage.plan.evaluate` whenever
formations, segments, groups or the stage change.
"""

from __future__ import annotations

import copy
import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from PySide6.QtCore import QObject, QTimer, Signal
from PySide6.QtGui import QUndoCommand, QUndoStack

from ..errors import RehearseError
from ..files import read_text, write_atomic
from ..music.timeline import TempoMap
from ..show.document import MAX_SHOW_BYTES, Show, ShowError, dumps_show, loads_show, new_show, save_show
from ..show.plan import PlanError, StoredPlan
from ..stage.feasibility import Limits, Warning
from ..stage.plan import Plan, evaluate
from ..stage.plan import stored_plan as plan_to_store

AUTOSAVE_SUFFIX = ".autosave"
AUTOSAVE_INTERVAL_MS = 20_000
OPEN_REPLAN_MS = 600  # on open the stored plan is shown at once and the fresh one follows after the first paint
# Parts of the document the group-motion plan depends on: an edit touching them regenerates it.
PLAN_INPUTS = ("formations", "segments", "groups", "stage", "dancers", "music", "steps")


def autosave_path(path: str | os.PathLike) -> Path:
    """Where the autosave of ``path`` goes: ``SHOW.json.autosave`` beside it."""
    p = Path(path)
    return p.with_name(p.name + AUTOSAVE_SUFFIX)


def load_for_editing(path: str | os.PathLike) -> Show:
    """Read and validate a show file, except its derived plan, which the editor regenerates at once.

    The schema check of a stored plan's per-frame samples costs about a second for a
    short show; the plan is rebuilt from the formations and segments anyway.
    """
    text = read_text(path, MAX_SHOW_BYTES, ShowError, "a show document")
    try:
        data = json.loads(text)
    except (ValueError, RecursionError):
        return loads_show(text, str(path))  # raises the show module's one-line error
    plan = data.pop("plan", None) if isinstance(data, dict) else None
    show = Show.from_json(data, str(path))
    try:  # the typed plan's own checks are numpy-fast; a plan that does not read is regenerated
        show.plan = StoredPlan.from_json(plan) if isinstance(plan, dict) else None
    except PlanError:
        show.plan = None
    return show


def stored_plan(show: Show) -> Plan | None:
    """The plan stored in the show (positions, facing and warnings), or None if there is none usable."""
    if show.plan is None or show.plan.fps is None:  # (no fps: marks only, no samples)
        return None
    try:
        ids, times, pos, fac = show.plan.samples()
        warnings = [Warning.from_json(w) for w in show.plan.warnings]
    except (RehearseError, KeyError, TypeError, ValueError, IndexError, AttributeError):
        return None
    if ids != show.dancer_ids or len(times) < 2 or not np.all(np.isfinite(pos)) or not np.all(np.isfinite(fac)):
        return None
    tm = show.music.tempo_map
    ends = np.asarray(tm.measure_start_s(np.arange(1, tm.measure_count + 2)), dtype=float)
    mf = np.clip(np.searchsorted(times, ends - 1e-6), 0, len(times) - 1)
    radius = np.array([float(d.attributes.get("radius_m", Limits.radius)) for d in show.dancers])
    frames = np.arange(len(times))
    return Plan(ids, times, pos, fac, mf, frames, float(show.plan.fps), np.full(pos.shape[:2], -1),
                np.ones(pos.shape[:2], dtype=bool), radius, warnings)


def _snapshot(show: Show) -> dict:
    """The document as JSON without its derived plan (which is regenerated, not undone)."""
    plan, show.plan = show.plan, None
    try:
        return show.to_json()
    finally:
        show.plan = plan


class _Edit(QUndoCommand):
    def __init__(self, editor: ShowEditor, text: str, before: dict, after: dict) -> None:
        super().__init__(text)
        self.editor, self.before, self.after = editor, before, after

    def redo(self) -> None:
        self.editor._restore(self.after, self.before)

    def undo(self) -> None:
        self.editor._restore(self.before, self.after)


class ShowEditor(QObject):
    """The document being edited.  ``changed(parts)`` names the top-level fields an edit touched."""

    changed = Signal(list)
    plan_changed = Signal()
    path_changed = Signal()
    message = Signal(str)

    def __init__(self, show: Show | None = None, path: str | os.PathLike | None = None,
                 parent: QObject | None = None) -> None:
        super().__init__(parent)
        self.show: Show = show or new_show(TempoMap.constant(120, measures=32), 8)
        self.path: Path | None = Path(path) if path else None
        self.undo = QUndoStack(self)
        self.plan: Plan | None = None
        self.plan_error: str | None = None
        self._autosaved_index = 0
        self._autosave = QTimer(self)
        self._autosave.setInterval(AUTOSAVE_INTERVAL_MS)
        self._autosave.timeout.connect(self.autosave)
        self._autosave.start()
        self._replan = QTimer(self)
        self._replan.setSingleShot(True)
        self._replan.setInterval(250)  # several quick edits, one plan
        self._replan.timeout.connect(self.regenerate_plan)
        self._replan_open = QTimer(self)
        self._replan_open.setSingleShot(True)
        self._replan_open.timeout.connect(self.regenerate_plan)

    # -- editing ------------------------------------------------------------------------

    def edit(self, text: str, change: Callable[[Show], Any]) -> bool:
        """Apply ``change`` (a function editing a Show in place) as one undoable step named ``text``.

        Returns False, with the reason on :attr:`message`, when the change fails or leaves
        an invalid document; the document is then unchanged.
        """
        before = _snapshot(self.show)
        trial = Show.from_json(copy.deepcopy(before), "show")
        try:
            change(trial)
            trial.plan = None
            after = json.loads(json.dumps(trial.to_json()))  # as it will be saved: tuples become lists
            Show.from_json(copy.deepcopy(after), self.where)  # the schema and the typed model's checks
        except (RehearseError, ValueError, KeyError, IndexError, StopIteration) as exc:
            self.message.emit(f"{text}: {exc or type(exc).__name__}")
            return False
        if after == before:
            return False
        self.undo.push(_Edit(self, text, before, after))  # push() runs redo()
        return True

    def _restore(self, state: dict, other: dict) -> None:
        plan = self.show.plan
        self.show = Show.from_json(copy.deepcopy(state), self.where)
        self.show.plan = plan
        parts = [k for k in state if state.get(k) != other.get(k)]
        self.changed.emit(parts)
        if any(p in PLAN_INPUTS for p in parts):
            self._replan.start()

    @property
    def where(self) -> str:
        return str(self.path) if self.path else "show"

    @property
    def dirty(self) -> bool:
        return not self.undo.isClean()

    # -- the plan ---------------------------------------------------------------------------

    def regenerate_plan(self) -> Plan | None:
        """Evaluate the group motion now; the plan is stored into the show (derived, not undoable)."""
        self._replan.stop()
        self._replan_open.stop()
        try:
            self.plan = evaluate(self.show)
            self.plan_error = None
            self.show.plan = plan_to_store(self.plan)
        except RehearseError as exc:
            self.plan_error = str(exc)
            self.message.emit(f"plan: {exc}")
        self.plan_changed.emit()
        return self.plan

    def schedule_plan(self, delay_ms: int = 0) -> None:
        """Regenerate the plan once the event loop runs (after ``delay_ms``)."""
        self._replan_open.start(delay_ms)

    def plan_pending(self) -> bool:
        """Whether an edit is waiting for the plan to be regenerated."""
        return self._replan.isActive() or self._replan_open.isActive()

    # -- files --------------------------------------------------------------------------------

    def open(self, path: str | os.PathLike, recover: Callable[[Path], bool] | None = None) -> None:
        """Load ``path`` (ShowError if invalid).  A newer ``SHOW.json.autosave`` is offered to ``recover``;
        when it answers True the autosave is loaded instead and the document counts as unsaved."""
        p = Path(path)
        auto = autosave_path(p)
        recovered = False
        show = None
        if auto.is_file() and (not p.exists() or auto.stat().st_mtime >= p.stat().st_mtime):
            if recover is not None and recover(auto):
                show = load_for_editing(auto)
                recovered = True
        if show is None:
            show = load_for_editing(p)
        self.show, self.path = show, p
        self.undo.clear()
        self._autosaved_index = 0
        if recovered:
            # An undoable step back to the file on disk, and the document stays unsaved.
            on_disk = _snapshot(load_for_editing(p)) if p.exists() else _snapshot(show)
            self.undo.push(_Edit(self, "Recover autosave", on_disk, _snapshot(show)))
            self.message.emit(f"recovered unsaved changes from {auto.name}")
        self.path_changed.emit()
        # Show the stored plan at once; the fresh one follows as soon as the window is up.
        self.plan, self.plan_error = stored_plan(show), None
        self.changed.emit(list(_snapshot(show)))  # every top-level field is new
        self.plan_changed.emit()
        self.schedule_plan(0 if self.plan is None else OPEN_REPLAN_MS)

    def save(self, path: str | os.PathLike | None = None) -> Path:
        """Write the show atomically (the old file becomes ``.bak``) and drop the autosave."""
        target = Path(path) if path else self.path
        if target is None:
            raise ShowError("the show has no file yet: use Save As")
        if self.plan_pending():
            self.regenerate_plan()
        save_show(self.show, target)
        if self.path and self.path != target:
            autosave_path(self.path).unlink(missing_ok=True)
        self.path = target
        autosave_path(target).unlink(missing_ok=True)
        self.undo.setClean()
        self._autosaved_index = self.undo.index()
        self.path_changed.emit()
        return target

    def autosave(self) -> Path | None:
        """Write ``SHOW.json.autosave`` if there are changes since the last save or autosave."""
        if self.path is None or not self.dirty or self.undo.index() == self._autosaved_index:
            return None
        target = autosave_path(self.path)
        write_atomic(target, dumps_show(self.show).encode("utf-8"))
        self._autosaved_index = self.undo.index()
        return target

    def discard_autosave(self) -> None:
        """Remove the autosave (the user closed without keeping the changes)."""
        if self.path is not None:
            autosave_path(self.path).unlink(missing_ok=True)

    def document(self) -> dict:
        """The document as saved (with the plan), for comparisons."""
        return json.loads(dumps_show(self.show))
