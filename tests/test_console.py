"""rehearse/console.py: the log on stderr at the level -v/-q give, for the length of one command."""

from __future__ import annotations

import contextlib
import io
import logging

from rehearse import console
from rehearse.console import level_for, logging_session

log = logging.getLogger("rehearse.tests.console")


def test_flags_give_the_levels():
    assert level_for(0, 0) == logging.INFO
    assert level_for(1, 0) == level_for(3, 0) == logging.DEBUG
    assert level_for(0, 1) == logging.WARNING
    assert level_for(0, 2) == level_for(0, 5) == logging.ERROR
    assert level_for(1, 1) == logging.INFO  # they cancel out


def test_info_is_the_plain_line_and_the_rest_name_the_command(capsys):
    with logging_session("bvh info", verbose=1):
        log.debug("read 3 joints")
        log.info("wrote out.bvh")
        log.warning("Frames: says 3, the data has 2")
        log.error("gone")
    assert capsys.readouterr().err.splitlines() == [
        "rehearse bvh info: debug: read 3 joints", "wrote out.bvh",
        "rehearse bvh info: warning: Frames: says 3, the data has 2", "rehearse bvh info: error: gone"]


def test_quiet_drops_info_and_nothing_is_installed_outside_a_session(capsys):
    with logging_session("plan", quiet=1):
        assert console.quiet()
        log.info("hidden")
        log.warning("shown")
    assert capsys.readouterr().err == "rehearse plan: warning: shown\n"
    assert not console.log.handlers  # a notebook's own logging configuration is left alone
    log.warning("outside")  # goes to Python's last-resort handler, not ours
    assert "rehearse plan" not in capsys.readouterr().err


def test_the_handler_follows_sys_stderr_when_a_caller_redirects_it(capsys):
    said = io.StringIO()
    with logging_session("demo"):
        with contextlib.redirect_stderr(said):
            log.info("into the caller's buffer")
        log.info("back on stderr")
    assert said.getvalue() == "into the caller's buffer\n"
    assert capsys.readouterr().err == "back on stderr\n"


def test_a_nested_command_keeps_the_outer_level_unless_it_has_flags_and_names_itself(capsys):
    with logging_session("demo", quiet=1):
        with logging_session("library import"):  # the demo calls `library import` in-process
            log.info("hidden: the demo is quiet")
            log.warning("from the import")
        with logging_session("track", verbose=1):
            log.debug("the nested command asked for more")
        log.info("hidden again")
        log.warning("from the demo")
    assert capsys.readouterr().err.splitlines() == [
        "rehearse library import: warning: from the import", "rehearse track: debug: the nested command asked for more",
        "rehearse demo: warning: from the demo"]
    assert not console.log.handlers
