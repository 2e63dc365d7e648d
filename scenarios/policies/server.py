"""Serve a Policy over the openpi websocket protocol (what ``forceu serve`` runs).

Per connection: the server sends one msgpack frame of metadata, then answers each binary msgpack-numpy
observation frame with the policy's reply plus ``server_timing`` (``infer_ms``: time in ``policy.infer``;
``prev_total_ms``: receive-to-sent time of the previous call on this connection), as openpi's server does.
``GET /healthz`` answers 200 ``OK``; other paths proceed to the websocket handshake.

Failures, and where this server differs from openpi's:

* the policy raises (or its reply cannot be encoded): the traceback goes to the client as a text frame and the
  connection is closed with 1011 (INTERNAL_ERROR), as openpi does; the server keeps serving other connections.
* a malformed frame (a text frame, not msgpack, not a map, a refused dtype such as object arrays, an
  inconsistent array): openpi would treat it like a policy failure and close; here it is answered with a text
  frame ``malformed frame: ...`` and the connection stays open (openpi's client raises on any text frame, so an
  openpi client sees the error either way).
* a frame over ``max_frame_bytes``: the websocket layer refuses it before reading it and closes the connection
  with 1009 (MESSAGE_TOO_BIG); the limit is also sent in the metadata so clients can check before sending.
  (openpi's server has no limit.)

* the policy's reply is not a dict or holds a non-finite number (NaN, inf: finite but huge inputs can make a
  network produce them): it is not sent; the client gets the text frame ``policy failure: policy NAME returned
  non-finite values ...`` and the connection is closed with 1011, openpi's error path.

Observations are validated before the policy sees them (``scenarios.policies.frames``): every key the policy
reads (its ``required_keys``, else the spec's public keys) must be present, and each spec key must have its
dtype and shape (state float (12,), force float (6,), finite, converted to float32; images uint8 (H, W, 3), the
ultrasound uint8 (H, W), of the sizes the policy announces in its metadata, else 8-1024 px a side; the prompt a
str). A frame that fails is answered with a text frame ``invalid observation: ...`` (the connection stays open),
never with the policy's NaN actions. A frame with ``__forceu_ctrl__`` other than the reset control alone is
answered ``invalid control frame: ...``. A connection that sends nothing for ``idle_timeout_s`` is closed
(1000, "idle"), so idle clients do not hold a thread each; the twin's client reopens a closed connection on its
next call.

A policy that reads privileged keys (the classical scanners ``hybrid``, ``admittance``, ``expert``) is refused:
remote clients only ever send the public observation, so it could not run (see docs/plugins.md).

One policy serves all connections; calls are serialised by a lock (policies need not be thread-safe), so serve
one episode at a time for stateful policies. The control frame ``{"__forceu_ctrl__": "reset"}`` (advertised in
the metadata under ``forceu.controls``) calls ``policy.reset()`` and is answered ``{"__ack__": "reset"}``.
"""

from __future__ import annotations

import http
import logging
import threading
import time
import traceback
from typing import Any

import numpy as np
import websockets.exceptions
import websockets.sync.server

from scenarios.policies import codec
from scenarios.policies.frames import (OBSERVATION_LAYOUT, check_observation_frame, control_problem,  # noqa: F401
                                      observation_problem, reply_problem, sizes_of)
from scenarios.policies.registry import default_controller
from scenarios.policies.remote import INTERNAL_ERROR, RESET_CONTROL
from twin import spec
from twin.errors import ForceuError, UsageError
from twin.spec import ACTION_DIM, POLICY_HZ, Policy, policy_attr

logger = logging.getLogger(__name__)
DEFAULT_MAX_FRAME_BYTES = 16 * 2**20  # 16 MiB: two 224×224 RGB images are 0.3 MB; a twin observation ~0.05 MB
PROTOCOL_VERSION = 1
DEFAULT_IDLE_TIMEOUT_S = 60.0  # a connection silent this long is closed (0 or None: never)
IDLE_CLOSE = 1000  # normal closure: the client may reconnect at will


class PolicyReplyError(ForceuError, ValueError):
    """A reply the server refuses to send (not a dict, or non-finite numbers); the client gets the message."""


