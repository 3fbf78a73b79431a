"""The session journal: its schema (``schema``) and the one fold that interprets it (``fold``).

Every reader of a session (the live ``Station``, replay, review, the export summary) gets the session's
state from ``fold.fold_event``; nothing else interprets journal events. To check: event names appear
outside this package only where an event is written (``git grep -n '"undo"' -- smartpack app`` lists
``smartpack/session.py``'s writer and nothing that reads it). docs/recordings.md lists the events.
"""

from smartpack.journal import order_folds  # noqa: E402, F401  (registers the order and shelf events in fold.FOLDS)
