"""A minimal Foxglove WebSocket client (protocol v1), for the viz node's tests and benchmark.

It does what the Foxglove app does with a live connection, no more: the handshake (subprotocol
``foxglove.sdk.v1``, the name foxglove-sdk's server accepts), the server's ``serverInfo``,
``advertise``/``unadvertise`` of channels, ``subscribe``/``unsubscribe`` by topic, and the binary
message data frames (opcode 0x01: subscription id uint32 LE, log time uint64 LE ns, payload),
kept per topic. Runs its asyncio loop on a thread of its own; needs the ``websockets`` package.

    with FoxgloveClient("ws://127.0.0.1:8765") as c:
        c.wait(lambda: "/herd/map" in c.channels, 10)
        c.subscribe("/herd/map")
        c.wait(lambda: c.messages.get("/herd/map"), 10)

A subscription sent within a fraction of a millisecond of its channel's advertisement can be
refused by the SDK ("Unknown channel ID"); the client waits ``subscribe_delay_s`` after an
advertisement and re-sends a refused subscription.
"""

from __future__ import annotations

import asyncio
import json
import re
import struct
import threading
import time
from collections import defaultdict

SUBPROTOCOLS = ("foxglove.sdk.v1",)
MESSAGE_DATA = 0x01
_UNKNOWN = re.compile(r"Unknown channel ID: (\d+)")


class FoxgloveClient:
    def __init__(self, url: str, subscribe_all: bool = False, subscribe_delay_s: float = 0.02,
                 keep: bool = True, connect_timeout_s: float = 10.0) -> None:
        self.url = url
        self.subscribe_all = subscribe_all
        self.subscribe_delay_s = subscribe_delay_s
        self.keep = keep
        self.server_info: dict | None = None
        self.subprotocol: str | None = None
        self.channels: dict[str, dict] = {}            # topic -> advertised channel
        self.messages: dict[str, list] = defaultdict(list)  # topic -> [(log_time_ns, payload)]
        self.counts: dict[str, int] = defaultdict(int)
        self.statuses: list[dict] = []
        self.error: BaseException | None = None
        self._wanted: set[str] = set()
        self._subs: dict[int, str] = {}                # subscription id -> topic
        self._by_topic: dict[str, int] = {}
        self._next_id = 1
        self._lock = threading.Lock()
        self._loop = asyncio.new_event_loop()
        self._ws = None
        self._stop = None
        self._thread = threading.Thread(target=self._run, name="foxglove-client", daemon=True)
        self._thread.start()
        if not self.wait(lambda: self.server_info is not None or self.error is not None, connect_timeout_s):
            self.close()
            raise TimeoutError(f"no serverInfo from {url} within {connect_timeout_s} s")
        if self.error is not None:
            err = self.error
            self.close()
            raise ConnectionError(f"cannot connect to {url}: {err}") from err

    # -- public --------------------------------------------------------------------------
    def wait(self, predicate, timeout: float, poll: float = 0.01) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            time.sleep(poll)
        return bool(predicate())

    def subscribe(self, *topics: str) -> None:
        with self._lock:
            self._wanted.update(topics)
        self._call(self._sync_subscriptions())

    def unsubscribe(self, *topics: str) -> None:
        with self._lock:
            self._wanted.difference_update(topics)
            ids = [self._by_topic.pop(t) for t in topics if t in self._by_topic]
            for i in ids:
                self._subs.pop(i, None)
        if ids:
            self._call(self._send({"op": "unsubscribe", "subscriptionIds": ids}))

    def close(self) -> None:
        if self._loop.is_running() and self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(timeout=5.0)

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- the loop ------------------------------------------------------------------------
    def _call(self, coro) -> None:
        fut = asyncio.run_coroutine_threadsafe(coro, self._loop)
        fut.result(timeout=10.0)

    async def _send(self, obj: dict) -> None:
        if self._ws is not None:
            await self._ws.send(json.dumps(obj))

    async def _sync_subscriptions(self, delay: float = 0.0) -> None:
        if delay:
            await asyncio.sleep(delay)
        new = []
        with self._lock:
            for topic in sorted(self._wanted | (set(self.channels) if self.subscribe_all else set())):
                ch = self.channels.get(topic)
                if ch is None or topic in self._by_topic:
                    continue
                sid = self._next_id
                self._next_id += 1
                self._subs[sid] = topic
                self._by_topic[topic] = sid
                new.append({"id": sid, "channelId": ch["id"]})
        if new:
            await self._send({"op": "subscribe", "subscriptions": new})

    def _run(self) -> None:
        asyncio.set_event_loop(self._loop)
        try:
            self._loop.run_until_complete(self._main())
        except BaseException as err:  # noqa: BLE001 (reported through .error)
            self.error = err
        finally:
            self._loop.close()

    async def _main(self) -> None:
        import websockets

        self._stop = asyncio.Event()
        async with websockets.connect(self.url, subprotocols=list(SUBPROTOCOLS), max_size=None,
                                      open_timeout=10) as ws:
            self._ws = ws
            self.subprotocol = ws.subprotocol
            reader = asyncio.ensure_future(self._read(ws))
            stopper = asyncio.ensure_future(self._stop.wait())
            done, _ = await asyncio.wait({reader, stopper}, return_when=asyncio.FIRST_COMPLETED)
            for task in (reader, stopper):
                task.cancel()
            if reader in done and reader.exception() is not None:
                raise reader.exception()

    async def _read(self, ws) -> None:
        async for frame in ws:
            if isinstance(frame, bytes):
                if frame and frame[0] == MESSAGE_DATA and len(frame) >= 13:
                    sid, log_time = struct.unpack_from("<IQ", frame, 1)
                    topic = self._subs.get(sid)
                    if topic is not None:
                        self.counts[topic] += 1
                        if self.keep:
                            self.messages[topic].append((log_time, bytes(frame[13:])))
                continue
            msg = json.loads(frame)
            op = msg.get("op")
            if op == "serverInfo":
                self.server_info = msg
            elif op == "advertise":
                with self._lock:
                    for ch in msg.get("channels", []):
                        self.channels[ch["topic"]] = ch
                asyncio.ensure_future(self._sync_subscriptions(self.subscribe_delay_s))
            elif op == "unadvertise":
                with self._lock:
                    gone = set(msg.get("channelIds", []))
                    for topic in [t for t, ch in self.channels.items() if ch["id"] in gone]:
                        self.channels.pop(topic)
                        sid = self._by_topic.pop(topic, None)
                        self._subs.pop(sid, None)
            elif op == "status":
                self.statuses.append(msg)
                m = _UNKNOWN.search(str(msg.get("message", "")))
                if m:  # refused: a subscription that raced its advertisement; send it again
                    with self._lock:
                        cid = int(m.group(1))
                        for topic in [t for t, ch in self.channels.items() if ch["id"] == cid]:
                            sid = self._by_topic.pop(topic, None)
                            self._subs.pop(sid, None)
                    asyncio.ensure_future(self._sync_subscriptions(self.subscribe_delay_s))
