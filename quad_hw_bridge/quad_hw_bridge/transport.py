"""ZeroMQ sockets of the link, with the options a control link needs, and CURVE security.

Pattern: the DAQ side binds a PUB socket (states) and a PULL socket (commands); the learning
computer connects a SUB and a PUSH socket. Connect-side sockets reconnect by themselves when
the DAQ program restarts. Queues are kept short (an old sample is worthless), LINGER is 0 (a
closing socket never blocks or delivers stale commands later), the PUSH socket only queues
to completed connections (IMMEDIATE), and ZMTP heartbeats notice a dead peer whose TCP
connection did not close (a pulled cable).

The SUB socket's queue has no limit (RCVHWM 0), so libzmq keeps reading the connection even
while the application does not read (hw_bridge still starting, a stalled thread); the link
(:meth:`quad_hw_bridge.link.DaqLink.poll`) keeps only the newest :data:`HWM` frames of what
waited. With a bounded queue a full queue stops the reading; the peer's heartbeats are then
not seen, the heartbeat timeout drops the connection, and on the reconnect libzmq 4.3.5 can
abort the process with ``Assertion failed: _input_stopped (src/stream_engine_base.cpp)``
(zeromq/libzmq 3937). An unlimited queue is never full, and it never sends the "write
activated" command that goes stale (its low-water mark is 0). ZMQ_CONFLATE would do the same
with one frame, but it loses every frame a briefly late reader would have got from a queue,
and it breaks multi-part messages apart. The DAQ side's PULL is a bound socket: a connection
dropped by its heartbeat ends with its own session, so the reconnect race does not apply,
and it keeps its bounded queue.

CURVE (off by default): the DAQ side is the CURVE server with its secret key; the client
knows the server's public key and has its own key pair. With ``clients_dir`` set, a ZAP
handler admits only the client public keys found there; handshakes it refuses are reported
through the socket monitor (:data:`zmq.EVENT_HANDSHAKE_FAILED_AUTH`).

Known weakness (libzmq 4.3.5, as shipped in pyzmq 27.3): while a refused client keeps
reconnecting and an admitted one is exchanging frames at the same time, libzmq can abort
the DAQ process on an internal assertion (``_input_stopped``, stream_engine_base.cpp), a
known upstream ZAP race. The motors then stop by the hardware watchdog (nidaqmx backend);
CURVE stays off by default and the robot's link is a private cable.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import zmq
import zmq.auth
from zmq.auth.thread import ThreadAuthenticator

HWM = 8
RECONNECT_IVL_MS = 50
RECONNECT_IVL_MAX_MS = 500
HEARTBEAT_IVL_MS = 100
HEARTBEAT_TIMEOUT_MS = 400


class CurveKeyError(ValueError):
    """A CURVE key file that is missing or not a ZeroMQ certificate."""


def load_public_key(path: str | Path) -> bytes:
    """The public key of a ZeroMQ certificate file (``.key`` or ``.key_secret``).

    Raises:
        CurveKeyError: if the file is missing or holds no public key.
    """
    public, _ = _load(path)
    return public


def load_key_pair(path: str | Path) -> tuple[bytes, bytes]:
    """(public, secret) from a ``.key_secret`` certificate file.

    Raises:
        CurveKeyError: if the file is missing or holds no secret key.
    """
    public, secret = _load(path)
    if not secret:
        raise CurveKeyError(f"{path} holds no secret key: pass the .key_secret file, not the public .key")
    return public, secret


def _load(path: str | Path) -> tuple[bytes, bytes | None]:
    p = Path(path)
    if not p.is_file():
        raise CurveKeyError(f"CURVE key file {p} does not exist; "
                            "make keys with python -m quad_hw_bridge.curve_keys DIR")
    try:
        public, secret = zmq.auth.load_certificate(str(p))
    except (ValueError, OSError) as exc:
        raise CurveKeyError(f"{p} is not a ZeroMQ certificate: {exc}") from None
    if not public:
        raise CurveKeyError(f"{p} holds no public key")
    return public, secret


@dataclass(frozen=True)
class ServerCurve:
    """CURVE settings of the DAQ side: its key pair file and the allowed clients' folder."""

    secret_file: str
    clients_dir: str = ""


@dataclass(frozen=True)
class ClientCurve:
    """CURVE settings of the learning computer: its key pair and the server's public key."""

    secret_file: str
    server_public_file: str


