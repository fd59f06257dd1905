#!/usr/bin/env python3
"""A Foxglove WebSocket client for the tests (the `websocket-client` package, and `rosbags` to
decode CDR): connects to ws://127.0.0.1:PORT, lists the advertised channels, subscribes to the
corrected pose and prints the first one decoded, as JSON: its channel list, joint names,
positions and stamp.

Usage: foxglove_client.py PORT [TIMEOUT_S]
"""

import json
import struct
import sys
import time

import websocket
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

POSE_TOPIC = "/armpose/joint_states"


def main():
    port = int(sys.argv[1])
    timeout = float(sys.argv[2]) if len(sys.argv) > 2 else 60.0
    deadline = time.time() + timeout
    ws = None
    while ws is None:
        try:
            ws = websocket.create_connection(
                f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"], timeout=5
            )
        except OSError:
            if time.time() > deadline:
                raise
            time.sleep(0.5)
    channels = {}
    subscribed = None
    while time.time() < deadline:
        try:
            frame = ws.recv()
        except websocket.WebSocketTimeoutException:
            continue
        if isinstance(frame, str):
            msg = json.loads(frame)
            if msg.get("op") == "advertise":
                for c in msg["channels"]:
                    channels[c["id"]] = c
                pose = [c for c in channels.values() if c["topic"] == POSE_TOPIC]
                if pose and subscribed is None:
                    subscribed = pose[0]
                    ws.send(json.dumps({
                        "op": "subscribe",
                        "subscriptions": [{"id": 1, "channelId": subscribed["id"]}],
                    }))
            continue
        if frame[0] != 1 or subscribed is None:
            continue  # not message data
        sub_id, log_time = struct.unpack_from("<IQ", frame, 1)
        payload = bytes(frame[13:])
        store = get_typestore(Stores.EMPTY)
        store.register(get_types_from_msg(subscribed["schema"], subscribed["schemaName"]))
        js = store.deserialize_cdr(payload, subscribed["schemaName"])
        print(json.dumps({
            "topics": sorted(c["topic"] for c in channels.values()),
            "encoding": subscribed["encoding"],
            "schema_encoding": subscribed.get("schemaEncoding"),
            "names": list(js.name),
            "positions": [float(p) for p in js.position],
            "stamp_ns": js.header.stamp.sec * 1_000_000_000 + js.header.stamp.nanosec,
            "log_time_ns": log_time,
        }))
        ws.close()
        return 0
    print("no pose within the time", file=sys.stderr)
    return 1


if __name__ == "__main__":
    sys.exit(main())
