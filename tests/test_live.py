"""The live Foxglove view: foxglove-sdk's WebSocket server on loopback, streaming the first env's
scene and scalars while a rollout worker drives (a Foxglove client's view of it, over the
foxglove.sdk.v1 protocol)."""

import asyncio
import json
import socket
import struct
import threading

import aiohttp
import pytest

from takead.actors.rollout import RolloutSpec, RolloutWorker, slot_routes
from takead.config import RolloutConfig
from takead.errors import InputError
from takead.policy.checkpoint import load_checkpoint


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def _watch(url: str, seen: dict, ready: threading.Event, stop: threading.Event) -> None:
    """Subscribe to every advertised channel and count the message frames per topic."""
    async with aiohttp.ClientSession() as session, session.ws_connect(url, protocols=["foxglove.sdk.v1"]) as ws:
        topics: dict[int, str] = {}
        while not stop.is_set():
            try:
                msg = await ws.receive(timeout=0.5)
            except TimeoutError:
                continue
            if msg.type == aiohttp.WSMsgType.TEXT:
                doc = json.loads(msg.data)
                if doc.get("op") == "advertise":
                    for c in doc["channels"]:
                        topics[c["id"]] = c["topic"]
                        seen.setdefault("channels", {})[c["topic"]] = c
                    await ws.send_str(json.dumps({"op": "subscribe", "subscriptions": [
                        {"id": cid, "channelId": cid} for cid in topics]}))
                    ready.set()
            elif msg.type == aiohttp.WSMsgType.BINARY and msg.data[0] == 0x01:  # message data
                sub = struct.unpack_from("<I", msg.data, 1)[0]
                seen.setdefault("frames", {}).setdefault(topics[sub], []).append(bytes(msg.data[13:]))
            elif msg.type in (aiohttp.WSMsgType.CLOSED, aiohttp.WSMsgType.ERROR):
                break


def test_a_live_view_streams_the_first_env_to_a_foxglove_client(tiny_ckpt):
    port = _free_port()
    cfg = RolloutConfig(envs=1, live_view=port)
    w = RolloutWorker("actor-0", load_checkpoint(tiny_ckpt), RolloutSpec(cfg), 1,
                      slot_routes(0, 1, cfg))
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=5):
            pass  # listening on loopback
        seen, ready, stop = {}, threading.Event(), threading.Event()
        client = threading.Thread(target=lambda: asyncio.run(_watch(f"ws://127.0.0.1:{port}", seen, ready, stop)))
        client.start()
        assert ready.wait(30), "the server never advertised its channels"
        w.run(30)
        stop.set()
        client.join(30)
    finally:
        w.close()
    assert {"/takead/scene", "/takead/scalars"} <= set(seen["channels"])
    assert seen["channels"]["/takead/scene"]["schemaName"] == "foxglove.SceneUpdate"
    frames = seen["frames"]
    assert len(frames["/takead/scene"]) >= 20 and len(frames["/takead/scalars"]) >= 20
    from foxglove.messages import SceneUpdate
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    pool = descriptor_pool.DescriptorPool()
    for f in descriptor_pb2.FileDescriptorSet.FromString(SceneUpdate.get_schema().data).file:
        pool.Add(f)
    scene_cls = message_factory.GetMessageClass(pool.FindMessageTypeByName("foxglove.SceneUpdate"))
    first, last = (scene_cls.FromString(frames["/takead/scene"][k]) for k in (0, -1))
    assert "lanes" in {e.id for e in first.entities} and first.deletions[0].type == 1  # a new episode: a clean view
    assert {"plan/expert", "plan/policy", "state"} <= {e.id for e in last.entities}
    row = json.loads(frames["/takead/scalars"][-1])
    assert {"speed", "policy_throttle", "expert_throttle", "policy_top1_traj", "driver"} <= set(row)


def test_only_the_first_actor_serves_and_a_bad_port_is_refused(tiny_ckpt):
    cfg = RolloutConfig(envs=1, live_view=_free_port())
    w = RolloutWorker("actor-1", load_checkpoint(tiny_ckpt), RolloutSpec(cfg), 1,
                      slot_routes(1, 2, cfg))
    assert w.live is None
    with pytest.raises(InputError, match="live_view = 70000: must be a port number"):
        RolloutConfig(live_view=70000)


def test_eval_streams_the_route_it_drives(capsys):
    from takead.app.cli import main

    port = _free_port()
    seen, ready, stop = {}, threading.Event(), threading.Event()
    result = {}

    def evaluate():
        result["code"] = main(["eval", "--policy", "idm", "--routes", "1", "--workers", "1", "--quiet",
                               "--live-view", str(port)])

    runner = threading.Thread(target=evaluate)
    runner.start()
    for _ in range(100):  # the server starts with the command
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
            break
        except OSError:
            runner.join(0.1)
    client = threading.Thread(target=lambda: asyncio.run(_watch(f"ws://127.0.0.1:{port}", seen, ready, stop)))
    client.start()
    runner.join(300)
    stop.set()
    client.join(30)
    printed = capsys.readouterr()
    assert result["code"] == 0 and f"live view: open ws://127.0.0.1:{port}" in printed.out + printed.err
    assert {"/takead/scene", "/takead/scalars"} <= set(seen["channels"]) and seen.get("frames", {}).get("/takead/scene")
