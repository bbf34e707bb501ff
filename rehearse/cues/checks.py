"""Checks that see what a cue run would drop, before the show: one :class:`Problem` per thing wrong.

A cue list that parses can still lose actions on the night: a look naming a
fixture that is not in the patch, a colour for a dimmer, an MSC action when no
MSC output is configured, QLab OSC with no QLab output, floor marks with no plan.
It can also fire somewhere else than written: "measure 6 beat 8" in a 7/8
measure is the next measure's downbeat.  :func:`check_cue_list` finds all of
these (and every parse error, NaN and out-of-range number, not only the first)
against the patch, outputs and tempo map a run would use.  Everything here is
pure: it reads the cue JSON and returns problems; nothing is opened or sent.

:func:`osc_output` is also how the player picks the output of an OSC action, so
the check and the run agree on where each message goes.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from functools import partial
from typing import Any

from rehearse.drivers.midi import MSC_COMMANDS, MSC_FORMATS, MidiError, MscMessage, encode_msc
from rehearse.drivers.osc.codec import OscError, encode_message
from rehearse.drivers.osc.control import eos, qlab

from ..show import cues as show_cues
from ..show.checks import Problem, did_you_mean
from ..show.cues import Action, Cue, CueError, FloorAction, FollowAction, LookAction, MscAction, OscAction, parse_cue
from ..show.document import non_finite_paths
from ..show.plan import StoredPlan
from .looks import Fixture, default_patch
from .outputs import Output, Outputs

# -- routing, shared with the player --------------------------------------------------------


def osc_output(outputs: Outputs, action: OscAction) -> Output | None:
    """The output an OSC action goes to: its named ``output``; for a QLab/Eos ``target``, an OSC output of
    that dialect (or a plain one without a dialect), never one of the other controller; for a raw
    address, the first OSC output.  None when there is none (the run drops the action)."""
    if action.output:
        return outputs.pick("osc", action.output)
    if not action.target:
        return outputs.pick("osc")
    outs = outputs.of_kind("osc")
    for o in outs:
        if o.dialect == action.target or o.name == action.target:
            return o
    return next((o for o in outs if not o.dialect), None)


# -- the parts of a cue -------------------------------------------------------------------------


def _split(message: str) -> tuple[str, str]:
    """(JSON path, rest) of a parser message ``"$.cues[0].trigger.beat: 0.5 is outside 1..64"``."""
    head, sep, rest = message.partition(": ")
    return (head, rest) if sep and head.startswith("$") else ("", message)


def _fix_for(problem: str) -> str:
    """The fix a parser message implies, in a stage manager's words."""
    if "is outside" in problem:
        return "use a value in " + problem.rsplit("is outside ", 1)[1]
    if "is above" in problem:
        return "use a value of at most " + problem.rsplit("is above ", 1)[1]
    if "is below" in problem:
        return "use a value of at least " + problem.rsplit("is below ", 1)[1]
    if "finite" in problem:
        return "give a finite number (NaN and infinity are not values)"
    if problem.startswith("unknown field"):
        return "remove the field or correct its spelling " + problem[len("unknown field"):].strip()
    if "duplicates" in problem:
        return "give one of the cues another number (an insert cue such as 5.5 goes between 5 and 6)"
    if "expected " in problem:
        return "give " + problem.split("expected ", 1)[1].split(", got")[0]
    if "is missing" in problem:
        return "add the field"
    return "correct the field as the message says"


def protocol_errors(action: Action, path: str) -> list[str]:
    """What a device would refuse in an action that reads (``"<path>.command: ..."``, parser style): an MSC
    command or format the MSC codec does not know or cue text it cannot encode, a QLab/Eos action it has no
    message for.  The show layer checks structure and ranges only; these are protocol facts of the drivers."""
    if isinstance(action, MscAction):
        if action.command not in MSC_COMMANDS:
            return [f"{path}.command: expected one of {list(MSC_COMMANDS)}, got {action.command!r}"]
        if isinstance(action.format, str) and action.format.lower() not in MSC_FORMATS:
            return [f"{path}.format: expected one of {list(MSC_FORMATS)} or 1..127, got {action.format!r}"]
        a = action
        try:
            encode_msc(MscMessage(a.command, a.device, 0x01, a.cue, a.list, a.path, a.control, a.value, a.macro,
                                  (0, 0, 0, 0, 0) if a.command == "TIMED_GO" else None))  # fmt: skip
        except MidiError as exc:
            return [f"{path}: {exc}"]
    elif isinstance(action, OscAction) and not action.address:
        try:
            if action.target == "qlab":
                qlab(action.action, action.cue)
            else:
                eos(action.action, action.cue, action.list)
        except OscError as exc:
            return [f"{path}: {exc}"]
    return []


