"""Reading an MCAP back for the tests: the `mcap` reader with CRC validation, protobuf decoding
of the Foxglove schemas (mcap-protobuf-support), strict JSON for the JSON channels."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path


def _strict(token: str):
    raise ValueError(f"non-standard JSON token {token!r} in a JSON channel")


@dataclass
class McapContent:
    schemas: dict = field(default_factory=dict)  # topic -> (schema name, schema encoding, message encoding)
    json: dict = field(default_factory=dict)  # topic -> [(log_time, dict)]
    proto: dict = field(default_factory=dict)  # topic -> [(log_time, decoded protobuf message)]
    metadata: dict = field(default_factory=dict)  # name -> {str: str}
    attachments: dict = field(default_factory=dict)  # name -> (media type, bytes)
    json_schemas: dict = field(default_factory=dict)  # topic -> parsed JSON schema


def read_mcap(path: Path) -> McapContent:
    from mcap.reader import NonSeekingReader, make_reader
    from mcap_protobuf.decoder import DecoderFactory

    out = McapContent()
    # pass 1: a sequential read validating every chunk CRC and the data-section CRC
    with open(path, "rb") as f:
        reader = NonSeekingReader(f, validate_crcs=True)
        factory, decoders = DecoderFactory(), {}
        for schema, channel, message in reader.iter_messages():
            out.schemas[channel.topic] = (schema.name, schema.encoding, channel.message_encoding)
            if channel.message_encoding == "json":
                out.json.setdefault(channel.topic, []).append(
                    (message.log_time, json.loads(message.data, parse_constant=_strict)))
                if channel.topic not in out.json_schemas:
                    out.json_schemas[channel.topic] = json.loads(schema.data)
            else:
                if channel.id not in decoders:
                    decoders[channel.id] = factory.decoder_for(channel.message_encoding, schema)
                out.proto.setdefault(channel.topic, []).append((message.log_time, decoders[channel.id](message.data)))
    # pass 2: the indexed (seeking) reader for the summary, metadata and attachments
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        assert reader.get_summary() is not None, "no summary section"
        for md in reader.iter_metadata():
            out.metadata[md.name] = dict(md.metadata)
        for att in reader.iter_attachments():
            out.attachments[att.name] = (att.media_type, bytes(att.data))
    return out


def pymcap_doctor(path: Path) -> subprocess.CompletedProcess:
    """Run `pymcap-cli doctor` (PyPI pymcap-cli) from this interpreter's environment."""
    exe = Path(sys.executable).with_name("pymcap-cli")
    cmd = [str(exe)] if exe.is_file() else [shutil.which("pymcap-cli") or "pymcap-cli"]
    return subprocess.run([*cmd, "doctor", str(path)], capture_output=True, text=True, timeout=120)
