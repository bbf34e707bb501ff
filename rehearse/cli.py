"""`rehearse <command>`: one entry point that composes the drivers with the core.

Start-up stays fast because nothing heavy is imported here: each command lives
in its own module under :mod:`rehearse.commands`, imported only when it runs.
A command module provides ``add_arguments(parser)`` and ``run(args) -> int``.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# name -> (module, one line of help).  Keep the lines short: `rehearse --help` shows them.
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("rehearse.commands.demo", "run the whole pipeline on the bundled song and simulated devices"),
    "timeline": ("rehearse.commands.timeline", "a song's measures, tempo and markers (table, --json, --plot); 'timeline edit'"),
    "align": ("rehearse.commands.align", "align a recording with its MIDI file: the MIDI's measures on the recording"),
    "click": ("rehearse.commands.click", "write a click track (MIDI or WAV) for a song or a tempo"),
    "show": ("rehearse.commands.show", "create ('show new') and validate ('show check') show documents"),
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
        usage="rehearse [-h] [--version] COMMAND ...",
    )
    parser.add_argument("--version", action="store_true", help="print the version and exit")
    parser.add_argument("command", nargs="?", metavar="COMMAND", help="one of the commands above")
    parser.add_argument("rest", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
    return parser


def command_parser(name: str) -> tuple[argparse.ArgumentParser, object]:
    """The argument parser of one command, and its module."""
    module_name, help_ = COMMANDS[name]
    module = importlib.import_module(module_name)
    parser = argparse.ArgumentParser(
        prog=f"rehearse {name}",
        description=(module.__doc__ or help_).strip(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    module.add_arguments(parser)
    return parser, module


def main(argv: list[str] | None = None) -> int:
    """Run `rehearse` with ``argv`` (default: the process arguments); returns the exit code."""
    argv = sys.argv[1:] if argv is None else argv
    top = _top_parser()
    ns = top.parse_args(argv[:1] if argv and not argv[0].startswith("-") else argv)
    if ns.version:
        from . import __version__

        print(f"rehearse {__version__}")
        return 0
    if ns.command is None:
        top.print_help()
        return 0
    if ns.command not in COMMANDS:
        import difflib

        near = difflib.get_close_matches(ns.command, COMMANDS, n=3)
        hint = f" (did you mean {', '.join(near)}?)" if near else ""
        print(f"rehearse: unknown command {ns.command!r}{hint}; run `rehearse --help` for the list", file=sys.stderr)
        return 2
    parser, module = command_parser(ns.command)
    args = parser.parse_args(argv[1:])
    from .errors import RehearseError

    try:
        return int(module.run(args) or 0)
    except RehearseError as exc:
        print(f"rehearse {ns.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"rehearse {ns.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
