"""Policy selection by name: built-ins, ``vla:PATH``, ``module:Class``, entry points and ``ws://host:port``.

Name forms, tried in this order by :func:`resolve` (the one place that reads a name: make_policy,
default_controller, takes_setpoint, episode_setpoint and check_policy_name take its :class:`PolicyName` or a
name, so a command resolves its policy name once and every step after reuses it):

* ``ws://host:port`` or ``wss://host:port`` — a remote openpi-protocol server (:class:`RemotePolicy`);
* ``hybrid``, ``admittance``, ``expert`` — the classical scanners of ``controllers.scanners`` (imported lazily);
  ``expert-survey``, the labeller with task 5's window survey (``controllers.survey_labeller``);
* ``vla:PATH`` — ``vla.policy.VLAPolicy.from_checkpoint(PATH)`` (torch is imported only then);
* an entry point name of the group ``forceu.policies`` (installed plug-ins);
* ``package.module:Class`` — any importable class or factory.

Keyword arguments for the constructor come from ``make_policy(name, **kwargs)`` and/or a query string on the name,
``module:Class?k=v&k2=v2``, whose values are JSON-decoded (``3`` → int, ``0.5`` → float, ``true`` → bool,
``"[1,2]"`` → list) and otherwise kept as strings; explicit kwargs win over the query string. The query string
is always constructor arguments, never part of the remote URL.

Plug-ins (entry points, ``module:Class``) and remote policies are wrapped in :class:`SpecCheckedPolicy`: they see
the public observation only and their first exchange is checked against the spec (a plug-in with batch support
in its subclass :class:`~scenarios.policies.batch.BatchSpecCheckedPolicy`). Built-ins and VLA policies
are returned bare (built-in scanners may declare ``privileged = True``).
"""

from __future__ import annotations

import importlib
import importlib.metadata
import inspect
import json
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any
from urllib.parse import parse_qsl

from controllers import CONTROLLERS
from scenarios.policies.batch import checked_plugin
from scenarios.policies.plugin import SpecCheckedPolicy
from scenarios.policies.retry import RetryOnStall
from twin.errors import ForceuError
from twin.io import load_attr
from twin.spec import DEFAULT_FORCE_SETPOINT_N, Policy, UnknownNameError, close_policy, policy_attr

ENTRY_POINT_GROUP = "forceu.policies"
BUILTINS: dict[str, str] = {
    "hybrid": "controllers.scanners.hybrid:HybridScanner",
    "admittance": "controllers.scanners.admittance:AdmittanceScanner",
    "expert": "controllers.scanners.labeller:MarkovLabeller",
    "expert-survey": "controllers.survey_labeller:SurveyLabeller",  # task 5: window survey first (opt-in)
}
PATTERNS = ("vla:PATH", "module:Class", "ws://host:port")
SETPOINT_KWARG = "force_setpoint_n"  # the constructor argument of the classical scanners' force set-point


class PolicyImportError(ForceuError, ImportError):
    """The module or attribute a policy name points to cannot be imported; names it and the cause."""


class PolicyLoadError(PolicyImportError):
    """A policy whose files cannot be loaded (a missing, corrupted or mismatched checkpoint); names the problem."""


class PolicyArgumentError(ForceuError, TypeError):
    """Keyword arguments a policy constructor does not accept; lists those it does."""


def split_name(name: str) -> tuple[str, dict[str, Any]]:
    """Split ``"target?k=v&k2=v2"`` into ``("target", {"k": v, "k2": v2})`` with JSON-decoded values."""
    target, _, query = name.strip().partition("?")
    kwargs: dict[str, Any] = {}
    try:
        pairs = parse_qsl(query, keep_blank_values=True, strict_parsing=bool(query))
    except ValueError as exc:
        raise PolicyArgumentError(f"policy name {name!r}: arguments must read ?key=value&key2=value2 ({exc})") \
            from exc
    for key, raw in pairs:
        try:
            kwargs[key] = json.loads(raw)
        except json.JSONDecodeError:
            kwargs[key] = raw
    return target, kwargs


def _entry_points() -> dict[str, importlib.metadata.EntryPoint]:
    return {ep.name: ep for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)}


def available_policies() -> list[str]:
    """Valid policy names: the built-ins, installed entry points, and the patterns ``vla:PATH`` etc."""
    plugins = sorted(n for n in _entry_points() if n not in BUILTINS)
    return [*BUILTINS, *plugins, *PATTERNS]


