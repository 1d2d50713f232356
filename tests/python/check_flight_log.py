#!/usr/bin/env python3
"""Checks a flight log written by the autopilot process, with the reference MCAP reader (the
`mcap` package, as Foxglove uses), independently of the Rust reader.

usage: check_flight_log.py FLIGHT.mcap SPEC_JSON

SPEC_JSON (all keys optional):
  {"expected_topics": ["/sensors/imu", ...],     every one must have messages
   "rates_hz": {"/sensors/imu": 50.0, ...},      messages per second over the topic's own span
   "rate_tolerance": 0.03,                       relative, plus 2 messages
   "max_time_s": 60.0,                           log times are simulation time: none later
   "allow_truncated": false,                     a file without footer passes (a killed process)
   "protobuf_topics": ["/sensors/imu", ...],     these must be protobuf, the others JSON
   "texts": {"/vehicle/failsafe": ["lost"], ...}} each phrase in some JSON message's
                                                 text, message, detail or kind on that topic

The file is read front to back with the streaming reader, so a file cut off by a killed
process is read up to its last complete chunk. Checked: every channel has a schema, either
encoding "jsonschema" whose data is a JSON Schema with messages "json", or encoding "protobuf"
whose data is a FileDescriptorSet defining the schema's message with messages "protobuf"
(decoded by `mcap-protobuf-support`, the Python reader Foxglove documents, on Google's protobuf
runtime); a JSON Schema is valid draft 2020-12 (`jsonschema`'s meta-schema check) and every JSON
message validates against it; every message parses and has its schema's required fields; log_time equals publish_time and never decreases within a channel;
times are simulation time (from 0, not wall-clock epochs); the expected topics are present; the
counts match the rates. Prints one JSON object on stdout (complete, truncated, counts,
first/last times, schemas, failures); exit code 0 when all checks pass, 1 otherwise.
"""

import json
import sys

from jsonschema import Draft202012Validator
from jsonschema.exceptions import SchemaError
from mcap.records import Channel, Footer, Message, Schema
from mcap.stream_reader import StreamReader
from mcap_protobuf.decoder import DecoderFactory


