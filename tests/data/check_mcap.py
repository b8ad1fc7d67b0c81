#!/usr/bin/env python3
"""Reads an rpf recording with the `mcap` package (not rpf's reader) and checks every
message against its channel's JSON Schema; prints the message count per topic as JSON."""
import json, sys
from mcap.reader import make_reader
import jsonschema
path = sys.argv[1]
counts = {}
validators = {}
with open(path, "rb") as f:
    reader = make_reader(f)
    for schema, channel, message in reader.iter_messages():
        assert channel.message_encoding == "json", channel.message_encoding
        assert schema.encoding == "jsonschema", schema.encoding
        if schema.id not in validators:
            validators[schema.id] = jsonschema.Draft202012Validator(json.loads(schema.data))
        doc = json.loads(message.data)
        validators[schema.id].validate(doc)
        counts[channel.topic] = counts.get(channel.topic, 0) + 1
print(json.dumps(counts, sort_keys=True))