def check_protocols(cues: Iterable[Cue], where: str = "$.cues") -> None:
    """Raise :class:`CueError` for the first :func:`protocol_errors` of cues in document order (a show's
    ``cues``), naming ``where[i].actions[k]``."""
    for i, cue in enumerate(cues):
        for k, a in enumerate(cue.actions):
            errors = protocol_errors(a, f"{where}[{i}].actions[{k}]")
            if errors:
                raise CueError(errors[0])


def _parse(obj: Any, path: str) -> tuple[Cue | None, list[Problem]]:
    """The cue, or the problems of its parts: every bad action is reported, not only the first."""
    number = str(obj.get("number", "?")) if isinstance(obj, dict) else "?"
    bad = [Problem(number, p, "NaN or infinity is not a number", _fix_for("finite")) for p in non_finite_paths(obj, path)]
    try:
        return parse_cue(obj, path), bad
    except CueError as exc:
        first = str(exc)
    found = []
    if isinstance(obj, dict):
        parts: list[Callable[[], object]] = []
        if "trigger" in obj:
            parts.append(partial(show_cues._trigger, obj["trigger"], f"{path}.trigger"))
        acts = obj.get("actions")
        if isinstance(acts, list):
            parts += [partial(show_cues._action, a, f"{path}.actions[{i}]") for i, a in enumerate(acts)]
        for part in parts:
            try:
                part()
            except CueError as exc:
                found.append(str(exc))
    if first not in found:
        found.insert(0, first)
    nan_paths = {p.field for p in bad}
    for msg in found:
        field, rest = _split(msg)
        if field not in nan_paths:
            bad.append(Problem(number, field or path, rest, _fix_for(rest)))
    return None, bad


def _trigger_problems(cue: Cue, path: str, tempo_map, measures: list) -> list[Problem]:
    t = cue.trigger
    if t.type != "at" or tempo_map is None:
        return []
    n = tempo_map.measure_count
    where = f"{path}.trigger"
    if t.measure > n + 1 or (t.measure == n + 1 and t.beat != 1):
        return [Problem(cue.number, f"{where}.measure", f"measure {t.measure} beat {t.beat:g} is past the end of "
                        f"the song ({n} measures; measure {n + 1} beat 1 is its end)",
                        f"use a measure of 1..{n}, or a follow/GO trigger for after the song")]
    if t.measure == n + 1:
        return []
    m = measures[t.measure - 1]
    beats = m.length_ticks * m.denominator / (4 * tempo_map.ticks_per_beat)  # in the meter's unit
    if t.beat >= beats + 1 - 1e-9:
        meter = f"{m.numerator}/{m.denominator}" + (" (a short measure)" if m.short else "")
        return [Problem(cue.number, f"{where}.beat", f"beat {t.beat:g} is past the end of measure {t.measure}, "
                        f"which is {meter} with {beats:g} beats: the cue would fire in measure {t.measure + 1}",
                        f"use a beat from 1 up to (not including) {beats + 1:g}, or measure {t.measure + 1} beat "
                        f"{t.beat - beats:g} if that is what is meant")]
    return []