def _import_target(target: str, what: str) -> Any:
    return load_attr(target, what, PolicyImportError)


FORMS = ("remote", "builtin", "vla", "plugin", "module")  # the name forms, in the order they are tried


@dataclass(frozen=True, eq=False)
class PolicyName:
    """A policy name resolved once (:func:`resolve`): its form and what it points to; nothing is built.

    Attributes:
        name: the name as given (with its query string); target: the name without the query string;
        kwargs: the query string's constructor arguments (JSON-decoded); form: one of ``FORMS``;
        what: how messages name it (``built-in policy 'hybrid'``).
    """

    name: str
    target: str
    kwargs: dict[str, Any]
    form: str
    what: str
    entry_point: importlib.metadata.EntryPoint | None = None

    @cached_property
    def factory(self) -> Any:
        """The class or factory the name points to, imported once (None for ``vla:`` and remote names)."""
        if self.form == "builtin":
            return _import_target(BUILTINS[self.target], self.what)
        if self.form == "module":
            return _import_target(self.target, self.what)
        if self.form == "plugin":
            try:
                return self.entry_point.load()
            except Exception as exc:
                raise PolicyImportError(f"entry point {self.target!r} ({self.entry_point.value}) of group "
                                        f"{ENTRY_POINT_GROUP!r} cannot be loaded: {type(exc).__name__}: {exc}") \
                    from exc
        return None

    @property
    def checkpoint(self) -> str:
        """The path of a ``vla:PATH`` name."""
        return self.target[len("vla:"):]

    @cached_property
    def checkpoint_config(self) -> dict[str, Any]:
        """A ``vla:PATH`` name's config.json, read once (no torch import)."""
        return checkpoint_config_json(self.checkpoint)


def resolve(name: str | PolicyName) -> PolicyName:
    """Resolve a policy name once: which of the forms it is (see the module docstring), its query arguments, and
    (lazily, once) what it points to. A :class:`PolicyName` is returned as it is.

    Raises:
        UnknownNameError: the name is none of the valid forms; lists the valid names.
        PolicyArgumentError: a malformed query string.
    """
    if isinstance(name, PolicyName):
        return name
    if not isinstance(name, str) or not name.strip():
        raise UnknownNameError("policy", str(name), available_policies())
    target, kwargs = split_name(name)
    if target.startswith(("ws://", "wss://")):
        return PolicyName(name, target, kwargs, "remote", f"remote policy {target!r}")
    if target in BUILTINS:
        return PolicyName(name, target, kwargs, "builtin", f"built-in policy {target!r}")
    if target.startswith("vla:"):
        return PolicyName(name, target, kwargs, "vla", f"policy {target!r}")
    entry_points = _entry_points()
    if target in entry_points:
        return PolicyName(name, target, kwargs, "plugin", f"plug-in policy {target!r}", entry_points[target])
    module_name, sep, attr = target.partition(":")
    if sep and module_name and attr and all(p.isidentifier() for p in module_name.split(".") + attr.split(".")):
        return PolicyName(name, target, kwargs, "module", f"policy {target!r}")
    raise UnknownNameError("policy", target, available_policies())


def _check_arguments(factory: Any, kwargs: dict[str, Any], what: str) -> None:
    """Raise PolicyArgumentError unless ``factory`` accepts ``kwargs`` (naming what it accepts); a factory whose
    signature cannot be read is let through."""
    try:
        signature = inspect.signature(factory)
    except (TypeError, ValueError):
        return
    try:
        signature.bind(**kwargs)
    except TypeError as exc:
        params = [p for p in signature.parameters if p not in ("self", "args", "kwargs")]
        raise PolicyArgumentError(f"{what}: {exc}; it accepts {', '.join(params) or 'no arguments'}") from exc


def _construct(factory: Any, kwargs: dict[str, Any], what: str) -> Policy:
    """Call a class or factory with kwargs (checked against its signature first), or accept a ready Policy."""
    if not callable(factory) or (hasattr(factory, "infer") and not inspect.isclass(factory)):
        if kwargs:
            raise PolicyArgumentError(f"{what} is a policy instance and takes no arguments; got {sorted(kwargs)}")
        policy = factory
    else:
        _check_arguments(factory, kwargs, what)
        try:
            policy = factory(**kwargs)
        except ValueError as exc:
            if isinstance(exc, ForceuError):
                raise
            raise PolicyArgumentError(f"{what} rejected its arguments {kwargs}: {exc}") from exc
    if not callable(getattr(policy, "infer", None)) or not callable(getattr(policy, "reset", None)):
        raise PolicyImportError(f"{what} gave a {type(policy).__name__}, which is not a Policy "
                                "(it needs infer(obs) -> dict and reset())")
    return policy


