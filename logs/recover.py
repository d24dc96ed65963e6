"""Rewrite a damaged recording whole: every salvageable message, a fresh summary and footer."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from mcap.writer import CompressionType, Writer

from logs.reader import open_recording
from logs.sink import PROFILE


@dataclass(frozen=True)
class RecoverReport:
    """What `recover` did: where it wrote, what it kept, what the source had lost."""

    output: Path
    backup: Path | None
    messages: int
    channels: int
    was_complete: bool
    damage: list[str]


def recover(
    src: Path | str, dst: Path | str | None = None, *, backup: bool = True
) -> RecoverReport:
    """Read `src` (linearly if damaged) and write a complete MCAP with everything salvaged.

    With `dst` None the file is replaced in place (atomically), the original kept as
    ``<src>.bak`` unless `backup` is False. Raises `RecordingError` if `src` is not MCAP.
    """
    src = Path(src)
    rec = open_recording(src)
    out = Path(dst) if dst is not None else src
    tmp = out.with_name(out.name + ".recovering")
    n = 0
    with open(tmp, "wb") as f:
        writer = Writer(f, compression=CompressionType.ZSTD)
        writer.start(profile=PROFILE, library="quadsitl.logs.recover")
        for name, data in rec.metadata.items():
            writer.add_metadata(name, data)
        schema_ids: dict[tuple[str, str, bytes], int] = {}
        channel_ids: dict[int, int] = {}
        for cid, ch in sorted(rec.channels.items()):
            sid = 0
            if ch.schema_name or ch.schema_data:
                key = (ch.schema_name, ch.schema_encoding, ch.schema_data)
                if key not in schema_ids:
                    schema_ids[key] = writer.register_schema(*key)
                sid = schema_ids[key]
            channel_ids[cid] = writer.register_channel(
                ch.topic, ch.message_encoding, sid, ch.metadata
            )
        for ch, log_ns, data in rec.messages():
            writer.add_message(channel_ids[ch.id], log_ns, data, log_ns)
            n += 1
        writer.finish()
    bak = None
    if dst is None and backup:
        bak = src.with_name(src.name + ".bak")
        os.replace(src, bak)
    os.replace(tmp, out)
    return RecoverReport(
        output=out,
        backup=bak,
        messages=n,
        channels=len(channel_ids),
        was_complete=rec.complete and not rec.damage,
        damage=rec.summary_lines(),
    )