def _look_problems(cue: Cue, a: LookAction, raw: dict, path: str, patch: dict[str, Fixture],
                   outputs: Outputs) -> list[Problem]:
    out = []
    dmx = [o.name for o in outputs.of_kind("dmx")]
    if a.output and outputs.pick("dmx", a.output) is None:
        out.append(Problem(cue.number, f"{path}.output", f"{a.output!r} is not a configured DMX output "
                           f"(DMX outputs: {_list(dmx)})", f"{did_you_mean(a.output, dmx)}name one of them, or add "
                           f"--out {a.output}=enttec:/dev/ttyUSB0 (or {a.output}=sim)"))
    elif not dmx:
        out.append(Problem(cue.number, path, "a look, but no DMX output is configured",
                           "add --out dmx=enttec:/dev/ttyUSB0 (artnet:HOST, sacn:HOST, or dmx=sim)"))
    fixtures = raw.get("fixtures")
    for name, levels in fixtures.items() if isinstance(fixtures, dict) else ():
        where = f"{path}.fixtures.{name}"
        fx = patch.get(name)
        if fx is None:
            out.append(Problem(cue.number, where, f"fixture {name!r} is not in the patch ({_list(patch)})",
                               f"{did_you_mean(name, list(patch))}name a patched fixture, or add {name} to the "
                               "rig (--rig RIG.toml)"))
            continue
        if not isinstance(levels, dict):
            continue
        for param, value in levels.items():
            if param not in fx.parameters:
                out.append(Problem(cue.number, f"{where}.{param}", f"fixture {name!r} has no {param} "
                                   f"(it takes {_list(sorted(fx.parameters))})",
                                   f"remove {param} from this look, or patch a fixture that has it"))
                continue
            why = fx.check(param, value)  # the fixture's own limits (a pan beyond its profile's range)
            if why:  # the run would drop it
                out.append(Problem(cue.number, f"{where}.{param}", why, "use a value the fixture can reach"))
    return out


def _output_problems(cue: Cue, a, path: str, outputs: Outputs) -> list[Problem]:
    if isinstance(a, MscAction):
        if outputs.pick("msc", a.output) is not None:
            return []
        msc = [o.name for o in outputs.of_kind("msc")]
        if a.output:
            return [Problem(cue.number, f"{path}.output", f"{a.output!r} is not a configured MSC output "
                            f"(MSC outputs: {_list(msc)})", f"{did_you_mean(a.output, msc)}name one of them, or "
                            f"add --out {a.output}=msc:PORT")]
        return [Problem(cue.number, path, f"MSC {a.command}, but no MSC output is configured",
                        "add --out msc=msc:PORT (msc:jack/PORT, or msc=sim)")]
    if isinstance(a, OscAction):
        osc = [f"{o.name}{' (' + o.dialect + ')' if o.dialect else ''}" for o in outputs.of_kind("osc")]
        problems = []
        if osc_output(outputs, a) is None:
            if a.output:
                problems.append(Problem(cue.number, f"{path}.output", f"{a.output!r} is not a configured OSC "
                                        f"output (OSC outputs: {_list(osc)})",
                                        f"name one of them, or add --out {a.output}=osc://HOST:PORT"))
            else:
                who = {"qlab": "QLab", "eos": "Eos"}.get(a.target, "")
                port = {"qlab": 53000, "eos": 8000}.get(a.target, 9000)
                problems.append(Problem(cue.number, path, f"OSC to {who or 'an address'}, but no "
                                        f"{who + ' ' if who else ''}OSC output is configured (OSC outputs: "
                                        f"{_list(osc)})", f"add --out {a.target or 'osc'}=osc://HOST:{port}"))
        if a.address:
            try:
                encode_message(a.address, list(a.args))
            except OscError as exc:
                problems.append(Problem(cue.number, f"{path}.args", str(exc),
                                        "use 32-bit integers, finite numbers and strings without NUL"))
        return problems
    return []


