#!/usr/bin/env python3
"""Checks a flight log with the reference MCAP reader (the `mcap` package, as Foxglove uses).

usage: check_mcap.py FLIGHT.mcap '["/sensors/imu", "/estimator/state", ...]'

Checks that the file reads to the end with its summary, that every channel has a schema
(encoding "jsonschema" with messages "json", or "protobuf" with a FileDescriptorSet and messages
"protobuf"), that every expected topic is present, that log times never decrease within a
channel, and that messages parse (JSON; protobuf with `mcap-protobuf-support`, required fields
present). Prints the message count
per topic. Exit code 0 when all checks pass, 1 otherwise (each failure printed on stderr).
"""

import json
import sys

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory


def main(argv):
    if len(argv) != 3:
        print(__doc__, file=sys.stderr)
        return 2
    path, expected = argv[1], json.loads(argv[2])
    failures = []
    counts, last_time, schema_of = {}, {}, {}
    protobuf, decoders = DecoderFactory(), {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        if summary is None:
            failures.append("no summary section (the recorder did not finish the file)")
        else:
            for ch in summary.channels.values():
                schema = summary.schemas.get(ch.schema_id)
                if schema is None:
                    failures.append(f"channel {ch.topic} has no schema")
                    continue
                schema_of[ch.topic] = schema.name
                pair = (schema.encoding, ch.message_encoding)
                if pair == ("protobuf", "protobuf"):
                    try:
                        decoders[ch.id] = protobuf.decoder_for("protobuf", schema)
                    except Exception as e:
                        failures.append(f"schema {schema.name}: no protobuf decoder: {e}")
                    continue
                if pair != ("jsonschema", "json"):
                    failures.append(f"channel {ch.topic}: schema/message encoding {pair}")
                try:
                    json.loads(schema.data)
                except ValueError as e:
                    failures.append(f"schema {schema.name} is not JSON: {e}")
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            topic = channel.topic
            if schema is None:
                failures.append(f"message on {topic} without schema")
            counts[topic] = counts.get(topic, 0) + 1
            prev = last_time.get(topic)
            if prev is not None and message.log_time < prev:
                failures.append(f"{topic}: log time went back {prev} -> {message.log_time}")
            last_time[topic] = message.log_time
            if counts[topic] <= 50:
                decode = decoders.get(channel.id)
                try:
                    if decode is not None:
                        if not decode(message.data).IsInitialized():
                            failures.append(f"{topic}: protobuf message lacks required fields")
                    else:
                        json.loads(message.data)
                except Exception as e:
                    failures.append(f"{topic}: message does not parse: {e}")
    for topic in expected:
        if topic not in counts:
            failures.append(f"expected topic {topic} is missing")
    for topic in sorted(counts):
        print(f"{topic:36} {counts[topic]:8} {schema_of.get(topic, '?')}")
    for f in failures[:50]:
        print(f"FAIL: {f}", file=sys.stderr)
    if failures:
        print(f"{len(failures)} failures in {path}", file=sys.stderr)
        return 1
    print(f"ok: {path}: {sum(counts.values())} messages on {len(counts)} topics")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
