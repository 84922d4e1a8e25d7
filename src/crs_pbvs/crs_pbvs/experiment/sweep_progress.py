"""The sweep's progress line: cases done, failures so far, ETA; a bar rewritten in place on a terminal,
one plain line per finished case otherwise."""

from __future__ import annotations

from typing import TextIO

from .sweep import SweepProgress


def _duration(seconds: float | None) -> str:
    if seconds is None:
        return "--"
    s = round(seconds)
    return f"{s // 3600}h{s // 60 % 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


class ProgressPrinter:
    """Call with each :class:`SweepProgress`; :meth:`done` ends the line on a terminal."""

    def __init__(self, out: TextIO, width: int = 30) -> None:
        self.out = out
        self.tty = out.isatty()
        self.width = width

    def __call__(self, p: SweepProgress) -> None:
        bar = "#" * (self.width * p.done // p.total if p.total else self.width)
        status = f"[{bar:<{self.width}}] {p.done}/{p.total} cases, {p.failed} failed, ETA {_duration(p.eta_s)}"
        if self.tty:
            print("\r" + status, end="", file=self.out, flush=True)
            return
        if p.row is None:
            print(status, file=self.out, flush=True)
            return
        tag = "ok" if p.row["converged"] else f"FAILED ({p.row['failure']})"
        print(f"{status}  case {p.row['case']} {p.row['key']}: {tag}", file=self.out, flush=True)

    def done(self) -> None:
        if self.tty:
            print(file=self.out, flush=True)
