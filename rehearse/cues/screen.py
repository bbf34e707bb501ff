"""The stage manager's terminal screen (curses).

Keys: space = GO, b = back (the playhead to the previous cue: nothing is sent,
the last cue's look is taken back, GO fires it again), Esc = blackout (latched;
Esc again releases), s = stop, g = go to a cue (type its number, Enter),
+ / - = rate ±10 %, 0 = rate 100 %, q twice = quit.  The screen shows the
current and standby cues, measure and beat, the rate, each device's health,
the last fired cues and the last actions the run dropped.
"""

from __future__ import annotations

import curses
import time
from collections.abc import Callable

from .player import Player


def _safe(win, y: int, x: int, text: str, attr: int = 0) -> None:
    h, w = win.getmaxyx()
    if 0 <= y < h and x < w:
        try:
            win.addnstr(y, x, text, max(0, w - x - 1), attr)
        except curses.error:
            pass  # writing into the last cell raises; nothing to do


def reply_lines(player: Player, n: int = 3) -> list[str]:
    """The last ``n`` answers of two-way peers (QLab, Eos) from the run's events, one line each: a GO confirmed
    with its round trip in ms, refused (error / denied), or not answered; a connection made or refused."""
    out = []
    for e in [e for e in player.events[-400:] if e["event"].startswith("osc_")][-n:]:
        kind, who = e["event"], e.get("output", "?")
        if kind == "osc_confirmed":
            out.append(f"{who}: {e['address']} confirmed in {e['rtt_ms']:.1f} ms")
        elif kind == "osc_refused":
            out.append(f"{who}: {e['address']} REFUSED ({e['status']})")
        elif kind == "osc_unanswered":
            out.append(f"{who}: {e['address']} NO ANSWER in {e['waited_ms'] / 1000:.1f} s")
        elif kind == "osc_connect_refused":
            out.append(f"{who}: connection REFUSED: {e['problem']}")
        elif kind == "osc_connected":
            out.append(f"{who}: connected ({e['rights'] or 'no rights'})")
    return out


def draw(win, player: Player, title: str, message: str, entry: str | None) -> None:
    st = player.status()
    win.erase()
    bold = curses.A_BOLD
    _safe(win, 0, 0, f"rehearse cues — {title}", bold)
    pos = "--" if st["measure"] is None else f"{st['measure']}.{st['beat']:.2f}"
    _safe(win, 1, 0, f"measure.beat {pos:>10}   rate {st['rate'] * 100:.0f} %   {'RUNNING' if st['running'] else 'stopped'}")
    if st["blackout"]:
        _safe(win, 1, 60, " BLACKOUT ", curses.A_REVERSE | bold)
    _safe(win, 3, 0, f"current : {st['current'] or '—'}")
    _safe(win, 4, 0, f"STANDBY : {st['standby'] or '(end of list)'}", bold)
    y = 6
    _safe(win, y, 0, "next:")
    for c in list(player.cues)[player.playhead + 1 : player.playhead + 5]:
        y += 1
        _safe(win, y, 2, f"{c.number:>6}  {c.label[:40]:<40} {c.describe_trigger()}")
    y += 2
    _safe(win, y, 0, "devices:")
    for line in st["devices"]:
        y += 1
        _safe(win, y, 2, line, curses.A_REVERSE if " DOWN " in line else 0)
    for line in reply_lines(player):  # two-way QLab / Eos: what their last answers said
        y += 1
        _safe(win, y, 2, line, curses.A_REVERSE if "REFUSED" in line or "NO ANSWER" in line else 0)
    y += 2
    _safe(win, y, 0, "fired (scheduled -> late):")
    for r in player.log[-6:]:
        y += 1
        _safe(win, y, 2, f"{r.number:>6} {r.how:<6} at {r.scheduled_s:8.3f} s  {r.late_ms:+7.2f} ms  {r.label[:30]}")
    if st.get("dropped"):
        y += 2
        _safe(win, y, 0, "DROPPED (check the cue list: rehearse cues check):", curses.A_REVERSE | bold)
        for line in st["dropped"]:
            y += 1
            _safe(win, y, 2, line)
    h, _ = win.getmaxyx()
    keys = "space GO  b back  Esc blackout  s stop  g goto  +/- rate  q q quit"
    _safe(win, h - 2, 0, entry if entry is not None else message)
    _safe(win, h - 1, 0, keys, curses.A_DIM)
    win.refresh()


GOTO_PROMPT = "go to cue: "


def _go(player: Player) -> str:
    rec = player.go(source="key")
    return f"GO {rec.number} {rec.label}" if rec else "GO refused (too soon or end of list)"


def _blackout(player: Player) -> str:
    return "BLACKOUT" if player.blackout() else "blackout released"


def _back(player: Player) -> str:
    standby = player.back(source="key")
    return f"back: standby {standby} (GO fires it)" if standby else "back: already at the top"


def _stop(player: Player) -> str:
    player.stop()
    return "stopped (GO resumes)"


def _faster(player: Player) -> None:
    player.set_rate(min(20.0, round(player.rate + 0.1, 2)))


def _slower(player: Player) -> None:
    player.set_rate(max(0.1, round(player.rate - 0.1, 2)))


def _normal_rate(player: Player) -> None:
    player.set_rate(1.0)


# key -> what it does to the player, and the message it leaves (None: the last message stays)
KEYS: dict[int, Callable[[Player], str | None]] = {
    ord(" "): _go, 27: _blackout, ord("b"): _back, ord("s"): _stop,
    ord("+"): _faster, ord("="): _faster, ord("-"): _slower, ord("0"): _normal_rate,
}  # fmt: skip


def type_goto(player: Player, entry: str, ch: int) -> tuple[str | None, str | None]:
    """Key ``ch`` while the operator types a go-to cue number into ``entry`` (Enter goes to it, Esc gives up):
    the entry (None once it is done) and the message it leaves (None: the last message stays)."""
    if ch in (10, 13, curses.KEY_ENTER):
        number = entry[len(GOTO_PROMPT) :].strip()
        try:
            player.goto(number)
            return None, f"standby {number}"
        except Exception as exc:  # noqa: BLE001 - show the operator, never crash the screen
            return None, str(exc)
    if ch == 27:
        return None, None
    if ch in (curses.KEY_BACKSPACE, 127, 8):
        return (entry[:-1] if len(entry) > len(GOTO_PROMPT) else entry), None
    if 32 <= ch < 127:
        return entry + chr(ch), None
    return entry, None


def run_screen(player: Player, title: str = "") -> None:
    """Run the screen until the operator quits (q twice)."""

    def main(win) -> None:
        curses.curs_set(0)
        win.timeout(50)
        win.keypad(True)
        message, entry, quit_armed = "", None, 0.0
        while True:
            draw(win, player, title, message, entry)
            ch = win.getch()
            if ch == -1:
                continue
            said: str | None = None
            if entry is not None:
                entry, said = type_goto(player, entry, ch)
            elif ch == ord("g"):
                entry = GOTO_PROMPT
            elif ch == ord("q"):
                if time.monotonic() - quit_armed < 2.0:
                    return
                quit_armed, said = time.monotonic(), "press q again to quit"
            elif ch in KEYS:
                said = KEYS[ch](player)
            message = message if said is None else said

    curses.set_escdelay(25)  # Esc is the blackout key: it must act at once, not after 1 s
    curses.wrapper(main)
