"""`rehearse <command>`: one entry point that composes the drivers with the core.

Start-up stays fast because nothing heavy is imported here: each command lives
in its own module under :mod:`rehearse.commands`, imported only when it runs.
A command module provides ``add_arguments(parser)`` and ``run(args) -> int``, and
``VERBS`` when it has named actions besides its default (`track calibrate`).

Conventions every command shares (set up here, once): ``-v/--verbose`` and
``-q/--quiet`` before or after the command's name (logging, :mod:`rehearse.console`);
errors as one line on stderr with exit status 2; progress only on a terminal
(:mod:`rehearse.progress`); ``-`` for stdin or stdout (:mod:`rehearse.commands.streams`).
"""

from __future__ import annotations

import argparse
import difflib
import importlib
import os
import sys
import time
import traceback
from collections.abc import Callable, Iterator

from . import __version__
from .commands.streams import check_paths
from .console import add_verbosity_arguments, log, logging_session
from .errors import RehearseError
from .files import os_error_line

RunFunction = Callable[[argparse.Namespace], int | None]  # a command's run(args): its exit code (None: 0)

# name -> (module, one line of help).  Keep the lines short: `rehearse --help` shows them.
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("rehearse.commands.demo", "run the whole pipeline on the bundled song and simulated devices"),
    "timeline": ("rehearse.commands.timeline", "a song's measures, tempo and markers (table, --json, --plot); 'timeline edit'"),
    "align": ("rehearse.commands.align", "align a recording with its MIDI file: the MIDI's measures on the recording"),
    "click": ("rehearse.commands.click", "write a click track (MIDI or WAV) for a song or a tempo"),
    "show": ("rehearse.commands.show", "show documents: new, check, diff, merge, retime, refit"),
    "bvh": ("rehearse.commands.bvh", "BVH motion capture: 'bvh info', 'bvh fk' joint positions, 'bvh convert'"),
    "library": ("rehearse.commands.library", "the step library: init, import takes cut into measures, list, annotate"),
    "cues": ("rehearse.commands.cues", "run a cue list: stage manager's screen or --headless; DMX, MSC, OSC, floor targets"),
    "plan": ("rehearse.commands.plan", "group motion: every dancer at every measure, with feasibility warnings"),
    "storyboard": ("rehearse.commands.storyboard", "storyboard pages and spike sheets (PDF or PNG) of the plan"),
    "preview": ("rehearse.commands.preview", "the 2D plan animated as a video (MP4)"),
    "track": ("rehearse.commands.track", "track marker-wearing dancers in stage video: time_s,id,x,y,confidence CSV"),
    "record": ("rehearse.commands.record", "record a take to the click from mocap over OSC (or sim://), into the library"),
    "synth": ("rehearse.commands.synth", "synthesize every dancer's motion from the show and the step library: BVH per dancer"),
    "metrics": ("rehearse.commands.metrics", "quality of a dancer's BVH: foot skate, joins, path error, beat alignment"),
    "compare": ("rehearse.commands.compare", "planned versus tracked positions, measure by measure: report with plots"),
    "gui": ("rehearse.commands.gui", "the choreographer's interface: steps mode, group mode, previews"),
}

EPILOG = """\
Every position you author is in measures and beats of the song; seconds only
appear at the edges. Run `rehearse COMMAND --help` for a command's options.

-v (debug lines) and -q (warnings only, no progress) work before or after any
command; `-` reads stdin or writes stdout wherever a file is named.

examples:
  rehearse timeline song.mid                  measures, tempo and markers as a table
  rehearse timeline song.mid --json           the same as JSON, for other tools
  rehearse click --bpm 96 --meter 7/8 --grouping 2+2+3 --measures 8 -o click.wav
  rehearse show new --song song.mid --dancers 8 -o show.json
"""


def _top_parser() -> argparse.ArgumentParser:
    width = max(len(n) for n in COMMANDS)
    listing = "\n".join(f"  {name:<{width}}  {help_}" for name, (_, help_) in COMMANDS.items())
    parser = argparse.ArgumentParser(
        prog="rehearse",
        description="rehearse: make dance shows on the music's measures.\n\ncommands:\n" + listing,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        usage="rehearse [-h] [--version] [-v] [-q] COMMAND ...",
    )
    parser.add_argument("--version", action="store_true", help="print the version and exit")
    add_verbosity_arguments(parser)
    parser.add_argument("command", nargs="?", metavar="COMMAND", help="one of the commands above")
    return parser


def json_contract(doc: str | None) -> str | None:
    """The "JSON contract(s) ..." paragraph of a command's documentation, if it has one."""
    text = doc or ""
    start = text.find("JSON contract")
    if start < 0:
        return None
    lines = text[start:].splitlines()
    end = next((i for i in range(1, len(lines)) if not lines[i].strip() and
                (i + 1 == len(lines) or not lines[i + 1][:1].isspace())), len(lines))
    return "\n".join(lines[:end]).rstrip()


def _has_json(parser: argparse.ArgumentParser) -> bool:
    return any("--json" in a.option_strings for a in parser._actions)


