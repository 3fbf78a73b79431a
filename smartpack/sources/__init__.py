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
        return PlaybackSource(config, picker_recording, container_recording)
    if kind == "realsense":
        from smartpack.sources.realsense import RealSenseSource

        return RealSenseSource(config)
    raise ValueError(f"source must be one of {', '.join(SOURCES)}, got {kind!r}")


def open_source_from_args(args, config):
    """``open_source`` from the ``--source``, ``--seed`` and ``--*-recording`` flags of a command."""
    return open_source(args.source, config, args.seed, args.picker_recording, args.container_recording)
