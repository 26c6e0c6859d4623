#!/usr/bin/env python3
"""Reads an MCAP file with the `mcap` Python package and checks its topics.

usage: check_mcap.py FILE TOPIC=SCHEMA [TOPIC=SCHEMA ...]
Prints one JSON object: {"messages": {topic: count}, "schemas": {topic: name}}; exits 1 when a
topic is missing, has the wrong schema, or a message is not JSON.
"""
import json
import sys

from mcap.reader import make_reader


def main() -> int:
    path, wanted = sys.argv[1], dict(a.split("=", 1) for a in sys.argv[2:])
    counts, schemas = {}, {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            schemas[channel.topic] = schema.name if schema else ""
            if channel.message_encoding == "json":
                json.loads(message.data)
    print(json.dumps({"messages": counts, "schemas": schemas}))
    bad = [t for t, s in wanted.items() if schemas.get(t) != s or counts.get(t, 0) == 0]
    if bad:
        print(f"missing or wrong topics: {bad}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
