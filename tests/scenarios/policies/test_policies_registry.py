"""Policy selection by name: built-ins (lazy), vla:PATH, module:Class with arguments, entry points, wrong names."""

import subprocess
import sys
import textwrap
import types
from pathlib import Path

import numpy as np
import pytest

from scenarios.policies import registry
from scenarios.policies.examples import PressAlongProbeZ
from scenarios.policies.registry import (
    PolicyArgumentError,
    PolicyImportError,
    available_policies,
    make_policy,
    split_name,
)
from scenarios.policies.wrappers import SpecCheckedPolicy
from twin.spec import FORCE, STATE, UnknownNameError

EXAMPLE = "scenarios.policies.examples:PressAlongProbeZ"
REPO = Path(__file__).resolve().parents[3]


def test_importing_the_policy_modules_imports_neither_torch_nor_the_scanners():
    code = ("import sys, scenarios.policies, scenarios.policies.registry, scenarios.policies.server, "
            "scenarios.policies.remote, scenarios.commands.serve; "
            "bad = [m for m in sys.modules if m == 'torch' or m.startswith('controllers.scanners') "
            "or m.startswith('vla.')]; print(bad); assert not bad")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=REPO)
    assert done.returncode == 0, done.stdout + done.stderr


def test_available_policies_lists_builtins_and_patterns():
    names = available_policies()
    assert names[:3] == ["hybrid", "admittance", "expert"]
    assert names[-3:] == ["vla:PATH", "module:Class", "ws://host:port"]


def test_builtin_is_imported_only_when_asked_for(monkeypatch):
    module = types.ModuleType("fake_scanners_hybrid")
    made = []

    class FakeHybrid:
        privileged = True

        def __init__(self, setpoint_n=5.0):
            made.append(setpoint_n)

        def reset(self):
            pass

        def infer(self, obs):
            return {"actions": np.zeros((1, 6))}

    module.FakeHybrid = FakeHybrid
    monkeypatch.setitem(registry.BUILTINS, "hybrid", "fake_scanners_hybrid:FakeHybrid")
    monkeypatch.setitem(sys.modules, "fake_scanners_hybrid", module)
    assert made == []
    policy = make_policy("hybrid?setpoint_n=6.5")
    assert isinstance(policy, FakeHybrid) and made == [6.5]  # built-ins are returned bare, privileged kept
    assert policy.privileged is True


def test_builtin_whose_module_is_missing_names_the_module(monkeypatch):
    monkeypatch.setitem(registry.BUILTINS, "expert", "controllers.scanners.not_written_yet:ExpertScanner")
    with pytest.raises(PolicyImportError, match=r"built-in policy 'expert' needs module "
                                                r"'controllers.scanners.not_written_yet'"):
        make_policy("expert")


@pytest.mark.parametrize("name", ["hybrid", "admittance", "expert"])
def test_real_builtins_build_or_name_their_module(name):
    module = registry.BUILTINS[name].split(":")[0]
    try:
        policy = make_policy(name)
    except PolicyImportError as exc:  # the scanners land separately; until then the error must name the module
        assert module in str(exc)
    else:
        assert callable(policy.infer) and callable(policy.reset)
        assert type(policy).__module__ == module


def test_vla_path_goes_to_from_checkpoint(monkeypatch):
    calls = []

    class FakeVLA:
        @classmethod
        def from_checkpoint(cls, path, device="cpu"):
            calls.append((path, device))
            policy = cls()
            policy.reset, policy.infer = (lambda: None), (lambda obs: {"actions": np.zeros((1, 6))})
            return policy

    monkeypatch.setitem(sys.modules, "vla.policy", types.SimpleNamespace(VLAPolicy=FakeVLA))
    policy = make_policy("vla:runs/forceu/ckpt-30000?device=cuda")
    assert isinstance(policy, FakeVLA) and calls == [("runs/forceu/ckpt-30000", "cuda")]


def test_module_class_with_query_and_keyword_arguments():
    policy = make_policy(f"{EXAMPLE}?step_m=0.004&horizon=3&target_force_n=7", target_force_n=6.0)
    assert isinstance(policy, SpecCheckedPolicy) and isinstance(policy.inner, PressAlongProbeZ)
    assert (policy.inner.step_m, policy.inner.horizon, policy.inner.target_force_n) == (0.004, 3, 6.0)
    assert type(policy.inner.horizon) is int  # JSON-decoded
    assert policy.required_keys == (STATE, FORCE) and policy.privileged is False


def test_split_name_json_decodes_values_and_keeps_plain_strings():
    assert split_name("m:C?a=1&b=0.5&c=true&d=[1,2]&e=abc&f=") == ("m:C", {"a": 1, "b": 0.5, "c": True,
                                                                        "d": [1, 2], "e": "abc", "f": ""})
    with pytest.raises(PolicyArgumentError, match="key=value"):
        split_name("m:C?novalue")


