"""Output transports: UDP (unicast / broadcast / multicast), a TCP server, a serial port.

Every transport has the same small interface (:class:`Output`):

- ``await start()``: open sockets / ports. Never raises for a network or port problem
  that may heal (unplugged adapter, unresolvable host at boot): it is counted, logged
  and retried every ``retry_s``. Bad arguments raise ValueError at construction.
- ``send(data: bytes) -> None``: queue one message (whole NMEA sentences or one JSON
  datagram). **Never blocks and never raises** on an I/O error: failures, drops and slow
  clients are counted in ``stats``. Must be called from the event loop thread.
- ``await close()``.
- ``stats``: an :class:`OutputStats` (``stats.as_dict()`` for the status datagram).

A message is always delivered whole or not at all, so a receiver never sees half a line.

:class:`RateLimiter` implements "output on every solution, at most ``max_hz``".
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import errno
import ipaddress
import math
import os
import socket
from abc import ABC, abstractmethod
from dataclasses import dataclass, fields
from typing import Any

import serial
import structlog

from navd.config import (
    MavlinkOutputConfig,
    OutputConfig,
    SerialOutputConfig,
    TcpServerOutputConfig,
    UdpOutputConfig,
)

log = structlog.get_logger("navd.outputs")


@dataclass
class OutputStats:
    """Counters of one output.

    ``sent``: messages handed to the OS (TCP: per client); ``bytes_sent``; ``dropped``:
    messages not sent (port closed, buffer full, would block); ``errors``: I/O errors;
    ``last_error``; TCP: ``clients`` connected now, ``clients_total`` accepted,
    ``clients_dropped`` disconnected for being too slow, ``clients_rejected`` over
    ``max_clients``; serial: ``reopens`` (successful opens after the first).
    """

    sent: int = 0
    bytes_sent: int = 0
    dropped: int = 0
    errors: int = 0
    last_error: str | None = None
    clients: int = 0
    clients_total: int = 0
    clients_dropped: int = 0
    clients_rejected: int = 0
    reopens: int = 0

    def as_dict(self) -> dict[str, Any]:
        """``dataclasses.asdict`` of it (every field a number, a string or None: no copy
        to make), without its recursion (once per status report and output)."""
        return {name: getattr(self, name) for name in _OUTPUT_STATS_FIELDS}

    def error(self, exc: BaseException | str) -> None:
        self.errors += 1
        self.last_error = exc if isinstance(exc, str) else f"{type(exc).__name__}: {exc}"


#: OutputStats's fields, in order (its as_dict)
_OUTPUT_STATS_FIELDS = tuple(f.name for f in fields(OutputStats))


class Output(ABC):
    """The interface every transport implements (see the module docstring)."""

    name: str = "output"

    def __init__(self) -> None:
        self.stats = OutputStats()

    @abstractmethod
    async def start(self) -> None: ...

    @abstractmethod
    def send(self, data: bytes) -> None: ...

    @abstractmethod
    async def close(self) -> None: ...


# --------------------------------------------------------------------------- rate limit


class RateLimiter:
    """Let through at most one message per ``1/max_hz`` slot of ``t_valid``.

    ``allow(t)`` is True for the first ``t`` in each slot ``floor(t * max_hz)``: a pure
    function of the sequence of ``t_valid`` values, aligned to whole UTC seconds (a 1 Hz
    limit outputs the first solution of every second), so a replay selects exactly the
    same solutions as the live run. With input at <= ``max_hz`` everything passes. If
    time goes backwards (replay restart, clock step) the limiter resets. ``max_hz`` None
    or 0 means no limit.
    """

    def __init__(self, max_hz: float | None) -> None:
        if max_hz is not None and not (max_hz >= 0 and math.isfinite(max_hz)):
            raise ValueError(f"max_hz must be a finite number >= 0 or None, got {max_hz!r}")
        self.max_hz = float(max_hz) if max_hz else None
        self._last_slot: int | None = None
        self.passed = 0
        self.suppressed = 0

    def allow(self, t: float) -> bool:
        if self.max_hz is None:
            self.passed += 1
            return True
        # the epsilon keeps t = k / max_hz (as a float, slightly below) in slot k
        slot = math.floor(t * self.max_hz + 1e-9)
        if self._last_slot is not None and slot == self._last_slot:
            self.suppressed += 1
            return False
        self._last_slot = slot
        self.passed += 1
        return True


# --------------------------------------------------------------------------- UDP


class UdpOutput(Output):
    """Send each message as one UDP datagram.

    ``host``/``port``: destination (unicast, a broadcast address such as
    ``192.168.1.255`` with ``broadcast=True``, or a multicast group such as
    ``239.192.0.1``). ``multicast_ttl``: hop limit for multicast (default 1 = the local
    subnet only); ``multicast_interface``: IPv4 address of the interface to send multicast
    from (default: the routing table's choice). ``bind_host``: local address to send from.
    ``retry_s``: how often to retry when the destination cannot be resolved.
    """

    name = "udp"

    @classmethod
    def from_config(cls, target: UdpOutputConfig) -> UdpOutput:
        return cls(
            target.host, target.port, broadcast=target.broadcast,
            multicast_ttl=target.multicast_ttl,
        )

    def __init__(
        self,
        host: str,
        port: int,
        broadcast: bool = False,
        multicast_ttl: int | None = None,
        multicast_interface: str | None = None,
        bind_host: str | None = None,
        retry_s: float = 5.0,
    ) -> None:
        super().__init__()
        if not 0 < int(port) < 65536:
            raise ValueError(f"UDP port must be 1..65535, got {port}")
        if multicast_ttl is not None and not 0 <= multicast_ttl <= 255:
            raise ValueError(f"multicast_ttl must be 0..255, got {multicast_ttl}")
        self.host, self.port = host, int(port)
        self.broadcast = bool(broadcast)
        self.multicast_ttl = multicast_ttl
        self.multicast_interface = multicast_interface
        self.bind_host = bind_host
        self.retry_s = float(retry_s)
        self._sock: socket.socket | None = None
        self._addr: Any = None
        self._retry: asyncio.TimerHandle | None = None
        self._retry_task: asyncio.Task[None] | None = None
        self._closed = False

    async def start(self) -> None:
        self._closed = False
        self._retry = None
        if self._sock is not None:
            return
        try:
            infos = await asyncio.get_running_loop().getaddrinfo(
                self.host, self.port, type=socket.SOCK_DGRAM
            )
            family, _, proto, _, addr = infos[0]
            sock = socket.socket(family, socket.SOCK_DGRAM, proto)
            try:
                self._configure(sock, family, str(addr[0]))
            except OSError:
                sock.close()
                raise
        except OSError as exc:
            self.stats.error(exc)
            log.warning("udp output not ready, retrying", host=self.host, port=self.port,
                        error=str(exc), retry_s=self.retry_s)
            self._schedule_retry()
            return
        self._sock, self._addr = sock, addr
        log.info("udp output ready", host=self.host, port=self.port, addr=str(addr[0]))

    def _configure(self, sock: socket.socket, family: int, ip: str) -> None:
        sock.setblocking(False)
        if self.bind_host is not None:
            sock.bind((self.bind_host, 0))
        if self.broadcast:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST, 1)
        if ipaddress.ip_address(ip.split("%")[0]).is_multicast:
            ttl = 1 if self.multicast_ttl is None else self.multicast_ttl
            if family == socket.AF_INET6:
                sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_HOPS, ttl)
            else:
                sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, ttl)
                sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
                if self.multicast_interface:
                    sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF,
                                    socket.inet_aton(self.multicast_interface))

    def _schedule_retry(self) -> None:
        if self._closed:
            return
        loop = asyncio.get_running_loop()

        def retry() -> None:
            self._retry_task = loop.create_task(self.start())  # keep a reference

        self._retry = loop.call_later(self.retry_s, retry)

    def send(self, data: bytes) -> None:
        if self._sock is None:
            self.stats.dropped += 1
            return
        try:
            self._sock.sendto(data, self._addr)
        except BlockingIOError:
            self.stats.dropped += 1
        except OSError as exc:  # ENETUNREACH, EMSGSIZE, ECONNREFUSED, ...
            if self.stats.errors == 0 or self.stats.last_error != _err(exc):
                log.warning("udp send failed", host=self.host, port=self.port, error=str(exc))
            self.stats.error(exc)
            self.stats.dropped += 1
        else:
            self.stats.sent += 1
            self.stats.bytes_sent += len(data)

    async def close(self) -> None:
        self._closed = True
        if self._retry is not None:
            self._retry.cancel()
        if self._retry_task is not None and not self._retry_task.done():
            self._retry_task.cancel()
        if self._sock is not None:
            self._sock.close()
            self._sock = None


def _err(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}"


# --------------------------------------------------------------------------- TCP


class TcpServerOutput(Output):
    """A TCP server (NMEA over TCP convention: port 10110) streaming to every client.

    Each client has a bounded send buffer (``max_buffer_bytes`` of user-space buffer on
    top of a kernel send buffer capped at ``sndbuf_bytes``). A client that lets its
    buffer fill up (not reading, or a dead link) is **disconnected** and counted in
    ``stats.clients_dropped``: its data would be stale anyway, and it can reconnect to
    get fresh data. The other clients and the daemon are never held up. Bytes clients
    send are read and discarded. ``port=0`` binds an ephemeral port (see
    :attr:`bound_port`).
    """

    name = "tcp_server"

    @classmethod
    def from_config(cls, target: TcpServerOutputConfig) -> TcpServerOutput:
        return cls(host=target.bind, port=target.port)

    def __init__(
        self,
        host: str = "0.0.0.0",
        port: int = 10110,
        max_buffer_bytes: int = 65536,
        max_clients: int = 32,
        sndbuf_bytes: int | None = 16384,
    ) -> None:
        super().__init__()
        if not 0 <= int(port) < 65536:
            raise ValueError(f"TCP port must be 0..65535, got {port}")
        if max_buffer_bytes <= 0 or max_clients <= 0:
            raise ValueError("max_buffer_bytes and max_clients must be > 0")
        self.host, self.port = host, int(port)
        self.max_buffer_bytes = int(max_buffer_bytes)
        self.max_clients = int(max_clients)
        self.sndbuf_bytes = sndbuf_bytes
        self._server: asyncio.Server | None = None
        self._clients: dict[asyncio.StreamWriter, str] = {}

    @property
    def bound_port(self) -> int | None:
        """The port actually bound (useful with ``port=0``), None before start."""
        if self._server is None or not self._server.sockets:
            return None
        return int(self._server.sockets[0].getsockname()[1])

    async def start(self) -> None:
        try:
            self._server = await asyncio.start_server(
                self._on_client, self.host, self.port, reuse_address=True
            )
        except OSError as exc:
            # a port in use or an address we do not have is a configuration error:
            # fail loudly rather than run without the output
            self.stats.error(exc)
            raise
        log.info("tcp output listening", host=self.host, port=self.bound_port)

    async def _on_client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        peer = str(writer.get_extra_info("peername"))
        if len(self._clients) >= self.max_clients:
            self.stats.clients_rejected += 1
            log.warning("tcp client rejected: too many clients", peer=peer,
                        max_clients=self.max_clients)
            writer.transport.abort()
            return
        sock = writer.get_extra_info("socket")
        if sock is not None:
            with contextlib.suppress(OSError):
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                if self.sndbuf_bytes:
                    sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, self.sndbuf_bytes)
        self._clients[writer] = peer
        self.stats.clients_total += 1
        self.stats.clients = len(self._clients)
        log.info("tcp client connected", peer=peer, clients=self.stats.clients)
        try:
            while await reader.read(4096):  # discard anything the client says
                pass
        except (OSError, asyncio.IncompleteReadError):
            pass
        finally:
            self._remove(writer, "disconnected")

    def _remove(self, writer: asyncio.StreamWriter, why: str) -> None:
        peer = self._clients.pop(writer, None)
        if peer is None:
            return
        writer.transport.abort()
        self.stats.clients = len(self._clients)
        log.info("tcp client " + why, peer=peer, clients=self.stats.clients)

    def send(self, data: bytes) -> None:
        if not self._clients:
            return
        for writer in list(self._clients):
            tr = writer.transport
            if tr.is_closing():
                self._remove(writer, "disconnected")
                continue
            if tr.get_write_buffer_size() + len(data) > self.max_buffer_bytes:
                self.stats.clients_dropped += 1
                self.stats.dropped += 1
                self._remove(writer, "dropped: too slow (send buffer full)")
                continue
            try:
                tr.write(data)
            except (OSError, RuntimeError) as exc:  # transport failed between checks
                self.stats.error(exc)
                self._remove(writer, "failed")
                continue
            self.stats.sent += 1
            self.stats.bytes_sent += len(data)

    async def close(self) -> None:
        for writer in list(self._clients):
            self._remove(writer, "closed by navd")
        if self._server is not None:
            self._server.close()
            with contextlib.suppress(Exception):
                await asyncio.wait_for(self._server.wait_closed(), 2.0)
            self._server = None


# --------------------------------------------------------------------------- serial


class SerialOutput(Output):
    """Write to a serial port (any pyserial ``serial_for_url`` URL or device path).

    Writes are non-blocking: bytes the port cannot take now wait in a buffer of at most
    ``max_buffer_bytes``, flushed when the fd becomes writable. When the buffer is full
    the *oldest whole messages* not yet started are dropped (counted): a display wants
    the latest position. On a write or open error the port is closed and reopened every
    ``reopen_s`` (USB adapters come back). Note the link capacity: ``baud / 10`` bytes/s
    for 8N1 (480 B/s at 4800 baud, about two GGA+RMC+ZDA sets per second).
    """

    name = "serial"

    @classmethod
    def from_config(cls, target: SerialOutputConfig) -> SerialOutput:
        return cls(target.url, baud=target.baud)

    def __init__(
        self,
        url: str,
        baud: int = 4800,
        reopen_s: float = 2.0,
        max_buffer_bytes: int = 4096,
    ) -> None:
        super().__init__()
        if baud <= 0 or max_buffer_bytes <= 0:
            raise ValueError("baud and max_buffer_bytes must be > 0")
        self.url, self.baud = url, int(baud)
        self.reopen_s = float(reopen_s)
        self.max_buffer_bytes = int(max_buffer_bytes)
        self._ser: Any = None
        self._fd: int | None = None
        self._queue: collections.deque[bytes] = collections.deque()
        self._head_off = 0  # bytes of _queue[0] already written
        self._pending = 0
        self._writer_on = False
        self._reopen: asyncio.TimerHandle | None = None
        self._opened_once = False
        self._closed = False
        self._loop: asyncio.AbstractEventLoop | None = None

    @property
    def is_open(self) -> bool:
        return self._ser is not None

    async def start(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._closed = False
        self._open()

    def _open(self) -> None:
        self._reopen = None
        if self._closed:
            return
        try:
            ser = serial.serial_for_url(self.url, baudrate=self.baud, timeout=0,
                                        write_timeout=0)
        except (OSError, serial.SerialException, ValueError) as exc:
            if self.stats.last_error != _err(exc):
                log.warning("serial output cannot open, retrying", url=self.url,
                            error=str(exc), retry_s=self.reopen_s)
            self.stats.error(exc)
            self._schedule_reopen()
            return
        self._ser = ser
        try:
            fd = ser.fileno()
            os.set_blocking(fd, False)
            self._fd = fd
        except (AttributeError, NotImplementedError, OSError, ValueError,
                serial.SerialException):
            self._fd = None  # a URL without an fd (rfc2217://): pyserial's own write
        if self._opened_once:
            self.stats.reopens += 1
        self._opened_once = True
        log.info("serial output open", url=self.url, baud=self.baud)

    def _schedule_reopen(self) -> None:
        if self._closed or self._loop is None or self._reopen is not None:
            return
        self._reopen = self._loop.call_later(self.reopen_s, self._open)

    def _fail(self, exc: BaseException) -> None:
        log.warning("serial output lost, reopening", url=self.url, error=str(exc),
                    retry_s=self.reopen_s)
        self.stats.error(exc)
        self.stats.dropped += len(self._queue)
        self._drop_port()
        self._schedule_reopen()

    def _drop_port(self) -> None:
        if self._writer_on and self._loop is not None and self._fd is not None:
            self._loop.remove_writer(self._fd)
        self._writer_on = False
        if self._ser is not None:
            with contextlib.suppress(Exception):
                self._ser.close()
        self._ser, self._fd = None, None
        self._queue.clear()
        self._head_off = self._pending = 0

    def send(self, data: bytes) -> None:
        if self._ser is None:
            self.stats.dropped += 1
            return
        if len(data) > self.max_buffer_bytes:
            self.stats.dropped += 1
            return
        self._queue.append(bytes(data))
        self._pending += len(data)
        # make room by dropping the oldest whole messages that have not started
        while self._pending > self.max_buffer_bytes and len(self._queue) > 1:
            idx = 1 if self._head_off else 0
            old = self._queue[idx]
            del self._queue[idx]
            self._pending -= len(old)
            self.stats.dropped += 1
        if not self._writer_on:
            self._flush()

    def _flush(self) -> None:
        while self._queue and self._ser is not None:
            head = self._queue[0]
            chunk = head[self._head_off:]
            try:
                if self._fd is not None:
                    n = os.write(self._fd, chunk)
                else:
                    n = self._ser.write(chunk) or 0
            except (BlockingIOError, serial.SerialTimeoutException):
                n = 0  # the port cannot take more now; wait until writable
            except (OSError, serial.SerialException) as exc:
                if getattr(exc, "errno", None) == errno.EINTR:
                    continue
                self._fail(exc)
                return
            self.stats.bytes_sent += n
            self._pending -= n
            if n < len(chunk):
                self._head_off += n
                self._want_writable()
                return
            self._queue.popleft()
            self._head_off = 0
            self.stats.sent += 1
        if self._writer_on and self._loop is not None and self._fd is not None:
            self._loop.remove_writer(self._fd)
        self._writer_on = False

    def _want_writable(self) -> None:
        if self._writer_on or self._loop is None:
            return
        self._writer_on = True
        if self._fd is None:  # no fd to wait on: retry soon
            self._loop.call_later(0.01, self._retry_flush)
            return
        self._loop.add_writer(self._fd, self._flush)

    def _retry_flush(self) -> None:
        self._writer_on = False
        self._flush()

    async def close(self) -> None:
        self._closed = True
        if self._reopen is not None:
            self._reopen.cancel()
            self._reopen = None
        self._drop_port()


# --------------------------------------------------------------------------- TCP client


class TcpClientOutput(Output):
    """A TCP client to ``host:port`` (a MAVLink router's TCP server): connects, and
    reconnects every ``retry_s`` after a refusal or a lost connection (counted,
    ``reopens``). While not connected, messages are dropped (counted). What the server
    sends is read and discarded. A message the socket buffer cannot take whole (more than
    ``max_buffer_bytes`` waiting) is dropped."""

    name = "tcp_client"

    def __init__(self, host: str, port: int, retry_s: float = 1.0,
                 max_buffer_bytes: int = 65536) -> None:
        super().__init__()
        if not 0 < int(port) < 65536:
            raise ValueError(f"TCP port must be 1..65535, got {port}")
        self.host, self.port = host, int(port)
        self.retry_s = float(retry_s)
        self.max_buffer_bytes = int(max_buffer_bytes)
        self._writer: asyncio.StreamWriter | None = None
        self._task: asyncio.Task[None] | None = None
        self._opened_once = False

    async def start(self) -> None:
        self._task = asyncio.get_running_loop().create_task(self._run())

    async def _run(self) -> None:
        while True:
            try:
                reader, writer = await asyncio.open_connection(self.host, self.port)
            except OSError as exc:
                if self.stats.last_error != _err(exc):
                    log.warning("tcp output cannot connect, retrying", host=self.host,
                                port=self.port, error=str(exc), retry_s=self.retry_s)
                self.stats.error(exc)
                await asyncio.sleep(self.retry_s)
                continue
            if self._opened_once:
                self.stats.reopens += 1
            self._opened_once = True
            self._writer = writer
            log.info("tcp output connected", host=self.host, port=self.port)
            try:
                while await reader.read(4096):  # what the router sends us: discarded
                    pass
            except OSError as exc:
                self.stats.error(exc)
            self._writer = None
            writer.transport.abort()
            log.warning("tcp output lost, reconnecting", host=self.host, port=self.port)
            await asyncio.sleep(self.retry_s)

    def send(self, data: bytes) -> None:
        w = self._writer
        if w is None or w.transport.is_closing():
            self.stats.dropped += 1
            return
        if w.transport.get_write_buffer_size() + len(data) > self.max_buffer_bytes:
            self.stats.dropped += 1
            return
        try:
            w.transport.write(data)
        except (OSError, RuntimeError) as exc:
            self.stats.error(exc)
            self.stats.dropped += 1
            return
        self.stats.sent += 1
        self.stats.bytes_sent += len(data)

    async def close(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await self._task
        if self._writer is not None:
            self._writer.transport.abort()
            self._writer = None


# --------------------------------------------------------------------------- MAVLink


class MavlinkOutput(Output):
    """The link to a MAVLink router or autopilot (``MavlinkOutputConfig.url``): UDP
    (``udp://host:port``, each frame one datagram), a TCP client (``tcp://host:port``) or a
    serial port (anything else: a device path or pyserial URL, at ``baud``), the
    transports above. ``stats`` are the inner transport's."""

    name = "mavlink"

    @classmethod
    def from_config(cls, target: MavlinkOutputConfig) -> MavlinkOutput:
        return cls(target.url, baud=target.baud)

    def __init__(self, url: str, baud: int = 115200) -> None:
        super().__init__()
        self.url = url
        inner: Output
        if url.startswith(("udp://", "tcp://")):
            host, _, port = url.split("://", 1)[1].rpartition(":")
            host = host.strip("[]")
            inner = UdpOutput(host, int(port)) if url.startswith("udp") else TcpClientOutput(
                host, int(port))
        else:
            inner = SerialOutput(url, baud=baud)
        self.inner = inner
        self.stats = inner.stats

    async def start(self) -> None:
        await self.inner.start()

    def send(self, data: bytes) -> None:
        self.inner.send(data)

    async def close(self) -> None:
        await self.inner.close()


#: the config's ``transport`` -> transport class (built from the target by ``from_config``)
TRANSPORTS: dict[
    str, type[UdpOutput] | type[TcpServerOutput] | type[SerialOutput] | type[MavlinkOutput]
] = {
    "udp": UdpOutput,
    "tcp_server": TcpServerOutput,
    "serial": SerialOutput,
    "mavlink": MavlinkOutput,
}


def build_output(target: OutputConfig) -> Output:
    """The transport of one configured output target."""
    cls: Any = TRANSPORTS[target.transport]
    out: Output = cls.from_config(target)
    return out