def _floor_problems(cue: Cue, a: FloorAction, path: str, *, groups: dict[str, list[str]], plan: StoredPlan | None,
                    outputs: Outputs, heads: list, tempo_map) -> list[Problem]:
    out = []
    if a.group not in groups:
        out.append(Problem(cue.number, f"{path}.group", f"{a.group!r} is not a group or dancer of the show",
                           f"{did_you_mean(a.group, sorted(groups))}name a group or dancer ({_list(sorted(groups))})"))
    measures = plan.measures if plan is not None else ()
    rows = {m.index for m in measures}
    planned = set().union(*(m.positions for m in measures)) if measures else set()
    missing = [d for d in groups.get(a.group, []) if d not in planned]
    if rows and missing:  # the run would light the others' marks and leave these out
        out.append(Problem(cue.number, f"{path}.group", f"{', '.join(missing)} of {a.group!r} have no place in the "
                           "stored plan", "run `rehearse plan SHOW.json --write` again (the plan is older than "
                           "the dancers)"))
    if not rows:
        out.append(Problem(cue.number, path, "floor marks, but the show has no stored plan",
                           "run `rehearse plan SHOW.json --write` first"))
    elif a.measure and a.measure not in rows:
        out.append(Problem(cue.number, f"{path}.measure", f"measure {a.measure} is not in the plan "
                           f"(it has measures {min(rows)}..{max(rows)})",
                           "use a planned measure, or run `rehearse plan SHOW.json --write` again"))
    if tempo_map is not None and a.measure > tempo_map.measure_count:
        out.append(Problem(cue.number, f"{path}.measure", f"measure {a.measure} is past the end of the song "
                           f"({tempo_map.measure_count} measures)", f"use a measure of 1..{tempo_map.measure_count}"))
    if not outputs.of_kind("floor") and not (heads and outputs.of_kind("dmx")):
        out.append(Problem(cue.number, path, "floor marks, but nothing shows them (no floor output, no moving "
                           "heads on a DMX output)", "add --out spikes=spikes:/dev/ttyACM0 (or spikes=sim), or "
                           "moving heads in the rig (--rig)"))
    return out


def _follow_problems(cue: Cue, a: FollowAction, path: str, *, heads: list, dancers: list[str] | None,
                     outputs: Outputs) -> list[Problem]:
    """A follow spot needs a moving head of the rig (on a DMX output) and a dancer of the show."""
    out = []
    names = [h.name for h in heads]
    if a.head not in names:
        out.append(Problem(cue.number, f"{path}.head", f"{a.head!r} is not a moving head of the rig (heads: "
                           f"{_list(names)})", f"{did_you_mean(a.head, names)}name one of the rig's [[heads]] "
                           "(--rig RIG.toml)"))
    elif not outputs.of_kind("dmx"):
        out.append(Problem(cue.number, path, "a follow spot, but no DMX output is configured",
                           "add --out dmx=enttec:/dev/ttyUSB0 (artnet:HOST, sacn:HOST, or dmx=sim)"))
    if a.dancer and dancers is not None and a.dancer not in dancers:
        out.append(Problem(cue.number, f"{path}.dancer", f"{a.dancer!r} is not a dancer of the show "
                           f"({_list(dancers)})", f"{did_you_mean(a.dancer, dancers)}name a dancer (a group "
                           "cannot be followed by one head), or \"\" to let the head go"))
    return out


def check_cue_list(cue_objs: Iterable[Cue] | Any, *, tempo_map=None, patch: dict[str, Fixture] | None = None,
                   outputs: Outputs | None = None, groups: dict[str, list[str]] | None = None,
                   plan: StoredPlan | dict | None = None, heads: list | None = None, where: str = "$.cues",
                   dancers: list[str] | None = None) -> list[Problem]:
    """Every problem of a cue list (its JSON, or typed cues in document order as ``Show.cues`` holds them:
    parse problems are then the show's load errors) against what a run would have: the ``tempo_map`` (positions),
    the fixture ``patch`` (default: the demo patch), the ``outputs`` (default: none are checked), the
    show's ``groups`` (group or dancer id -> members), its stored ``plan``, the rig's moving ``heads`` and
    the show's ``dancers`` (ids a follow spot can take; None: not checked).
    An empty list means the run drops nothing and fires every cue where it is written."""
    patch = default_patch() if patch is None else patch
    groups = groups or {}
    plan = StoredPlan.of(plan)
    if isinstance(cue_objs, tuple) and all(isinstance(c, Cue) for c in cue_objs):
        cue_objs = [c.to_json() for c in cue_objs]  # the checks name fixtures and parameters as written
    if not isinstance(cue_objs, list):
        return [Problem("", where, "expected a list of cues", "make cues a JSON list of cue objects")]
    problems: list[Problem] = []
    seen: dict[tuple, tuple[str, str]] = {}
    measures = tempo_map.measures if tempo_map is not None else []  # built once: it makes every measure
    for i, obj in enumerate(cue_objs):
        path = f"{where}[{i}]"
        cue, bad = _parse(obj, path)
        problems += bad
        if cue is None:
            continue
        if cue.key in seen:
            first_path, first_number = seen[cue.key]
            problems.append(Problem(cue.number, f"{path}.number", f"cue {cue.number!r} is the same number as cue "
                                    f"{first_number!r} at {first_path}", _fix_for("duplicates")))
        else:
            seen[cue.key] = (path, cue.number)
        problems += _trigger_problems(cue, path, tempo_map, measures)
        for k, a in enumerate(cue.actions):
            problems += _action_problems(cue, a, obj["actions"][k], f"{path}.actions[{k}]", tempo_map=tempo_map,
                                         patch=patch, outputs=outputs, groups=groups, plan=plan, heads=heads or [],
                                         dancers=dancers)
    return problems


