"""A Foxglove WebSocket client for the live-view test: connects to a `maglev`
live view, checks that each channel is advertised as JSON with a JSON Schema,
subscribes to the channels named on the command line, decodes N messages of each
and prints a JSON summary (per topic: messages decoded, the schema's title and
properties, the first and last message).

    python3 foxglove_client.py ws://127.0.0.1:8765 N /maglev/truth /maglev/command ...
"""

import asyncio
import json
import struct
import sys

import websockets


async def main(url, n, topics):
    async with websockets.connect(url, subprotocols=["foxglove.sdk.v1"], max_size=None) as ws:
        channels = {}
        server_info = None
        # Text frames first: serverInfo, then the channels' advertisements.
        while not all(t in channels for t in topics):
            msg = json.loads(await asyncio.wait_for(ws.recv(), 20))
            if msg.get("op") == "serverInfo":
                server_info = msg
            elif msg.get("op") == "advertise":
                for c in msg["channels"]:
                    channels[c["topic"]] = c
        subs = []
        for i, t in enumerate(topics):
            subs.append({"id": i + 1, "channelId": channels[t]["id"]})
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
        got = {t: [] for t in topics}
        while any(len(v) < n for v in got.values()):
            frame = await asyncio.wait_for(ws.recv(), 20)
            if isinstance(frame, str):
                continue
            if frame[0] != 0x01:
                continue
            sub_id, log_time = struct.unpack_from("<IQ", frame, 1)
            topic = topics[sub_id - 1]
            # A faster channel may reach N first: keep exactly N of each.
            if len(got[topic]) >= n:
                continue
            got[topic].append({"log_time": log_time, "msg": json.loads(frame[13:])})
        out = {"server": server_info.get("name") if server_info else None, "topics": {}}
        for t in topics:
            c = channels[t]
            schema = json.loads(c["schema"])
            out["topics"][t] = {
                "encoding": c["encoding"],
                "schema_encoding": c.get("schemaEncoding"),
                "schema_title": schema.get("title"),
                "properties": sorted(schema.get("properties", {}).keys()),
                "decoded": len(got[t]),
                "first": got[t][0],
                "last": got[t][-1],
            }
        print(json.dumps(out))


if __name__ == "__main__":
    asyncio.run(main(sys.argv[1], int(sys.argv[2]), sys.argv[3:]))
