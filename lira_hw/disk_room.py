"""Room left for a growing log: its filesystem's free space and the process's file-size limit.

The recorder asks before each message whether finishing the file (the chunk in progress, its
indexes and the summary) would still fit with the message added; when it would not, it finishes the
file there, so a full disk leaves a complete, indexed log instead of a torn one.
"""

from __future__ import annotations

import os
import resource
from pathlib import Path

MARGIN = 64 * 1024  # filesystem blocks and the odd record the bounds below leave out [bytes]


def room(path: Path, size: int) -> int:
    """Bytes the file at ``path``, now ``size`` long, may still grow by."""
    st = os.statvfs(path.parent)
    free = st.f_bavail * st.f_frsize
    limit, _ = resource.getrlimit(resource.RLIMIT_FSIZE)
    return free if limit == resource.RLIM_INFINITY else min(free, limit - size)


def chunk_bound(pending: int, messages: int, channels: int) -> int:
    """Most bytes writing a chunk of ``pending`` uncompressed bytes and its message indexes takes."""
    return pending + pending // 100 + 1024 + 16 * messages + 32 * channels  # lz4/zstd: < 1 % growth


def summary_bound(schema_bytes: int, channel_bytes: int, chunks: int, channels: int) -> int:
    """Most bytes the summary (schemas, channels, chunk indexes, statistics, offsets, footer) takes."""
    return schema_bytes + channel_bytes + chunks * (128 + 16 * channels) + 16 * channels + 4096