def _action_problems(cue: Cue, a: Action, raw: dict, path: str, *, tempo_map, patch: dict[str, Fixture],
                     outputs: Outputs | None, groups: dict[str, list[str]], plan: StoredPlan | None, heads: list,
                     dancers: list[str] | None) -> list[Problem]:
    """The problems of action ``a`` (``raw``: as written, at ``path``) of ``cue``: what its device would refuse,
    then what the run's patch, outputs (None: not checked), plan, heads and dancers cannot do of it."""
    problems = []
    for msg in protocol_errors(a, path):
        field, rest = _split(msg)
        problems.append(Problem(cue.number, field or path, rest, _fix_for(rest)))
    have = _ANY_OUTPUT if outputs is None else outputs
    if isinstance(a, LookAction):
        problems += _look_problems(cue, a, raw, path, patch, have)
    elif isinstance(a, FloorAction):
        problems += _floor_problems(cue, a, path, groups=groups, plan=plan, outputs=have, heads=heads,
                                    tempo_map=tempo_map)
    elif isinstance(a, FollowAction):
        problems += _follow_problems(cue, a, path, heads=heads, dancers=dancers, outputs=have)
    elif outputs is not None:
        problems += _output_problems(cue, a, path, outputs)
    return problems


class _AnyOutputs(Outputs):
    """Stands for "outputs not checked": every kind is there."""

    def of_kind(self, kind: str) -> list[Output]:
        return [Output(kind, kind, None)]

    def pick(self, kind: str, name: str = "", dialect: str = "") -> Output | None:
        return Output(name or kind, kind, None, dialect)


_ANY_OUTPUT = _AnyOutputs()


def _list(names, most: int = 8) -> str:
    names = list(names)
    return ", ".join(names[:most]) + (f" (+{len(names) - most} more)" if len(names) > most else "") if names else "none"


def show_context(show) -> dict[str, Any]:
    """What the player needs from a :class:`~rehearse.show.document.Show`: groups, colours, plan."""
    groups = {g.id: list(g.members) for g in show.all_groups()}
    groups.setdefault("all", [d.id for d in show.dancers])
    for d in show.dancers:
        groups.setdefault(d.id, [d.id])
    return {"groups": groups, "colours": {d.id: d.colour for d in show.dancers}, "plan": show.plan}


def check_show_cues(show, *, patch: dict[str, Fixture] | None = None, outputs: Outputs | None = None,
                    heads: list | None = None, cue_json: Any = None) -> list[Problem]:
    """:func:`check_cue_list` of a :class:`~rehearse.show.document.Show`'s cues, with its tempo map,
    groups, dancers and plan; ``cue_json``: check this cue list as written instead (the one a
    :class:`~rehearse.show.document.CueListError` did not read), so every problem of it is named."""
    ctx = show_context(show)
    return check_cue_list(show.cues if cue_json is None else cue_json, tempo_map=show.music.tempo_map, patch=patch, outputs=outputs,
                          groups=ctx["groups"], plan=ctx["plan"], heads=heads, dancers=[d.id for d in show.dancers])


__all__ = ["Problem", "check_cue_list", "check_show_cues", "show_context", "check_protocols", "protocol_errors", "osc_output",
           "did_you_mean"]