class PrivilegedPolicyError(UsageError):
    """A policy that reads privileged observation keys, which no remote client sends; it cannot be served."""


def _healthz(connection: websockets.sync.server.ServerConnection, request: Any) -> Any:
    if request.path.split("?")[0] == "/healthz":
        return connection.respond(http.HTTPStatus.OK, "OK\n")
    return None


class PolicyServer:
    """Websocket server of one policy.

    Args:
        policy: the Policy to serve.
        host: interface to bind (loopback by default; bind 0.0.0.0 only on a trusted network: there is no
            authentication).
        port: TCP port (0: any free port; read ``port`` after ``start``).
        max_frame_bytes: largest observation frame accepted [bytes].
        metadata: extra entries for the metadata frame sent on connect.
        name: policy name reported in the metadata.
        idle_timeout_s: close a connection that sends nothing for this long [s] (0 or None: never).

    Raises:
        PrivilegedPolicyError: the policy reads privileged keys (remote clients never send them).

    Attributes:
        calls: observations answered; rejected: malformed frames answered with an error; failures: policy
        failures (connection closed with 1011).
    """

    def __init__(self, policy: Policy, host: str = "127.0.0.1", port: int = 8000,
                 max_frame_bytes: int = DEFAULT_MAX_FRAME_BYTES, metadata: dict[str, Any] | None = None,
                 name: str | None = None, idle_timeout_s: float | None = DEFAULT_IDLE_TIMEOUT_S):
        if max_frame_bytes < 1024:
            raise UsageError(f"max_frame_bytes must be >= 1024, got {max_frame_bytes}")
        if not 0 <= int(port) <= 65535:
            raise UsageError(f"port {port}: must be a number in 0-65535 (0: any free port)")
        if idle_timeout_s is not None and not idle_timeout_s >= 0:
            raise UsageError(f"idle timeout {idle_timeout_s}: must be >= 0 s (0: never)")
        self.name = name or type(policy).__name__
        keys = policy_attr(policy, "required_keys")
        if policy_attr(policy, "privileged"):
            hidden = [k for k in keys or () if k.startswith(spec.PRIVILEGED_PREFIX)] or ["the simulator's truth"]
            raise PrivilegedPolicyError(
                f"{self.name} reads privileged observation keys ({', '.join(hidden)}), which remote clients never "
                f"send, so it cannot be served; run it locally (forceu run --policy {self.name}) or serve a policy "
                "of the public observation (vla:PATH, module:Class)")
        self.policy, self.host, self.port = policy, host, int(port)
        self.max_frame_bytes = int(max_frame_bytes)
        self.idle_timeout_s = float(idle_timeout_s) if idle_timeout_s else None
        self.required_keys = None if keys is None else tuple(keys)
        self.metadata: dict[str, Any] = {
            "policy": self.name, "action_dim": ACTION_DIM, "policy_hz": POLICY_HZ,
            "max_frame_bytes": self.max_frame_bytes,
            "forceu": {"protocol": PROTOCOL_VERSION, "controls": ["reset"]},
        }
        if keys is not None:
            self.metadata["required_keys"] = list(keys)
        # how the policy is meant to run, so a remote client uses the same rule as a local one
        self.metadata["forceu"]["controller"] = default_controller(policy)
        replan = policy_attr(policy, "replan_steps")
        if isinstance(replan, int) and replan >= 1:
            self.metadata["forceu"]["replan_steps"] = replan
        if isinstance(policy_attr(policy, "metadata"), dict):
            self.metadata.update(policy.metadata)
        self.metadata.update(metadata or {})
        self.sizes = sizes_of(self.metadata)  # image sizes the policy reads, when it announces them
        self.calls = self.rejected = self.failures = 0
        self._lock = threading.Lock()
        self._server: websockets.sync.server.Server | None = None
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        """``ws://host:port`` of the bound server."""
        return f"ws://{self.host}:{self.port}"

    def bind(self) -> PolicyServer:
        """Open the listening socket (``port`` is then the bound port); return self."""
        if self._server is None:
            self._server = websockets.sync.server.serve(
                self._handle, self.host, self.port, compression=None, max_size=self.max_frame_bytes,
                process_request=_healthz)
            self.port = self._server.socket.getsockname()[1]
        return self

    def serve_forever(self) -> None:
        """Bind (unless ``start`` did) and serve until ``shutdown`` is called from another thread."""
        self.bind()
        logger.info("serving %s on %s", self.name, self.url)
        self._server.serve_forever()

    def start(self) -> PolicyServer:
        """Bind now and serve on a daemon thread; return self (``port`` is the bound port)."""
        self.bind()
        self._thread = threading.Thread(target=self._server.serve_forever, daemon=True, name="policy-server")
        self._thread.start()
        return self

    def shutdown(self) -> None:
        """Stop accepting connections, close open ones (1001 going away) and wait for their handlers."""
        if self._server is not None:
            self._server.shutdown()
            if self._thread is not None:
                self._thread.join(timeout=5.0)
            self._server, self._thread = None, None

    def __enter__(self) -> PolicyServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.shutdown()

    # ------------------------------------------------------------------------------------------ handler
    def _reject(self, ws: Any, peer: Any, reason: str, what: str = "malformed frame") -> None:
        self.rejected += 1
        logger.warning("%s from %s: %s", what, peer, reason)
        ws.send(f"{what}: {reason}")

    def _answer(self, obs: dict[str, Any], prev_total_ms: float | None) -> bytes:
        if RESET_CONTROL in obs:  # control_problem let only {"__forceu_ctrl__": "reset"} through
            with self._lock:
                self.policy.reset()
            return codec.packb({"__ack__": "reset"})
        with self._lock:
            start = time.monotonic()
            action = self.policy.infer(obs)
            infer_ms = (time.monotonic() - start) * 1e3
            self.calls += 1
        problem = reply_problem(action)
        if problem is not None:
            raise PolicyReplyError(f"policy {self.name} {problem}")
        reply = dict(action)
        reply["server_timing"] = {"infer_ms": infer_ms}
        if prev_total_ms is not None:
            reply["server_timing"]["prev_total_ms"] = prev_total_ms
        return codec.packb(reply)

    def _handle(self, ws: websockets.sync.server.ServerConnection) -> None:
        peer = ws.remote_address  # the socket may be gone when the connection is closed
        logger.info("connection from %s", peer)
        prev_total_ms = None
        try:
            ws.send(codec.packb(self.metadata))
            while True:
                try:
                    frame = ws.recv(timeout=self.idle_timeout_s)
                except TimeoutError:
                    logger.info("closing the connection from %s: idle for %g s", peer, self.idle_timeout_s)
                    ws.close(IDLE_CLOSE, f"idle for {self.idle_timeout_s:g} s")
                    return
                start = time.monotonic()
                if isinstance(frame, str):
                    self._reject(ws, peer, "text frame; send a binary msgpack-numpy frame")
                    continue
                try:
                    obs = codec.unpackb(frame)
                except codec.CodecError as exc:
                    self._reject(ws, peer, str(exc))
                    continue
                if not isinstance(obs, dict):
                    self._reject(ws, peer, f"expected a map of observation keys, got {type(obs).__name__}")
                    continue
                if RESET_CONTROL in obs:
                    problem, what = control_problem(obs), "invalid control frame"
                else:
                    (obs, problem), what = check_observation_frame(obs, self.required_keys, self.sizes), \
                        "invalid observation"
                if problem is not None:
                    self._reject(ws, peer, problem, what)
                    continue
                try:
                    data = self._answer(obs, prev_total_ms)
                except Exception as exc:
                    self.failures += 1
                    logger.exception("policy %s failed", self.name)
                    # the openpi error path (a text frame, then 1011); a refused reply needs no traceback
                    ws.send(f"policy failure: {exc}" if isinstance(exc, PolicyReplyError) else traceback.format_exc())
                    ws.close(INTERNAL_ERROR, "Internal server error. Traceback included in previous frame.")
                    return
                ws.send(data)
                prev_total_ms = (time.monotonic() - start) * 1e3
        except websockets.exceptions.ConnectionClosed:
            logger.info("connection from %s closed", peer)
