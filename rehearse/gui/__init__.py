"""The choreographer's interface (pyqtgraph on PySide6): steps mode, group mode, music timeline, previews.

Nothing here adds show logic: edits go through the show document
(:mod:`rehearse.show.document`), plans through :func:`rehearse.stage.plan.evaluate`,
clips through :class:`rehearse.library.StepLibrary` and synthesis through
``rehearse synth`` run as a child process.  Qt is imported only by the modules
below, never by this package's ``__init__`` (``rehearse --help`` stays fast).

* :mod:`.editing` -- the open document, undo stack, autosave;
* :mod:`.timeline` -- measures, markers, one lane per group, the music cursor;
* :mod:`.stage_view` -- the stage from above: dancers, shapes, paths, attractors;
* :mod:`.figure` -- a clip or a synthesized dancer as a stick figure;
* :mod:`.panels` -- step list, groups, formations, segments;
* :mod:`.synthesis` -- the ``rehearse synth`` panel and its preview;
* :mod:`.window` -- the main window that puts them together.
"""
