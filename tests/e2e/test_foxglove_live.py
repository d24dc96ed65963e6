"""`quadsitl --foxglove`: the flight is served live over the Foxglove WebSocket protocol."""

from __future__ import annotations

import asyncio
import json
import struct

import pytest
import websockets

from tests.e2e.stack import Stack, free_port

pytestmark = pytest.mark.e2e


async def _first_pose(url: str, timeout_s: float = 30.0) -> dict:
    async with websockets.connect(
        url, subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"], max_size=None
    ) as ws:
        channels: dict[int, dict] = {}
        async with asyncio.timeout(timeout_s):
            while True:
                frame = await ws.recv()
                if isinstance(frame, str):
                    msg = json.loads(frame)
                    if msg.get("op") == "advertise":
                        for ch in msg["channels"]:
                            channels[ch["id"]] = ch
                            if ch["topic"] == "/sim/pose":
                                sub = {"id": 1, "channelId": ch["id"]}
                                await ws.send(
                                    json.dumps({"op": "subscribe", "subscriptions": [sub]})
                                )
                    continue
                if frame[0] == 1:  # message data: opcode, subscription id, log time, payload
                    _sub_id, _log_time = struct.unpack_from("<IQ", frame, 1)
                    return json.loads(frame[13:])


def test_launcher_serves_the_pose_live_to_a_websocket_client(tmp_path):
    port = free_port()
    stack = Stack(tmp_path, speed="1", extra_args=["--foxglove", f"127.0.0.1:{port}"]).start()
    try:
        pose = asyncio.run(_first_pose(f"ws://127.0.0.1:{port}"))
    finally:
        stack.stop()
    assert pose["frame_id"]
    assert set(pose["pose"]["position"]) == {"x", "y", "z"}
    q = pose["pose"]["orientation"]
    assert abs(q["x"] ** 2 + q["y"] ** 2 + q["z"] ** 2 + q["w"] ** 2 - 1.0) < 1e-3
