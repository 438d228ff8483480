"""Progress of a campaign: snapshots (:class:`CampaignProgress`) and the one live line that
prints them (:class:`ProgressLine`)."""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TextIO


@dataclass(frozen=True)
class CampaignProgress:
    """A snapshot of a running campaign (``done`` counts ``cached`` and ``failed`` jobs)."""

    total: int
    done: int
    cached: int
    running: int
    failed: int
    elapsed: float  # [s]
    eta: float | None  # [s] remaining, from the throughput so far; None before the first computed job
    last: str | None  # label of the job that finished last
    finished: bool

    def line(self, label: str = "campaign") -> str:
        if self.finished or self.done == self.total:
            eta = ""
        else:
            eta = ", ETA --" if self.eta is None else f", ETA {_fmt_s(self.eta)}"
        cached = f" ({self.cached} stored)" if self.cached else ""
        last = f"  [{self.last}]" if self.last and not self.finished else ""
        return (f"{label}: {self.done}/{self.total} done{cached}, {self.running} running, {self.failed} failed, "
                f"{_fmt_s(self.elapsed)}{eta}{last}")


def _fmt_s(s: float) -> str:
    s = max(0.0, s)
    return f"{s:.1f} s" if s < 60 else f"{int(s // 60)} min {int(s % 60):02d} s"


class ProgressLine:
    """Print :class:`CampaignProgress` on ``stream`` (stderr): one line rewritten in place on a TTY
    (at most ``min_interval`` apart), one plain line per finished job otherwise."""

    def __init__(self, stream: TextIO | None = None, label: str = "campaign", min_interval: float = 0.2):
        self.stream = stream if stream is not None else sys.stderr
        self.label, self.min_interval = label, min_interval
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._last_t, self._last_done = -math.inf, -1

    def __call__(self, p: CampaignProgress) -> None:
        now = time.monotonic()
        if self.tty:
            if not p.finished and now - self._last_t < self.min_interval:
                return
            self.stream.write("\r" + p.line(self.label)[:200] + "\x1b[K" + ("\n" if p.finished else ""))
        else:
            if p.done == self._last_done and not p.finished:
                return
            if p.finished and p.done == self._last_done:
                return
            self.stream.write(p.line(self.label) + "\n")
        self._last_t, self._last_done = now, p.done
        self.stream.flush()


class _Tracker:
    def __init__(self, total: int, callback: Callable[[CampaignProgress], None] | None):
        self.total, self.callback = total, callback
        self.done = self.cached = self.failed = 0
        self.running: set[int] = set()
        self.last: str | None = None
        self.t0 = time.perf_counter()
        self._last_tick = 0.0

    def snapshot(self, finished: bool = False) -> CampaignProgress:
        el = time.perf_counter() - self.t0
        computed = self.done - self.cached
        eta = (self.total - self.done) * el / computed if computed > 0 else None
        return CampaignProgress(self.total, self.done, self.cached, len(self.running), self.failed, el,
                                0.0 if finished else eta, self.last, finished)

    def emit(self, finished: bool = False) -> None:
        self._last_tick = time.perf_counter()
        if self.callback is not None:
            self.callback(self.snapshot(finished))

    def tick(self) -> None:
        if time.perf_counter() - self._last_tick >= 1.0:
            self.emit()

    def started(self, ident: int) -> None:
        if ident not in self.running:
            self.running.add(ident)
            self.emit()
