"""The rosbridge v2 protocol half of the simulated PR2: a WebSocket server speaking JSON.

``RosbridgeServer`` serves the part of rosbridge v2 a rosbridge client (roslibpy) uses:
``advertise``, ``unadvertise``, ``publish``, ``subscribe`` (``throttle_rate`` honoured;
``queue_length`` accepted, only the newest message is kept), ``unsubscribe``,
``call_service`` (``/rosapi/get_time``, ``/rosapi/topics``, ``/rosapi/services`` and the
robot's own), ``set_level``; it sends ``publish``, ``service_response`` and ``status``.
Anything else gets an error ``status``, and so does JSON that cannot be parsed or is
nested too deeply. A robot (``grc.backends.pr2.simulator.SimPR2``) subclasses it and fills
in the hooks at the end of the class: the topics it offers and listens to, its service
calls, its background tasks. websockets is imported only when serving starts.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import json
import logging
import math
import threading
import time
from typing import Any

from grc.core.errors import BackendError

LOG = logging.getLogger("grc.backends.pr2.simulator")

SEND_TIMEOUT = 5.0  # s: a client that cannot take a message this long is dropped
LEVELS = ("none", "error", "warning", "info")
ROSAPI = ("/rosapi/get_time", "/rosapi/topics", "/rosapi/services")


class Refused(Exception):
    """A command the simulated PR2 will not carry out (answered with an error status)."""


class Client:
    """One WebSocket connection: its subscriptions, advertisements and status level."""

    def __init__(self, ws, number: int):
        self.ws = ws
        self.number = number
        self.subs: dict[str, dict[str, float]] = {}  # topic -> {subscription id: throttle s}
        self.last_sent: dict[str, float] = {}
        self.advertised: dict[str, str] = {}
        self.level = "error"

    def wants(self, topic: str, now: float) -> bool:
        subs = self.subs.get(topic)
        if not subs:
            return False
        throttle = min(subs.values())
        return throttle <= 0 or now - self.last_sent.get(topic, -math.inf) >= throttle


class RosbridgeServer:
    """A rosbridge v2 server (module docstring); subclasses are the robot.

    Subclasses set, before serving: ``_offers`` and ``_listens`` (topic -> type),
    ``_latched`` (topic -> a function giving its newest message, sent on subscribe),
    ``_services`` (every service name, for ``/rosapi/services``).
    """

    def __init__(self):
        self.received: collections.deque = collections.deque(maxlen=10_000)
        self.port: int | None = None
        self._offers: dict[str, str] = {}
        self._listens: dict[str, str] = {}
        self._latched: dict[str, Any] = {}
        self._services: tuple[str, ...] = ROSAPI
        self._clients: set[Client] = set()
        self._n_clients = 0
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._wake: asyncio.Event | None = None
        self._killed = False
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None

    # ---------------------------------------------------------------- running

    def serve_forever(self, host: str = "127.0.0.1", port: int = 9090, ready=None) -> None:
        """Serve in this thread until interrupted; ``ready(port)`` is called once listening."""
        try:
            asyncio.run(self._main(host, port, ready))
        except OSError as e:
            raise BackendError(f"simulated PR2: cannot listen on {host}:{port}: {e.strerror or e}") from None
        finally:
            self._finish()

    def start(self, host: str = "127.0.0.1", port: int = 0, timeout: float = 10.0) -> int:
        """Serve in a background thread; returns the bound port (``port=0``: any free one)."""

        def run():
            try:
                asyncio.run(self._main(host, port, None))
            except BaseException as e:  # noqa: BLE001 - reported to the starting thread
                self._error = e
                self._ready.set()

        self._thread = threading.Thread(target=run, name="simpr2", daemon=True)
        self._thread.start()
        if not self._ready.wait(timeout) or self.port is None:
            self.stop()
            why = self._error or f"not listening after {timeout:g} s"
            raise BackendError(f"simulated PR2: cannot listen on {host}:{port}: {why}")
        return self.port

    def stop(self, timeout: float = 5.0) -> None:
        """Close every connection and stop serving. Idempotent."""
        self._signal(kill=False)
        if self._thread is not None:
            self._thread.join(timeout)
        self._finish()

    def kill(self, timeout: float = 5.0) -> None:
        """Drop every connection at once (no close handshake) and stop: a crashed robot."""
        self._signal(kill=True)
        if self._thread is not None:
            self._thread.join(timeout)
        self._finish()

    def _signal(self, kill: bool) -> None:
        loop, stop = self._loop, self._stop
        if loop is None or stop is None or loop.is_closed():
            return

        def act():
            if kill:
                self._killed = True
                for c in list(self._clients):
                    transport = getattr(c.ws, "transport", None)
                    if transport is not None:
                        transport.abort()
            stop.set()

        with contextlib.suppress(RuntimeError):  # the loop closed meanwhile
            loop.call_soon_threadsafe(act)

    def _finish(self) -> None:
        """Called once when serving stops (the robot releases what it holds)."""

    async def _main(self, host: str, port: int, ready) -> None:
        from websockets.asyncio.server import serve

        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        self._wake = asyncio.Event()
        async with serve(self._handle, host, port, compression=None, close_timeout=2, ping_interval=None) as server:
            self.port = int(server.sockets[0].getsockname()[1])
            if host not in ("127.0.0.1", "localhost", "::1"):
                LOG.warning("simulated PR2: serving beyond this machine on %s", host)
            LOG.info("simulated PR2 serving rosbridge v2 on ws://%s:%d (listening on %s, offering %s)",
                     host, self.port, ", ".join(self._listens), ", ".join(self._offers))
            tasks = [asyncio.create_task(c) for c in self._robot_tasks()]
            self._ready.set()
            if ready is not None:
                ready(self.port)
            try:
                await self._stop.wait()
            finally:
                if self._killed:
                    for c in list(self._clients):
                        transport = getattr(c.ws, "transport", None)
                        if transport is not None:
                            transport.abort()
                    self._clients.clear()
                self._wake.set()  # the controller sees the stop
                for t in tasks:
                    t.cancel()
                await asyncio.wait(tasks, timeout=2.0)
        LOG.info("simulated PR2 stopped")

    # ---------------------------------------------------------------- connections

    async def _handle(self, ws) -> None:
        from websockets.exceptions import ConnectionClosed

        self._n_clients += 1
        client = Client(ws, self._n_clients)
        self._clients.add(client)
        LOG.info("simulated PR2: client %d connected from %s", client.number, ws.remote_address)
        try:
            async for raw in ws:
                await self._on_message(client, raw)
        except ConnectionClosed:
            pass
        finally:
            self._clients.discard(client)
            LOG.info("simulated PR2: client %d disconnected", client.number)

    async def _send(self, client: Client, text: str) -> None:
        from websockets.exceptions import ConnectionClosed

        if client not in self._clients:
            return
        try:
            async with asyncio.timeout(SEND_TIMEOUT):
                await client.ws.send(text)
        except (ConnectionClosed, TimeoutError, OSError):
            self._clients.discard(client)
            transport = getattr(client.ws, "transport", None)
            if transport is not None:
                transport.abort()

    async def _status(self, client: Client | None, level: str, msg: str, ident: str = "") -> None:
        """Send a ``status`` message to ``client`` (None: everyone) if its level allows."""
        (LOG.error if level == "error" else LOG.warning)("simulated PR2: %s", msg)
        message = {"op": "status", "level": level, "msg": msg}
        if ident:
            message["id"] = ident
        text = json.dumps(message)
        for c in [client] if client is not None else list(self._clients):
            if c.level != "none" and LEVELS.index(level) <= LEVELS.index(c.level):
                await self._send(c, text)

    async def _publish(self, topic: str, msg: dict) -> None:
        now = time.monotonic()
        targets = [c for c in list(self._clients) if c.wants(topic, now)]
        if not targets:
            return
        text = json.dumps({"op": "publish", "topic": topic, "msg": msg})
        for c in targets:
            c.last_sent[topic] = now
            await self._send(c, text)

    def _subscribed(self, topic: str) -> bool:
        return any(c.subs.get(topic) for c in self._clients)

    # ---------------------------------------------------------------- protocol

    async def _on_message(self, client: Client, raw) -> None:
        if isinstance(raw, bytes):
            await self._status(client, "error", "binary (CBOR) messages are not supported; send JSON text")
            return
        try:
            message = json.loads(raw)
        except ValueError as e:
            await self._status(client, "error", f"not valid JSON: {e}")
            return
        except RecursionError:  # e.g. 200k nested lists: refused like bad JSON, no traceback
            await self._status(client, "error", "JSON nested too deeply")
            return
        if not isinstance(message, dict) or not isinstance(message.get("op"), str):
            await self._status(client, "error", "a rosbridge message must be a JSON object with a string 'op'")
            return
        self.received.append(message)
        op = message["op"]
        ident = message.get("id", "")
        ident = str(ident) if isinstance(ident, (str, int)) else ""
        handler = {
            "advertise": self._op_advertise, "unadvertise": self._op_unadvertise, "publish": self._op_publish,
            "subscribe": self._op_subscribe, "unsubscribe": self._op_unsubscribe,
            "call_service": self._op_call_service, "set_level": self._op_set_level,
        }.get(op)
        if handler is None:
            await self._status(client, "error", f"operation {op!r} is not supported by the simulated PR2", ident)
            return
        try:
            await handler(client, message, ident)
        except Refused as e:
            await self._status(client, "error", str(e), ident)

    @staticmethod
    def _field(message: dict, name: str, kind: type = str, required: bool = True):
        value = message.get(name)
        if value is None and not required:
            return None
        if kind is int and isinstance(value, bool) or not isinstance(value, kind):
            raise Refused(f"{message.get('op')}: field {name!r} must be a {kind.__name__}, got {value!r}")
        return value

    def _type_of(self, topic: str) -> str | None:
        return self._offers.get(topic) or self._listens.get(topic)

    async def _op_advertise(self, client, message, ident) -> None:
        topic, kind = self._field(message, "topic"), self._field(message, "type")
        known = self._type_of(topic)
        if known is not None and known != kind:
            raise Refused(f"advertise: {topic} has type {known}, not {kind}")
        client.advertised[topic] = kind

    async def _op_unadvertise(self, client, message, ident) -> None:
        topic = self._field(message, "topic")
        if client.advertised.pop(topic, None) is None:
            await self._status(client, "warning", f"unadvertise: {topic} was not advertised", ident)

    async def _op_publish(self, client, message, ident) -> None:
        topic = self._field(message, "topic")
        msg = self._field(message, "msg", dict)
        if topic in self._listens:
            self._on_robot_topic(client, topic, msg, ident)
        elif topic in client.advertised or topic in self._offers:
            if topic in self._offers:
                raise Refused(f"publish: {topic} is published by the robot, not by clients")
            await self._publish(topic, msg)  # relay to other subscribers, as rosbridge would
        else:
            raise Refused(f"publish: topic {topic} does not exist (advertise it first)")

    async def _op_subscribe(self, client, message, ident) -> None:
        topic = self._field(message, "topic")
        kind = self._field(message, "type", required=False)
        throttle = self._field(message, "throttle_rate", int, required=False) or 0
        queue_length = self._field(message, "queue_length", int, required=False) or 0
        compression = self._field(message, "compression", required=False) or "none"
        if throttle < 0 or queue_length < 0:
            raise Refused("subscribe: throttle_rate and queue_length must be >= 0")
        if compression != "none":
            raise Refused(f"subscribe: compression {compression!r} is not supported (only 'none')")
        known = self._type_of(topic)
        if known is None and not any(topic in c.advertised for c in self._clients):
            await self._status(client, "warning", f"subscribe: no one publishes {topic} yet", ident)
        elif kind is not None and known is not None and known != kind:
            raise Refused(f"subscribe: {topic} has type {known}, not {kind}")
        client.subs.setdefault(topic, {})[ident or f"subscribe:{topic}"] = throttle / 1000.0
        if topic in self._latched:  # latched: the newest message at once
            client.last_sent.pop(topic, None)
            if client.wants(topic, time.monotonic()):
                client.last_sent[topic] = time.monotonic()
                await self._send(client, json.dumps({"op": "publish", "topic": topic, "msg": self._latched[topic]()}))

    async def _op_unsubscribe(self, client, message, ident) -> None:
        topic = self._field(message, "topic")
        subs = client.subs.get(topic, {})
        if ident:
            subs.pop(ident, None)
        else:
            subs.clear()
        if not subs:
            client.subs.pop(topic, None)

    async def _op_set_level(self, client, message, ident) -> None:
        level = self._field(message, "level")
        if level not in LEVELS:
            raise Refused(f"set_level: level must be one of {', '.join(LEVELS)}, got {level!r}")
        client.level = level

    async def _op_call_service(self, client, message, ident) -> None:
        service = self._field(message, "service")
        args = message.get("args")
        if service == "/rosapi/get_time":
            t = time.time()
            secs = int(t)
            await self._respond(client, service, ident, True, {"time": {"secs": secs, "nsecs": int((t - secs) * 1e9)}})
        elif service == "/rosapi/topics":
            topics = {**self._offers, **self._listens}
            await self._respond(client, service, ident, True, {"topics": list(topics), "types": list(topics.values())})
        elif service == "/rosapi/services":
            await self._respond(client, service, ident, True, {"services": list(self._services)})
        elif not await self._robot_service(client, service, args, ident):
            await self._respond(client, service, ident, False, f"service {service} does not exist on the simulated PR2")

    async def _respond(self, client: Client, service: str, ident: str, ok: bool, values: Any) -> None:
        message = {"op": "service_response", "service": service, "values": values, "result": ok}
        if ident:
            message["id"] = ident
        await self._send(client, json.dumps(message))

    # ---------------------------------------------------------------- what a robot provides

    def _robot_tasks(self) -> list:
        """Coroutines to run while serving (controllers, publishers)."""
        return []

    def _on_robot_topic(self, client: Client, topic: str, msg: dict, ident: str) -> None:
        """A client published ``msg`` on ``topic``, one the robot listens to."""
        raise Refused(f"publish: {topic} is not handled")

    async def _robot_service(self, client: Client, service: str, args: Any, ident: str) -> bool:
        """Answer a robot service call; False if ``service`` is not the robot's."""
        return False
