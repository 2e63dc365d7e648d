"""A Policy that asks a remote openpi-protocol server (``forceu serve`` or openpi's ``serve_policy.py``).

Protocol (openpi-client's): after the websocket handshake the server sends one msgpack frame of metadata; then
each observation goes as one binary msgpack-numpy frame and comes back as one frame of the action dict, to which
the server adds ``server_timing`` (``infer_ms``, ...). A text frame is an error report (a traceback); after a
policy failure the server closes with code 1011 (INTERNAL_ERROR).

What this client adds to openpi's: connect and call timeouts, reconnection (a lost connection — server
restarted, network drop — is reopened within ``reconnect_timeout_s`` and the same observation sent again once),
the round-trip time of every call (``latencies_s``, and ``latency_s`` in each reply, so the runner can store it
in the episode record), and ``reset()`` forwarded to servers that advertise it in their metadata
(``forceu serve`` does; plain openpi servers get nothing, as with openpi's own client).
"""

from __future__ import annotations

import inspect
import time
from typing import Any
from urllib.parse import urlsplit

import websockets.exceptions
import websockets.sync.client

from scenarios.policies import codec
from twin.errors import ForceuError
from twin.spec import public_observation

RESET_CONTROL = "__forceu_ctrl__"  # key of the control frame {"__forceu_ctrl__": "reset"} (forceu servers only)
MESSAGE_TOO_BIG = 1009
INTERNAL_ERROR = 1011
# websockets >= 17 warns unless a direct (non-reconnecting) connection is asked for explicitly; older ones lack it.
CONNECT_COMPAT = {"legacy": True} if "legacy" in inspect.signature(websockets.sync.client.connect).parameters else {}


class RemotePolicyError(ForceuError, ConnectionError):
    """The remote policy server cannot be reached, refused a frame, or reported a failure (message says which)."""


class RemotePolicyTimeout(RemotePolicyError, TimeoutError):
    """The remote policy server did not answer within the call timeout."""


def check_url(url: str) -> None:
    """Refuse a remote policy URL that is not ``ws://host:port`` (or ``wss://``) with a port in 1-65535.

    Raises:
        RemotePolicyError: naming the URL and what is wrong with it.
    """
    parts = urlsplit(url)
    if parts.scheme not in ("ws", "wss") or not parts.hostname:
        raise RemotePolicyError(f"remote policy URL must look like ws://host:port, got {url!r}")
    try:
        port = parts.port
    except ValueError:
        port = -1
    if port is not None and not 1 <= port <= 65535:
        raise RemotePolicyError(f"remote policy URL {url!r}: the port must be a number in 1-65535, like "
                                "ws://127.0.0.1:8000")


def _close_code(exc: websockets.exceptions.ConnectionClosed) -> int | None:
    return exc.rcvd.code if exc.rcvd is not None else None


