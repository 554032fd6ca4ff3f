#!/usr/bin/env python3
"""Reads wiprig MCAP exports with the reference Python reader (`mcap.reader.make_reader`) and
prints a JSON summary of each, for the tests to compare with the run's CSV.

    check-mcap.py FILE.mcap...

For each file: its profile, every topic (message count, encodings, schema name and title,
first/last log time, whether publish time equals log time, a digest of the log times, and per
message field a digest of its values, its first and last value and how many were null), the
events in full, the metadata records and the attachments (name, media type, size, whether the
body is JSON). A digest folds the 64-bit IEEE-754 patterns of the values in order,
h = (h * 1099511628211 + bits) mod 2**64 from h = 14695981039346656037, with null (JSON has no
NaN) as the quiet NaN 0x7ff8000000000000; log times fold as the integers they are. It is
printed in hex. The script exits 1 with a message when a file cannot be read or a message is
not JSON.
"""

import json
import struct
import sys

from mcap.reader import make_reader

MASK = (1 << 64) - 1
PRIME = 1099511628211
OFFSET = 14695981039346656037
NAN_BITS = 0x7FF8000000000000


def bits(x):
    if x is None:
        return NAN_BITS
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        raise ValueError(f"not a number: {x!r}")
    if x != x:
        return NAN_BITS
    return struct.unpack("<Q", struct.pack("<d", float(x)))[0]


class Field:
    def __init__(self):
        self.digest = OFFSET
        self.first = None
        self.last = None
        self.count = 0
        self.nulls = 0

    def add(self, x):
        self.digest = (self.digest * PRIME + bits(x)) & MASK
        if self.count == 0:
            self.first = x
        self.last = x
        self.count += 1
        self.nulls += x is None

    def summary(self):
        return {
            "digest": f"{self.digest:016x}",
            "first": self.first,
            "last": self.last,
            "count": self.count,
            "nulls": self.nulls,
        }


def summarize(path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
        topics = {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            t = topics.get(channel.topic)
            if t is None:
                t = topics[channel.topic] = {
                    "count": 0,
                    "message_encoding": channel.message_encoding,
                    "schema_name": schema.name if schema else None,
                    "schema_encoding": schema.encoding if schema else None,
                    "schema": json.loads(schema.data) if schema else None,
                    "channel_metadata": dict(channel.metadata),
                    "first_log_time": message.log_time,
                    "last_log_time": message.log_time,
                    "publish_equals_log": True,
                    "log_time_digest": OFFSET,
                    "sequences_in_order": True,
                    "fields": {},
                    "messages": [],
                }
            try:
                value = json.loads(message.data)
            except ValueError as e:
                raise SystemExit(f"{path}: {channel.topic}: a message is not JSON: {e}")
            if t["count"] != message.sequence:
                t["sequences_in_order"] = False
            t["count"] += 1
            t["last_log_time"] = message.log_time
            t["publish_equals_log"] &= message.publish_time == message.log_time
            t["log_time_digest"] = (t["log_time_digest"] * PRIME + message.log_time) & MASK
            if channel.topic.endswith("/events"):
                t["messages"].append({"log_time": message.log_time, "message": value})
                continue
            for name, x in value.items():
                t["fields"].setdefault(name, Field()).add(x)
        for t in topics.values():
            t["log_time_digest"] = f"{t['log_time_digest']:016x}"
            t["fields"] = {k: v.summary() for k, v in t["fields"].items()}
            t["schema_title"] = (t["schema"] or {}).get("title")
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        attachments = {}
        for a in reader.iter_attachments():
            try:
                json.loads(a.data)
                is_json = True
            except ValueError:
                is_json = False
            attachments[a.name] = {
                "media_type": a.media_type,
                "size": len(a.data),
                "json": is_json,
            }
        stats = summary.statistics if summary else None
        return {
            "profile": header.profile,
            "library": header.library,
            "chunks": len(summary.chunk_indexes) if summary else 0,
            "compression": sorted({c.compression for c in summary.chunk_indexes}) if summary else [],
            "message_count": stats.message_count if stats else None,
            "channels": sorted(c.topic for c in summary.channels.values()) if summary else [],
            "topics": topics,
            "metadata": metadata,
            "attachments": attachments,
        }


def main(argv):
    if len(argv) < 2:
        raise SystemExit("usage: check-mcap.py FILE.mcap...")
    out = {}
    for path in argv[1:]:
        try:
            out[path] = summarize(path)
        except Exception as e:  # the reader raises its own errors too
            raise SystemExit(f"{path}: {e}")
    json.dump(out, sys.stdout, indent=1, sort_keys=True)
    sys.stdout.write("\n")


if __name__ == "__main__":
    main(sys.argv)
