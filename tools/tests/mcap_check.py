"""Independent check of a tender MCAP recording with the official Python `mcap` reader.

Reads the file twice: linearly with chunk CRC validation, and through its summary; checks that the summary's
statistics match the messages actually present, that log times never go backwards, and that every channel
has a schema with the expected encoding: our own channels JSON with a JSON Schema, Foxglove's (`foxglove.*`)
protobuf, each message decoded with the schema's own file descriptor set by the official protobuf support
(`mcap-protobuf-support`). Exits non-zero with a message on the first problem.
"""
import json
import sys

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory


def main(path):
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        protobuf = DecoderFactory()
        counts = {}
        last = -1
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if schema is None:
                sys.exit(f"{path}: channel {channel.topic} has no schema")
            if schema.name.startswith("foxglove."):
                if schema.encoding != "protobuf" or channel.message_encoding != "protobuf":
                    sys.exit(f"{path}: channel {channel.topic} ({schema.name}) is not protobuf")
                decoded = protobuf.decoder_for("protobuf", schema)(message.data)
                if type(decoded).DESCRIPTOR.full_name != schema.name:
                    sys.exit(f"{path}: channel {channel.topic} decodes as {type(decoded).DESCRIPTOR.full_name}")
            else:
                if schema.encoding != "jsonschema" or channel.message_encoding != "json":
                    sys.exit(f"{path}: channel {channel.topic} ({schema.name}) is not json")
                json.loads(message.data)
            if message.log_time < last:
                sys.exit(f"{path}: log_time goes backwards on {channel.topic}")
            last = message.log_time
            counts[channel.id] = counts.get(channel.id, 0) + 1
        summary = reader.get_summary()
        if summary is None or summary.statistics is None:
            sys.exit(f"{path}: no summary statistics")
        stats = summary.statistics
        if stats.message_count != sum(counts.values()):
            sys.exit(f"{path}: statistics say {stats.message_count} messages, found {sum(counts.values())}")
        for channel_id, n in counts.items():
            if stats.channel_message_counts.get(channel_id, 0) != n:
                sys.exit(f"{path}: channel {channel_id} count mismatch")
        topics = sorted(c.topic for c in summary.channels.values())
        print(json.dumps({"messages": stats.message_count, "topics": topics}))


if __name__ == "__main__":
    main(sys.argv[1])
