"""What a run log holds, read with the `mcap` reader from the file's summary section: channels with their schema,
encoding and message count, the time span, and the file's metadata."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from graspfill.errors import InputError


def summarize(path: str | Path) -> dict[str, Any]:
    """Channels (topic, schema, encoding, messages), message count, start, end and duration in seconds of robot
    time, and metadata records of the MCAP file at `path`."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    path = Path(path)
    if not path.is_file():
        raise InputError(f"no run log at {path}")
    try:
        with path.open("rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    except (McapError, ValueError, EOFError) as exc:
        raise InputError(f"{path} is not a readable MCAP file ({exc})") from None
    if summary is None or summary.statistics is None:
        raise InputError(f"{path} has no summary section (the run did not finish writing it)")
    stats = summary.statistics
    channels = []
    for cid, channel in sorted(summary.channels.items(), key=lambda kv: kv[1].topic):
        schema = summary.schemas.get(channel.schema_id)
        channels.append(
            {
                "topic": channel.topic,
                "schema": schema.name if schema else None,
                "encoding": channel.message_encoding,
                "messages": int(stats.channel_message_counts.get(cid, 0)),
            }
        )
    start, end = stats.message_start_time / 1e9, stats.message_end_time / 1e9
    return {
        "file": str(path),
        "bytes": path.stat().st_size,
        "messages": int(stats.message_count),
        "start_s": start,
        "end_s": end,
        "duration_s": end - start if stats.message_count else 0.0,
        "channels": channels,
        "metadata": metadata,
    }


def format_summary(info: dict[str, Any]) -> str:
    """A plain-text listing of `summarize`'s answer."""
    lines = [
        f"{info['file']}: {info['messages']} messages over {info['duration_s']:.1f} s of robot time "
        f"({info['start_s']:.1f}-{info['end_s']:.1f} s), {info['bytes'] / 1e6:.1f} MB",
    ]
    width = max((len(c["topic"]) for c in info["channels"]), default=5)
    for c in info["channels"]:
        lines.append(f"  {c['topic']:<{width}}  {c['messages']:>7}  {c['schema']} ({c['encoding']})")
    for name, values in info["metadata"].items():
        lines.append(f"  {name}: " + ", ".join(f"{k}={v}" for k, v in sorted(values.items())))
    return "\n".join(lines)
