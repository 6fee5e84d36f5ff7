"""A flight's log as MCAP (tools/export.py says what goes out): JSON messages on one channel per
topic, each with a JSON schema, which Foxglove and PlotJuggler open.

Channels `/kaylion/log`, `/kaylion/truth`, `/kaylion/sticks`: one message per row, at its time
since power-on (log_time and publish_time, ns), an object of the row's fields (integers as
logged, floats as read); the schema (`kaylion.<topic>`) lists every field with its type and
unit. `/kaylion/budget`: budget.json as one message at the first record's time. A metadata
record `kaylion` holds the flight number and its log layout. Written with the `mcap` package's
writer (its default chunking and zstd compression).
"""

from __future__ import annotations

import json
from typing import Any, BinaryIO

from mcap.writer import Writer

from tools.export import FlightLog, Topic
from tools.tables import time_order

__all__ = ["write_flight_mcap", "schema_of"]


def schema_of(topic: Topic) -> dict[str, Any]:
    """The JSON schema of a topic's messages."""
    dt = topic.data.dtype
    props = {name: {"type": "integer" if dt[name].kind in "iu" else "number",
                    "description": f"unit: {topic.units.get(name, '1')}"}
             for name in dt.names or ()}
    return {"title": f"kaylion.{topic.name}", "type": "object", "properties": props,
            "required": list(dt.names or ())}


def write_flight_mcap(log: FlightLog, out: BinaryIO) -> None:
    """The mcap form (module docstring)."""
    writer = Writer(out)
    writer.start(profile="", library="kaylion")
    channels = []
    for topic in log.topics:
        schema = writer.register_schema(name=f"kaylion.{topic.name}", encoding="jsonschema",
                                        data=json.dumps(schema_of(topic)).encode())
        channels.append(writer.register_channel(topic=f"/kaylion/{topic.name}",
                                                message_encoding="json", schema_id=schema))
    if log.budget is not None:
        schema = writer.register_schema(name="kaylion.budget", encoding="jsonschema",
                                        data=json.dumps({"title": "kaylion.budget",
                                                         "type": "object"}).encode())
        budget = writer.register_channel(topic="/kaylion/budget", message_encoding="json",
                                         schema_id=schema)
        first = int(log.topics[0].time_ns[0]) if len(log.topics[0].time_ns) else 0
        writer.add_message(budget, log_time=first, publish_time=first,
                           data=json.dumps(log.budget).encode())
    names = [t.data.dtype.names or () for t in log.topics]
    rows = [t.data.tolist() for t in log.topics]
    sequence = [0] * len(log.topics)
    for i, r in time_order([t.time_ns for t in log.topics]):
        t = int(log.topics[i].time_ns[r])
        writer.add_message(channels[i], log_time=t, publish_time=t, sequence=sequence[i],
                           data=json.dumps(dict(zip(names[i], rows[i][r], strict=True))).encode())
        sequence[i] += 1
    writer.add_metadata("kaylion", {"flight": str(log.flight), "log_layout": log.layout})
    writer.finish()
