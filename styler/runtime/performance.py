"""A performance: one requested gesture, as its caller sees it (a handle), and the events the
performer emits about it."""

from __future__ import annotations

import itertools
import threading
from dataclasses import dataclass, field
from typing import Any, Literal

State = Literal["queued", "playing", "done", "cancelled", "refused", "failed"]
FINAL: frozenset[str] = frozenset({"done", "cancelled", "refused", "failed"})
WHEN = ("queue", "now", "if_idle")
EVENTS = ("queued", "started", "marker", "done", "cancelled", "refused", "failed", "mood",
          "stopped", "fault")

_ids = itertools.count(1)


@dataclass(eq=False)
class Performance:
    """A handle on one `Performer.perform` request: its state moves queued → playing → done,
    or ends cancelled, refused or failed. `duration` is the styled gesture's length (s),
    `markers` the gesture's named instants in styled time, relative to the gesture's start."""

    gesture: str
    emotion: str
    intensity: float
    when: str
    blend: float
    id: str = field(default_factory=lambda: f"p{next(_ids)}")
    state: State = "queued"
    duration: float | None = None
    markers: list[dict[str, Any]] = field(default_factory=list)
    reason: str = ""  # why it was refused, cancelled or failed
    refusal: str = ""  # "busy" or "infeasible" when refused; "invalid": failed on bad input
    violations: list[dict[str, Any]] = field(default_factory=list)
    entry: float | None = None  # s of transition before the gesture, once committed
    _done: threading.Event = field(default_factory=threading.Event, repr=False)
    _cancel: Any = field(default=None, repr=False)  # set by the performer
    _body_start: int = field(default=0, repr=False)  # tick of the gesture's first frame
    _stop_on_start: bool = field(default=False, repr=False)  # cancelled on its way in

    def wait(self, timeout: float | None = None) -> State:
        """Block until the performance has ended (or `timeout` s); returns its state."""
        self._done.wait(timeout)
        return self.state

    def cancel(self) -> None:
        """Cancel it: dropped from the queue, or, if playing, stopped smoothly."""
        if self._cancel is not None and self.state not in FINAL:
            self._cancel(self)

    @property
    def ended(self) -> bool:
        """Whether it reached a final state."""
        return self.state in FINAL

    def finish(self, state: State, reason: str = "") -> bool:
        """Move to a final state (once); False if it had already ended."""
        if self.state in FINAL:
            return False
        self.state, self.reason = state, reason or self.reason
        self._done.set()
        return True

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready view, as the server returns it."""
        doc: dict[str, Any] = {"id": self.id, "state": self.state, "gesture": self.gesture,
                               "emotion": self.emotion, "intensity": self.intensity,
                               "when": self.when, "blend": self.blend,
                               "duration": self.duration, "markers": self.markers,
                               "entry": self.entry}
        if self.reason:
            doc["reason"] = self.reason
        if self.violations:
            doc["violations"] = self.violations
        return doc
