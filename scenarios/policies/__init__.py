"""Policies by name, wrappers that are Policies, and the openpi websocket protocol (server and client).

``make_policy(name, **kwargs)`` builds any policy from its name (built-ins, ``vla:PATH``, ``module:Class``,
``forceu.policies`` entry points, ``ws://host:port``); see :mod:`scenarios.policies.registry`. Wrappers:
:class:`ChunkBroker`, :class:`Recorder`, :class:`LatencyWatchdog`, :class:`SpecCheckedPolicy`. Serving:
:class:`scenarios.policies.server.PolicyServer` (``forceu serve``); client: :class:`RemotePolicy`.
"""

from __future__ import annotations

from scenarios.lazy import lazy_exports

__getattr__, __all__ = lazy_exports(__name__, {
    "make_policy": "registry",
    "available_policies": "registry",
    "PolicyImportError": "registry",
    "PolicyArgumentError": "registry",
    "default_controller": "registry",
    "ChunkBroker": "wrappers",
    "Recorder": "wrappers",
    "LatencyWatchdog": "wrappers",
    "SpecCheckedPolicy": "plugin",
    "PluginSpecError": "plugin",
    "hold_chunk": "base",
    "load_recording": "wrappers",
})  # lazy (PEP 562): importing the package imports none of its modules
