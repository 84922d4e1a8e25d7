"""The bag package's errors: one base, ``BagError``, so a command line can print any of them as one line.

Every message names the file (or folder) and what is wrong with it.
"""

from __future__ import annotations

from crs_common.validation import CrsValueError


class BagError(CrsValueError):
    """Base of every error raised by ``crs_pbvs.bag``."""


class BagFormatError(BagError):
    """A file is not a bag, or is truncated or corrupt (bad magic, CRC mismatch, missing summary)."""


class BagMetadataError(BagError):
    """``metadata.yaml`` is missing, unreadable or disagrees with the MCAP file."""


class BagWriteError(BagError):
    """The bag cannot be written: unwritable folder, existing bag, full disk, writer already closed."""


class MessageTypeError(BagError):
    """A message type is unknown, malformed (not ``pkg/msg/Type``) or its definition is not installed."""


class PlaybackError(BagError):
    """Invalid playback options (rate, offset, remapping) or a bag that cannot be played."""