def _finish(parser: argparse.ArgumentParser, doc: str | None = None) -> None:
    """Give every sub-command parser below ``parser`` -v/-q, a description, the raw layout and, when it
    has --json, the JSON contract from the command's documentation ``doc`` as its epilog."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {a.dest: a.help for a in action._choices_actions}
            for name, sub in action.choices.items():
                sub.formatter_class = argparse.RawDescriptionHelpFormatter
                line = helps.get(name)
                if not sub.description and line:
                    sub.description = line[0].upper() + line[1:] + "."
                if not sub.epilog and _has_json(sub):
                    sub.epilog = json_contract(doc)
                add_verbosity_arguments(sub, inherited=True)
                _finish(sub, doc)


def command_parser(name: str, verb: str | None = None) -> tuple[argparse.ArgumentParser, RunFunction]:
    """The argument parser of one command (or of its ``verb``, `track calibrate`), and its run function."""
    module_name, help_ = COMMANDS[name]
    module = importlib.import_module(module_name)
    verbs = getattr(module, "VERBS", {})
    if verb is not None:
        v = verbs[verb]
        parser = argparse.ArgumentParser(prog=f"rehearse {name} {verb}", description=v.help[0].upper() + v.help[1:] + ".",
                                         formatter_class=argparse.RawDescriptionHelpFormatter)
        v.add_arguments(parser)
        if _has_json(parser):
            parser.epilog = json_contract(module.__doc__)
        run = v.run
    else:
        epilog = None
        if verbs:
            width = max(len(n) for n in verbs)
            epilog = "also:\n" + "\n".join(f"  rehearse {name} {n:<{width}}  {v.help} (its own --help)"
                                            for n, v in verbs.items())
        parser = argparse.ArgumentParser(
            prog=f"rehearse {name}",
            description=(module.__doc__ or help_).strip(),
            epilog=epilog,
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        module.add_arguments(parser)
        run = module.run
    add_verbosity_arguments(parser)
    _finish(parser, module.__doc__)
    return parser, run


def command_paths() -> Iterator[tuple[str, ...]]:
    """Every command and sub-command, as the words that name it: ("timeline",), ("timeline", "edit"), ..."""

    def below(parser: argparse.ArgumentParser, path: tuple[str, ...]) -> Iterator[tuple[str, ...]]:
        yield path
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for sub_name, sub in action.choices.items():
                    yield from below(sub, (*path, sub_name))

    for name, (module_name, _) in COMMANDS.items():
        yield from below(command_parser(name)[0], (name,))
        for verb in getattr(importlib.import_module(module_name), "VERBS", {}):
            yield from below(command_parser(name, verb)[0], (name, verb))


def parser_for(path: tuple[str, ...]) -> argparse.ArgumentParser:
    """The parser that `rehearse *path --help` prints (see :func:`command_paths`)."""
    module = importlib.import_module(COMMANDS[path[0]][0])
    verb = path[1] if len(path) > 1 and path[1] in getattr(module, "VERBS", {}) else None
    parser = command_parser(path[0], verb)[0]
    for word in path[2 if verb else 1:]:
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        parser = sub.choices[word]
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run `rehearse` with ``argv`` (default: the process arguments); returns the exit code."""
    argv = sys.argv[1:] if argv is None else list(argv)
    # global options come before the command's name; everything after it is the command's
    at = next((i for i, a in enumerate(argv) if not a.startswith("-")), len(argv))
    top = _top_parser()
    ns = top.parse_args(argv[: at + 1])
    if ns.version:
        print(f"rehearse {__version__}")
        return 0
    if ns.command is None:
        top.print_help()
        return 0
    if ns.command not in COMMANDS:
        near = difflib.get_close_matches(ns.command, COMMANDS, n=3)
        hint = f" (did you mean {', '.join(near)}?)" if near else ""
        print(f"rehearse: unknown command {ns.command!r}{hint}; run `rehearse --help` for the list", file=sys.stderr)
        return 2
    rest = argv[at + 1:]
    module = importlib.import_module(COMMANDS[ns.command][0])
    verb = rest[0] if rest and rest[0] in getattr(module, "VERBS", {}) else None
    parser, run = command_parser(ns.command, verb)
    args = parser.parse_args(rest[1:] if verb else rest)
    name = f"{ns.command} {verb}" if verb else ns.command
    verbose = ns.verbose + getattr(args, "verbose", 0)
    quiet = ns.quiet + getattr(args, "quiet", 0)
    with logging_session(name, verbose, quiet):
        return _run_command(name, parser, run, args, traceback_too=verbose > quiet)


def _run_command(name: str, parser: argparse.ArgumentParser, run: RunFunction, args: argparse.Namespace,
                 traceback_too: bool) -> int:
    """Run command ``name``'s ``run(args)``; its exit code, or the code of the error it ended with, said in one
    line on stderr (``traceback_too``: an OSError's traceback as well, for -v)."""
    t0 = time.perf_counter()
    try:
        check_paths(parser, args)  # `-` for a FOLDER, an output that is a folder...: one line, before any work
        code = int(run(args) or 0)
    except RehearseError as exc:
        print(f"rehearse {name}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"rehearse {name}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `rehearse ... | head`: the reader has what it wanted
        _quiet_stdout()
        return 0
    except OSError as exc:  # a file that cannot be written, a device gone: one line, not a traceback
        print(f"rehearse {name}: error: {os_error_line(exc)}", file=sys.stderr)
        if traceback_too:
            traceback.print_exc()
        return 2
    log.debug(f"finished in {time.perf_counter() - t0:.2f} s with status {code}")
    return code


def _quiet_stdout() -> None:
    """After a broken pipe, point stdout at /dev/null so the interpreter's final flush does not complain."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):
        pass


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