def _make_remote(url: str, kwargs: dict[str, Any]) -> Policy:
    from scenarios.policies.remote import RemotePolicy  # websockets: only for a remote name

    return _construct(lambda **kw: RemotePolicy(url, **kw), kwargs, f"remote policy {url!r}")


RETRY_OPTIONS = {"retry": "stall_s", "retry_lift_m": "lift_m"}  # vla:PATH?retry=S: scenarios.policies.retry


def _make_vla(path: str, kwargs: dict[str, Any]) -> Policy:
    vla_policy = _import_target("vla.policy:VLAPolicy", f"policy 'vla:{path}'")
    from vla.checkpoint import CheckpointError

    retry = {RETRY_OPTIONS[k]: kwargs[k] for k in RETRY_OPTIONS if k in kwargs}
    kwargs = {k: v for k, v in kwargs.items() if k not in RETRY_OPTIONS}
    if retry and "stall_s" not in retry:
        raise PolicyArgumentError(f"policy 'vla:{path}': retry_lift_m needs retry=SECONDS (the stall time)")
    try:
        policy = _construct(lambda **kw: vla_policy.from_checkpoint(path, **kw), kwargs, f"policy 'vla:{path}'")
    except CheckpointError as exc:
        raise PolicyLoadError(f"policy 'vla:{path}': {exc}") from exc
    if not retry:
        return policy
    return _construct(lambda **kw: RetryOnStall(policy, **kw), retry, f"policy 'vla:{path}' (retry)")


DEFAULT_CONTROLLER = "position"  # the paper's VLAs command motion on position control


def checkpoint_folder(path: str):
    """The checkpoint folder a ``vla:`` path names: the folder itself when it holds config.json, else the latest
    checkpoint of a run folder (no torch import).

    Raises:
        PolicyLoadError: no checkpoint there (names where it looked).
    """
    root = Path(path)
    steps = sorted((p for p in (root / "checkpoints").glob("*") if p.name.isdigit()), key=lambda p: int(p.name)) \
        if (root / "checkpoints").is_dir() else []
    for folder in (root, *reversed(steps)):
        if (folder / "config.json").is_file():
            return folder
    raise PolicyLoadError(f"policy 'vla:{path}': no checkpoint there (looked for config.json in {root} and in "
                          f"{root / 'checkpoints'}/<step>/)")