class ServerSockets:
    """The DAQ side's PUB (states) and PULL (commands) sockets, plus a monitor of PULL.

    Args:
        ctx: the ZeroMQ context.
        state_endpoint: bind address of the PUB socket.
        command_endpoint: bind address of the PULL socket.
        curve: CURVE settings, or None for a plain link.

    Raises:
        zmq.ZMQError: if an address cannot be bound (in use, or not an address of this machine).
        CurveKeyError: if a key file is bad.
    """

    def __init__(self, ctx: zmq.Context, state_endpoint: str, command_endpoint: str,
                 curve: ServerCurve | None = None) -> None:
        self._auth: ThreadAuthenticator | None = None
        self.pub = ctx.socket(zmq.PUB)
        self.pull = ctx.socket(zmq.PULL)
        for s in (self.pub, self.pull):
            s.setsockopt(zmq.LINGER, 0)
            s.setsockopt(zmq.HEARTBEAT_IVL, HEARTBEAT_IVL_MS)
            s.setsockopt(zmq.HEARTBEAT_TIMEOUT, HEARTBEAT_TIMEOUT_MS)
        self.pub.setsockopt(zmq.SNDHWM, HWM)
        self.pull.setsockopt(zmq.RCVHWM, HWM * 4)
        try:
            if curve is not None:
                public, secret = load_key_pair(curve.secret_file)
                self._auth = ThreadAuthenticator(ctx)
                self._auth.start()
                if curve.clients_dir:
                    if not Path(curve.clients_dir).is_dir():
                        raise CurveKeyError(f"curve_clients_dir {curve.clients_dir} is not a folder")
                    self._auth.configure_curve(domain="*", location=str(curve.clients_dir))
                else:
                    self._auth.configure_curve(domain="*", location=zmq.auth.CURVE_ALLOW_ANY)
                for s in (self.pub, self.pull):
                    s.curve_secretkey = secret
                    s.curve_publickey = public
                    s.curve_server = True
            self.monitor = self.pull.get_monitor_socket(
                zmq.EVENT_ACCEPTED | zmq.EVENT_DISCONNECTED | zmq.EVENT_HANDSHAKE_FAILED_AUTH
                | zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL | zmq.EVENT_HANDSHAKE_FAILED_NO_DETAIL)
            self.pub_monitor = self.pub.get_monitor_socket(
                zmq.EVENT_HANDSHAKE_FAILED_AUTH | zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL
                | zmq.EVENT_HANDSHAKE_FAILED_NO_DETAIL)
            self.pub.bind(state_endpoint)
            self.pull.bind(command_endpoint)
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        for name in ("monitor", "pub_monitor"):
            sock = getattr(self, name, None)
            if sock is not None:
                sock.close(0)
        for s in (self.pull, self.pub):
            try:
                s.disable_monitor()
            except zmq.ZMQError:
                pass
            s.close(0)
        if self._auth is not None:
            self._auth.stop()
            self._auth = None


class ClientSockets:
    """The learning computer's SUB (states) and PUSH (commands) sockets.

    Raises:
        CurveKeyError: if a key file is bad.
    """

    def __init__(self, ctx: zmq.Context, state_endpoint: str, command_endpoint: str,
                 curve: ClientCurve | None = None) -> None:
        self.sub = ctx.socket(zmq.SUB)
        self.push = ctx.socket(zmq.PUSH)
        for s in (self.sub, self.push):
            s.setsockopt(zmq.LINGER, 0)
            s.setsockopt(zmq.RECONNECT_IVL, RECONNECT_IVL_MS)
            s.setsockopt(zmq.RECONNECT_IVL_MAX, RECONNECT_IVL_MAX_MS)
            s.setsockopt(zmq.HEARTBEAT_IVL, HEARTBEAT_IVL_MS)
            s.setsockopt(zmq.HEARTBEAT_TIMEOUT, HEARTBEAT_TIMEOUT_MS)
        # No limit: a full SUB queue would stop libzmq reading the connection (see above).
        # Set before connect.
        self.sub.setsockopt(zmq.RCVHWM, 0)
        self.sub.setsockopt(zmq.SUBSCRIBE, b"")
        self.push.setsockopt(zmq.SNDHWM, HWM)
        self.push.setsockopt(zmq.IMMEDIATE, 1)
        try:
            if curve is not None:
                public, secret = load_key_pair(curve.secret_file)
                server_public = load_public_key(curve.server_public_file)
                for s in (self.sub, self.push):
                    s.curve_secretkey = secret
                    s.curve_publickey = public
                    s.curve_serverkey = server_public
            self.sub.connect(state_endpoint)
            self.push.connect(command_endpoint)
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        self.sub.close(0)
        self.push.close(0)


def create_keys(folder: str | Path) -> dict[str, Path]:
    """Make a server and a client key pair in ``folder`` (public ``.key``, secret ``.key_secret``).

    The client's public key is also copied into ``folder/clients/`` (the folder to pass as
    ``curve_clients_dir``). Returns the paths by role.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    server_public, server_secret = zmq.auth.create_certificates(str(folder), "server")
    client_public, client_secret = zmq.auth.create_certificates(str(folder), "client")
    clients = folder / "clients"
    clients.mkdir(exist_ok=True)
    allowed = clients / Path(client_public).name
    allowed.write_bytes(Path(client_public).read_bytes())
    return {"server_public": Path(server_public), "server_secret": Path(server_secret),
            "client_public": Path(client_public), "client_secret": Path(client_secret), "clients_dir": clients}
