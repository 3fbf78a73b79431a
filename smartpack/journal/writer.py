"""The live side of the journal: write an event, then fold it into the session's state.

The ``Station`` changes its state only through ``JournalWriter.write``, so what it holds is, by
construction, what the fold makes of the journal it wrote (tests replay recorded sessions to
check that the journal on disk folds to the same).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from smartpack.journal import schema as ev
from smartpack.journal.fold import SessionState, fold_event, initial_state
from smartpack.station import StationConfig

EventHook = Callable[[dict, SessionState], None]


class JournalWriter:
    """Writes events to a session recorder (or to none) and folds each into ``state``.

    Args:
        config: the configuration the session starts with (its station.toml).
        recorder: a ``smartpack.recording.SessionRecorder`` (whose header it folds first), or None
            to keep the journal in memory only (its records are folded all the same).
    """

    def __init__(self, config: StationConfig, recorder: Any = None):
        self.recorder = recorder
        self.observers: list[EventHook] = []
        """Called with (record, state after it) after every event (tests snapshot the Station there)."""
        header = getattr(recorder, "header", None) if recorder is not None else None
        if header is None:
            header = {"seq": 0, "t": time.time(), "event": ev.JOURNAL, "format": ev.JOURNAL_FORMAT, "session": ""}
        self.header = header
        """The journal's first record (the recorder's, or one made here)."""
        self._seq = header["seq"] + 1
        self.state: SessionState = fold_event(initial_state(config), header)

    def write(self, event: str, **fields: Any) -> SessionState:
        """Journal ``event`` with ``fields`` (SI) and fold it; returns the new state.

        Raises RuntimeError when the fold cannot read the event just written: an event with no
        transition in ``fold.FOLDS``, or fields it cannot read (a defect of the writer or of the fold,
        never of the operator's input).
        """
        if self.recorder is not None:
            record = self.recorder.log(event, **fields)
        else:
            record = {"seq": self._seq, "t": time.time(), "event": event, **ev.jsonable(fields)}
            self._seq += 1
        before = len(self.state.notes)
        self.state = fold_event(self.state, record)
        if len(self.state.notes) > before:
            raise RuntimeError(f"the journal's fold cannot read the event the station wrote: {self.state.notes[-1]}")
        for observer in list(self.observers):
            observer(record, self.state)
        return self.state

    def close(self) -> None:
        """Close the recording (``session_end``); the state is not changed by it."""
        if self.recorder is not None:
            self.recorder.close()