def test_wrong_constructor_arguments_list_the_accepted_ones():
    with pytest.raises(PolicyArgumentError, match="step_m, horizon, target_force_n"):
        make_policy(f"{EXAMPLE}?speed=3")


def test_missing_module_and_missing_class_are_named():
    with pytest.raises(PolicyImportError, match="'no_such_pkg.policies'"):
        make_policy("no_such_pkg.policies:Thing")
    with pytest.raises(PolicyImportError, match="has no attribute 'Nope'.*PressAlongProbeZ"):
        make_policy("scenarios.policies.examples:Nope")


@pytest.mark.parametrize("name", ["hybird", "", "ws:/broken", "not a name"])
def test_wrong_name_lists_valid_names(name):
    with pytest.raises(UnknownNameError) as info:
        make_policy(name)
    assert "hybrid, admittance, expert" in str(info.value) and "ws://host:port" in str(info.value)
    if name == "hybird":
        assert "Did you mean 'hybrid'?" in str(info.value)


def _install_plugin(root, entry_points: str, source: str):
    (root / "forceu_demo_plugin.py").write_text(textwrap.dedent(source))
    dist = root / "forceu_demo_plugin-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: forceu-demo-plugin\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(textwrap.dedent(entry_points))


PLUGIN = """
    import numpy as np

    class DemoPolicy:
        def __init__(self, gain=1.0):
            self.gain = gain

        def reset(self):
            pass

        def infer(self, obs):
            return {"actions": np.full((2, 6), 1e-3 * self.gain)}
"""


def test_installed_entry_point_is_listed_and_built(tmp_path, monkeypatch):
    _install_plugin(tmp_path, """
        [forceu.policies]
        demo = forceu_demo_plugin:DemoPolicy
        broken = forceu_demo_plugin:Missing
    """, PLUGIN)
    monkeypatch.syspath_prepend(str(tmp_path))
    assert {"demo", "broken"} <= set(available_policies())
    policy = make_policy("demo?gain=2")
    assert isinstance(policy, SpecCheckedPolicy) and policy.inner.gain == 2
    with pytest.raises(PolicyImportError, match="entry point 'broken'.*forceu.policies"):
        make_policy("broken")


def test_entry_points_are_read_through_importlib_metadata(monkeypatch):
    class FakeEntryPoint:
        name, value = "from_meta", f"{EXAMPLE}"

        def load(self):
            return PressAlongProbeZ

    seen = []
    monkeypatch.setattr(registry.importlib.metadata, "entry_points",
                        lambda group: seen.append(group) or [FakeEntryPoint()])
    policy = make_policy("from_meta", horizon=2)
    assert seen[-1] == "forceu.policies" and policy.inner.horizon == 2


def test_corrupted_vla_checkpoint_is_a_clear_load_error(tmp_path, capsys):
    from scenarios.cli import main as forceu
    from scenarios.policies.registry import PolicyLoadError, make_policy

    folder = tmp_path / "broken"
    folder.mkdir()
    (folder / "config.json").write_text("{not json")
    (folder / "model.safetensors").write_bytes(b"\x00" * 64)
    with pytest.raises(PolicyLoadError, match="broken"):
        make_policy(f"vla:{folder}")
    assert forceu(["run", "--policy", f"vla:{folder}", "--task", "1", "--subject", "0"]) == 2
    assert f"vla:{folder}" in capsys.readouterr().err


@pytest.mark.parametrize("name, form, target", [
    ("ws://localhost:8000?timeout_s=2", "remote", "ws://localhost:8000"),
    ("hybrid?force_setpoint_n=8", "builtin", "hybrid"),
    ("vla:runs/x?device=cpu", "vla", "vla:runs/x"),
    (f"{EXAMPLE}?step_m=0.001", "module", EXAMPLE),
])
def test_resolve_names_each_form_once_with_its_query(name, form, target):
    resolved = registry.resolve(name)
    assert (resolved.form, resolved.target, resolved.name) == (form, target, name)
    assert len(resolved.kwargs) == 1 and registry.resolve(resolved) is resolved


def test_resolve_refuses_what_is_no_form_and_lists_the_valid_names():
    for bad in ("hybrd", "not a module:Class", "", "mod-ule:Class"):
        with pytest.raises(UnknownNameError, match="Valid: hybrid, admittance, expert"):
            registry.resolve(bad)


def test_a_resolved_name_imports_its_class_once_for_every_step_of_a_run(monkeypatch):
    imports = []
    real = registry._import_target
    monkeypatch.setattr(registry, "_import_target", lambda target, what: imports.append(target) or real(target, what))
    name = registry.resolve(EXAMPLE)
    registry.check_policy_name(name)
    assert registry.default_controller(name) == "position"
    kwargs, setpoint = registry.episode_setpoint(name, None)
    policy = make_policy(name, **kwargs)
    assert isinstance(policy, SpecCheckedPolicy) and setpoint == 5.0 and imports == [EXAMPLE]
