"""Frame sources: every source delivers the same ``DepthFrame``s."""

from __future__ import annotations

from pathlib import Path

SOURCES = ("sim", "playback", "realsense")


def open_source(kind: str, config, seed: int | None = None, picker_recording: Path | None = None,
                container_recording: Path | None = None):
    """The station's two cameras: ``sim`` (simulator), ``playback`` (two recordings) or ``realsense``."""
    if kind == "sim":
        from smartpack.sources.sim import SimSource

        return SimSource(config, rng=seed)
    if kind == "playback":
        from smartpack.sources.playback import PlaybackSource

        if not (picker_recording and container_recording):
            raise ValueError("--source playback needs --picker-recording and --container-recording")
        return PlaybackSource(config, picker_recording, container_recording,
                              goods=_session_goods(Path(picker_recording), Path(container_recording)))
    if kind == "realsense":
        from smartpack.sources.realsense import RealSenseSource

        return RealSenseSource(config)
    raise ValueError(f"source must be one of {', '.join(SOURCES)}, got {kind!r}")


def _session_goods(picker_recording: Path, container_recording: Path) -> tuple:
    """The assortment of the recorded session both recordings belong to (its journal), else none.

    Recordings copied out of their session's folder play back without it, so their plans may
    differ from the recorded ones (``smartpack replay`` reads the session itself)."""
    from smartpack.recording import journal_goods, read_journal

    folder = picker_recording.parent
    journal = folder / "journal.jsonl"
    if container_recording.parent != folder or not journal.is_file():
        return ()
    try:
        return journal_goods(read_journal(journal)[0])
    except ValueError:  # an empty journal (killed before its first line): the recordings still play
        return ()


def open_source_from_args(args, config):
    """``open_source`` from the ``--source``, ``--seed`` and ``--*-recording`` flags of a command."""
    return open_source(args.source, config, args.seed, args.picker_recording, args.container_recording)
