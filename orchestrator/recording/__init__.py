"""Recordings of a robot (Rerun ``.rrd``): what a trial, a campaign's push or a running stack did, and
their replay as video. Needs the ``view`` extra (rerun-sdk, imageio-ffmpeg); see README.md here."""

from __future__ import annotations

from pathlib import Path

APPLICATION = "biped"


class ViewerMissing(RuntimeError):
    """The ``view`` extra is not installed."""


def require_rerun():
    """The rerun module; ViewerMissing (one line to show) when the extra is not installed."""
    try:
        import rerun
    except ImportError:
        raise ViewerMissing("recordings need the view extra: pip install 'biped[view]'") from None
    return rerun


def file_stream(path: Path, recording_id: str):
    """A Rerun RecordingStream that writes to the .rrd at ``path`` (its folder is created)."""
    rr = require_rerun()
    path.parent.mkdir(parents=True, exist_ok=True)
    stream = rr.RecordingStream(APPLICATION, recording_id=recording_id)
    stream.save(str(path))
    return stream


def close_stream(stream) -> None:
    """Flush and close a stream's sink (the file is complete after this)."""
    stream.flush()
    stream.disconnect()