def main(argv):
    if len(argv) != 3:
        print(__doc__, file=sys.stderr)
        return 2
    path, spec = argv[1], json.loads(argv[2])
    failures = []
    schemas, channels = {}, {}
    counts, first, last = {}, {}, {}
    required = {}
    validators = {}  # channel id -> JSON Schema validator
    invalid = set()  # topics with a message that does not validate (reported once)
    want_texts = spec.get("texts", {})
    texts = {topic: [] for topic in want_texts}  # topic -> the texts its messages carry
    protobuf = DecoderFactory()
    decoders = {}  # channel id -> protobuf decoder
    want_protobuf = set(spec.get("protobuf_topics", []))
    complete, truncated, read_error = False, False, None
    with open(path, "rb") as f:
        reader = StreamReader(f, skip_magic=False, emit_chunks=False, validate_crcs=True)
        try:
            for record in reader.records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                    schema = schemas.get(record.schema_id)
                    if schema is None:
                        failures.append(f"channel {record.topic} has no schema")
                        continue
                    pair = (schema.encoding, record.message_encoding)
                    if pair not in (("jsonschema", "json"), ("protobuf", "protobuf")):
                        failures.append(f"channel {record.topic}: schema/message encoding {pair}")
                        continue
                    is_protobuf = pair[1] == "protobuf"
                    if is_protobuf != (record.topic in want_protobuf) and "protobuf_topics" in spec:
                        failures.append(f"channel {record.topic}: encoding {pair[1]}, expected otherwise")
                    if is_protobuf:
                        try:
                            decoders[record.id] = protobuf.decoder_for("protobuf", schema)
                        except Exception as e:  # not a FileDescriptorSet, or lacks the message
                            failures.append(f"schema {schema.name}: no protobuf decoder: {e}")
                        continue
                    try:
                        js = json.loads(schema.data)
                        required[record.id] = js.get("required", [])
                        if js.get("type") != "object":
                            failures.append(f"schema {schema.name} is not an object schema")
                        Draft202012Validator.check_schema(js)
                        validators[record.id] = Draft202012Validator(js)
                    except ValueError as e:
                        failures.append(f"schema {schema.name} is not JSON: {e}")
                    except SchemaError as e:
                        failures.append(f"schema {schema.name} is not a valid JSON Schema: {e.message}")
                elif isinstance(record, Message):
                    ch = channels.get(record.channel_id)
                    if ch is None:
                        failures.append(f"message on unknown channel {record.channel_id}")
                        continue
                    topic = ch.topic
                    counts[topic] = counts.get(topic, 0) + 1
                    t = record.log_time
                    if record.publish_time != t:
                        failures.append(f"{topic}: publish_time {record.publish_time} != log_time {t}")
                    prev = last.get(topic)
                    if prev is not None and t < prev:
                        failures.append(f"{topic}: log time went back {prev} -> {t}")
                    first.setdefault(topic, t)
                    last[topic] = t
                    decode = decoders.get(record.channel_id)
                    if decode is not None:
                        try:
                            msg = decode(record.data)
                            if not msg.IsInitialized():
                                failures.append(
                                    f"{topic}: message lacks required fields "
                                    f"{msg.FindInitializationErrors()}"
                                )
                        except Exception as e:
                            failures.append(f"{topic}: message does not decode as protobuf: {e}")
                        continue
                    try:
                        msg = json.loads(record.data)
                        if topic in texts:
                            texts[topic].append(" ".join(str(msg.get(k, "")) for k in ("text", "message", "detail", "kind")))
                        missing = [k for k in required.get(record.channel_id, []) if k not in msg]
                        if missing:
                            failures.append(f"{topic}: message lacks required fields {missing}")
                        validator = validators.get(record.channel_id)
                        error = validator and next(validator.iter_errors(msg), None)
                        if error is not None and topic not in invalid:
                            invalid.add(topic)
                            path = "/" + "/".join(str(p) for p in error.absolute_path)
                            failures.append(f"{topic}: message does not validate at {path}: {error.message}")
                    except ValueError as e:
                        failures.append(f"{topic}: message is not JSON: {e}")
                elif isinstance(record, Footer):
                    complete = True
        except Exception as e:  # the end of a cut-off file, or damage
            truncated = True
            read_error = f"{type(e).__name__}: {e}"

    if truncated and not spec.get("allow_truncated", False):
        failures.append(f"the file does not read to its end: {read_error}")
    if not complete and not truncated and not spec.get("allow_truncated", False):
        failures.append("no footer: the recorder did not finish the file")
    max_time_ns = spec.get("max_time_s")
    for topic, t in last.items():
        if max_time_ns is not None and t > (max_time_ns + 1.0) * 1e9:
            failures.append(f"{topic}: log time {t * 1e-9:.3f} s after the flight's end")
        if first[topic] > 1e15:
            failures.append(f"{topic}: log times look like wall-clock time, not simulation time")
    for topic in spec.get("expected_topics", []):
        if topic not in counts:
            failures.append(f"expected topic {topic} is missing")
    for topic, phrases in want_texts.items():
        for phrase in phrases:
            if not any(phrase in t for t in texts[topic]):
                failures.append(f"{topic}: no message says {phrase!r} (of {len(texts[topic])})")
    tol = spec.get("rate_tolerance", 0.03)
    rates = {}
    for topic, hz in spec.get("rates_hz", {}).items():
        if topic not in counts:
            failures.append(f"{topic}: no messages to check its rate")
            continue
        span = (last[topic] - first[topic]) * 1e-9
        expected = hz * span + 1
        rates[topic] = {"count": counts[topic], "span_s": span, "expected": expected}
        if abs(counts[topic] - expected) > tol * expected + 2:
            failures.append(
                f"{topic}: {counts[topic]} messages over {span:.2f} s, expected {expected:.0f} at {hz} Hz"
            )
    out = {
        "file": path,
        "complete": complete,
        "truncated": truncated,
        "read_error": read_error,
        "messages": sum(counts.values()),
        "counts": counts,
        "first_s": {k: v * 1e-9 for k, v in first.items()},
        "last_s": {k: v * 1e-9 for k, v in last.items()},
        "schemas": {ch.topic: schemas[ch.schema_id].name for ch in channels.values() if ch.schema_id in schemas},
        "encodings": {ch.topic: ch.message_encoding for ch in channels.values()},
        "rates": rates,
        "failures": failures[:100],
    }
    print(json.dumps(out, indent=1))
    for f in failures[:50]:
        print(f"FAIL: {f}", file=sys.stderr)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