class RemotePolicy:
    """Policy client of an openpi websocket server.

    Args:
        url: ``ws://host:port`` (or ``wss://``).
        connect_timeout_s: how long the first connection may take, retries included [s].
        call_timeout_s: how long one ``infer`` may wait for its reply [s].
        reconnect_timeout_s: how long to try to reopen a lost connection before giving up [s].
        max_reply_bytes: largest reply frame accepted (None: no limit, as openpi's client).
        api_key: sent as ``Authorization: Api-Key <key>``, as openpi's client does.
        proxy: HTTP/SOCKS proxy for the connection (None: connect directly; True: from the environment).

    Attributes:
        metadata: what the server sent on connect. latencies_s: round-trip time of each call since the last
        ``reset`` [s]. server_timings: the ``server_timing`` dict of each reply. reconnects: connections reopened.

    Raises:
        RemotePolicyError: no server answered within ``connect_timeout_s``.
    """

    privileged = False  # remote policies get the public observation only

    def __init__(self, url: str, connect_timeout_s: float = 10.0, call_timeout_s: float = 10.0,
                 reconnect_timeout_s: float = 10.0, max_reply_bytes: int | None = 64 * 2**20,
                 api_key: str | None = None, proxy: str | bool | None = None):
        check_url(url)
        self.url = url
        self.connect_timeout_s, self.call_timeout_s = float(connect_timeout_s), float(call_timeout_s)
        self.reconnect_timeout_s = float(reconnect_timeout_s)
        self.max_reply_bytes, self.proxy = max_reply_bytes, proxy
        self._headers = {"Authorization": f"Api-Key {api_key}"} if api_key else None
        self.latencies_s: list[float] = []
        self.server_timings: list[dict[str, Any]] = []
        self.reconnects = 0
        self.metadata: dict[str, Any] = {}
        self._ws: websockets.sync.client.ClientConnection | None = None
        self._connect(self.connect_timeout_s)

    @property
    def controller(self) -> str | None:
        """The controller the server's policy runs on (announced by ``forceu serve``; None: not announced)."""
        value = (self.metadata.get("forceu") or {}).get("controller")
        return value if isinstance(value, str) else None

    @property
    def replan_steps(self) -> int | None:
        """Executed steps per chunk the server's policy expects (announced by ``forceu serve``), else None."""
        value = (self.metadata.get("forceu") or {}).get("replan_steps")
        return value if isinstance(value, int) and value >= 1 else None

    # ----------------------------------------------------------------------------------------- connection
    def _connect(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        delay_s, last_error = 0.05, None
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise RemotePolicyError(f"no policy server answered at {self.url} within {timeout_s:g} s "
                                        f"({last_error}); start one with `forceu serve --policy NAME --port PORT`")
            try:
                ws = websockets.sync.client.connect(
                    self.url, compression=None, max_size=self.max_reply_bytes, open_timeout=remaining,
                    additional_headers=self._headers, proxy=self.proxy, close_timeout=1.0, **CONNECT_COMPAT)
            except (OSError, TimeoutError, EOFError, websockets.exceptions.WebSocketException) as exc:
                # a refused or dropped connection, or a server dying mid-handshake (InvalidMessage, a
                # ConnectionClosedError): try again until the deadline
                last_error = f"{type(exc).__name__}: {exc}"
                time.sleep(min(delay_s, max(deadline - time.monotonic(), 0)))
                delay_s = min(delay_s * 2, 0.5)
                continue
            try:
                metadata = codec.unpackb(ws.recv(timeout=max(deadline - time.monotonic(), 0.1)))
            except (websockets.exceptions.ConnectionClosed, TimeoutError, codec.CodecError) as exc:
                ws.close()
                last_error = f"no metadata frame: {type(exc).__name__}: {exc}"
                continue
            self._ws, self.metadata = ws, metadata if isinstance(metadata, dict) else {"value": metadata}
            return

    def _drop(self) -> None:
        if self._ws is not None:
            self._ws.close()
            self._ws = None

    def close(self) -> None:
        """Close the connection (a later ``infer`` reopens it)."""
        self._drop()

    def __enter__(self) -> RemotePolicy:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def required_keys(self) -> tuple[str, ...] | None:
        """Observation keys the served policy needs, when the server says (forceu servers do)."""
        keys = self.metadata.get("required_keys")
        return None if keys is None else tuple(keys)

    # ------------------------------------------------------------------------------------------ exchange
    def _exchange(self, payload: bytes) -> Any:
        """Send one frame and return the reply frame, reopening a lost connection once."""
        for attempt in (0, 1):
            if self._ws is None:
                self._connect(self.reconnect_timeout_s)
                self.reconnects += 1
            try:
                self._ws.send(payload)
            except websockets.exceptions.ConnectionClosed:
                self._ws = None  # closed before this call (server restarted, idle drop): reopen and resend
                continue
            try:
                reply = self._ws.recv(timeout=self.call_timeout_s)
            except TimeoutError as exc:
                self._drop()  # a late reply would be taken for the next call's
                raise RemotePolicyTimeout(f"policy server at {self.url} sent no reply within "
                                          f"{self.call_timeout_s:g} s") from exc
            except websockets.exceptions.ConnectionClosed as exc:
                self._ws = None
                code = _close_code(exc)
                if code == MESSAGE_TOO_BIG:
                    raise RemotePolicyError(f"policy server at {self.url} refused a {len(payload)}-byte frame "
                                            f"as too big (close code 1009): {exc.rcvd.reason}") from exc
                if code == INTERNAL_ERROR or attempt:
                    raise RemotePolicyError(f"policy server at {self.url} closed the connection: {exc}") from exc
                continue
            if isinstance(reply, str):
                self._drop()  # openpi servers close after an error report; start the next call afresh
            return reply
        raise RemotePolicyError(f"policy server at {self.url} keeps closing the connection")

    def _guarded_exchange(self, payload: bytes) -> Any:
        """``_exchange``, with any websocket failure it does not handle itself (a server killed mid-frame)
        reported as a RemotePolicyError instead of the library's exception."""
        try:
            return self._exchange(payload)
        except (EOFError, websockets.exceptions.WebSocketException) as exc:
            self._ws = None
            raise RemotePolicyError(f"policy server at {self.url} went away: {type(exc).__name__}: {exc}") from exc

    def infer(self, obs: dict[str, Any]) -> dict[str, Any]:
        """Send the public observation, return the server's reply plus ``latency_s`` (round trip [s]).

        Raises:
            RemotePolicyError: the server reported an error (its traceback is in the message), refused the frame,
                or could not be reached again within ``reconnect_timeout_s``.
            RemotePolicyTimeout: no reply within ``call_timeout_s``.
        """
        start = time.perf_counter()
        payload = codec.packb(public_observation(obs))
        limit = self.metadata.get("max_frame_bytes")
        if isinstance(limit, int) and len(payload) > limit:
            raise RemotePolicyError(f"observation frame of {len(payload)} bytes exceeds the limit of {limit} bytes "
                                    f"of the policy server at {self.url} (forceu serve --max-frame-bytes)")
        reply = self._guarded_exchange(payload)
        if isinstance(reply, str):
            raise RemotePolicyError(f"policy server at {self.url} reported an error:\n{reply}")
        try:
            result = codec.unpackb(reply)
        except codec.CodecError as exc:
            raise RemotePolicyError(f"policy server at {self.url} sent a malformed reply: {exc}") from exc
        if not isinstance(result, dict):
            raise RemotePolicyError(f"policy server at {self.url} replied with a {type(result).__name__}, "
                                    "expected a dict with 'actions'")
        latency_s = time.perf_counter() - start
        self.latencies_s.append(latency_s)
        self.server_timings.append(result.get("server_timing") or {})
        result["latency_s"] = latency_s
        return result

    def reset(self) -> None:
        """Clear the per-episode latencies; ask the server to reset its policy if it supports that."""
        self.latencies_s, self.server_timings = [], []
        if "reset" not in (self.metadata.get("forceu") or {}).get("controls", ()):
            return
        reply = self._guarded_exchange(codec.packb({RESET_CONTROL: "reset"}))
        if isinstance(reply, str):
            raise RemotePolicyError(f"policy server at {self.url} failed to reset:\n{reply}")