def checkpoint_config_json(path: str) -> dict[str, Any]:
    """The config.json of a checkpoint folder, or of the latest checkpoint of a run folder (no torch import)."""
    candidate = checkpoint_folder(path) / "config.json"
    try:
        data = json.loads(candidate.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise PolicyLoadError(f"policy 'vla:{path}': {candidate} is not readable JSON ({exc})") from exc
    return data if isinstance(data, dict) else {}


def default_controller(policy: Any) -> str:
    """The low-level controller a policy runs on unless told otherwise: one rule for every kind of policy.

    The policy's own ``controller`` attribute (a class attribute for the built-in scanners and plug-ins, the
    checkpoint's recorded controller for ``vla:PATH``), else ``position``. ``policy`` is a Policy instance or a
    policy name (or :class:`PolicyName`); a name is resolved without building the policy (a checkpoint's
    ``config.json`` is read, a plug-in's class imported, a remote server asked for what ``forceu serve``
    announces), so reports can label arms before any episode runs.

    Raises:
        UnknownNameError: the policy declares a controller that does not exist.
    """
    if isinstance(policy, (str, PolicyName)):
        resolved = resolve(policy)
        if resolved.form == "remote":  # ask the server: it announces its policy's controller
            remote = make_policy(resolved.target)
            try:
                value = policy_attr(remote, "controller")
            finally:
                close_policy(remote)
        elif resolved.form == "vla":
            meta = resolved.checkpoint_config
            fields = meta.get("config") if isinstance(meta.get("config"), dict) else {}
            value = fields.get("controller")
        else:
            value = policy_attr(resolved.factory, "controller")
    else:
        value = policy_attr(policy, "controller")
    value = value or DEFAULT_CONTROLLER
    if value not in CONTROLLERS:
        raise UnknownNameError("controller", str(value), list(CONTROLLERS))
    return str(value)


def make_policy(name: str | PolicyName, **kwargs: Any) -> Policy:
    """Build a policy from its name (see the module docstring for the name forms).

    Args:
        name: policy name, optionally with a ``?k=v`` query string of constructor arguments.
        **kwargs: constructor arguments (they override those of the query string).

    Returns:
        A Policy; plug-ins and remote policies come wrapped in :class:`SpecCheckedPolicy`.

    Raises:
        UnknownNameError: the name is none of the valid forms; lists the valid names.
        PolicyImportError: the module or attribute named cannot be imported (names the module).
        PolicyArgumentError: the constructor does not accept the arguments (lists those it accepts).
    """
    resolved = resolve(name)
    kwargs = {**resolved.kwargs, **kwargs}
    if resolved.form == "remote":
        return SpecCheckedPolicy(_make_remote(resolved.target, kwargs), name=resolved.target)
    if resolved.form == "vla":
        return _make_vla(resolved.checkpoint, kwargs)
    policy = _construct(resolved.factory, kwargs, resolved.what)
    return policy if resolved.form == "builtin" else checked_plugin(policy, resolved.target)  # batch: its forks


def takes_setpoint(name: str | PolicyName) -> bool:
    """Whether the policy ``name`` holds a force set-point given to its constructor (``force_setpoint_n``: the
    classical scanners, plug-ins that declare it); ``vla:PATH`` and remote policies do not. Builds nothing."""
    resolved = resolve(name)
    if resolved.form in ("remote", "vla"):
        return False
    try:
        return SETPOINT_KWARG in inspect.signature(resolved.factory).parameters
    except (TypeError, ValueError):  # no signature (a builtin or a ready instance): it takes no set-point
        return False


def episode_setpoint(name: str | PolicyName, setpoint_n: float | None) -> tuple[dict[str, Any], float]:
    """The one force set-point of an episode of policy ``name``, and the constructor arguments that make the
    policy hold it.

    The set-point is ``setpoint_n`` (``--force-setpoint``, a protocol's ``force_setpoint_n``) when given, else the
    ``force_setpoint_n`` of the name's query string (``hybrid?force_setpoint_n=8``), else the default 5 N. A
    policy that takes a set-point (:func:`takes_setpoint`) gets it as ``force_setpoint_n``; the others (VLA
    checkpoints, remote policies) are only scored against it.

    Raises:
        PolicyArgumentError: the name's set-point is not a number or differs from ``setpoint_n``.
    """
    resolved = resolve(name)
    name, named = resolved.name, resolved.kwargs.get(SETPOINT_KWARG)
    if named is not None and (isinstance(named, bool) or not isinstance(named, (int, float))):
        raise PolicyArgumentError(f"policy name {name!r}: {SETPOINT_KWARG}={named!r} is not a number of newtons")
    if named is not None and setpoint_n is not None and float(named) != float(setpoint_n):
        raise PolicyArgumentError(f"policy name {name!r} asks for {SETPOINT_KWARG}={named:g} N but the episode's "
                                  f"set-point is {setpoint_n:g} N (--force-setpoint or the protocol's "
                                  f"force_setpoint_n); give it in one place only")
    value = float(setpoint_n if setpoint_n is not None else named if named is not None else DEFAULT_FORCE_SETPOINT_N)
    kwargs = {SETPOINT_KWARG: value} if named is None and takes_setpoint(resolved) else {}
    return kwargs, value


def check_policy_name(name: str | PolicyName, **kwargs: Any) -> None:
    """Check a policy name before any episode runs, building nothing heavy: the name must be one of the valid
    forms and resolve (a built-in, an installed plug-in, an importable ``module:Class``, a ``vla:PATH`` folder
    holding a checkpoint, a well-formed ``ws://host:port``), and the constructor must accept the arguments of its
    query string and ``kwargs``. A remote server is not contacted and a checkpoint's weights are not read.

    Raises:
        UnknownNameError, PolicyImportError, PolicyLoadError, PolicyArgumentError: as :func:`make_policy` would.
    """
    resolved = resolve(name)
    if resolved.form == "remote":
        from scenarios.policies.remote import check_url  # websockets: only for a remote name

        check_url(resolved.target)
    elif resolved.form == "vla":
        _ = resolved.checkpoint_config
    elif inspect.isclass(resolved.factory) or inspect.isfunction(resolved.factory):
        _check_arguments(resolved.factory, {**resolved.kwargs, **kwargs}, resolved.what)
