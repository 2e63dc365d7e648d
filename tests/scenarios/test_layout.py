"""The package layout keeps its promises: one root error, no import cycle (module or sub-package), the twin at the
bottom, one success rule, short functions, lazy packages, doc references that resolve."""

import ast
import importlib
import inspect
import io
import pkgutil
import re
import subprocess
import sys
import tokenize
from pathlib import Path

import pytest

from twin.errors import ForceuError

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("twin", "controllers", "vla", "scenarios")
TORCH_FREE = ("twin", "controllers", "scenarios")  # vla imports torch by design


def _modules(packages):
    for package in packages:
        for path in sorted((ROOT / package).rglob("*.py")):
            name = ".".join(path.relative_to(ROOT).with_suffix("").parts)
            yield (name[: -len(".__init__")] if name.endswith(".__init__") else name), path


def test_every_project_exception_derives_from_forceu_error():
    offenders = []
    for name, _ in _modules(TORCH_FREE + ("vla",)):
        if name.endswith("__main__") or ".assets." in name:
            continue
        module = importlib.import_module(name)
        for obj in vars(module).values():
            if inspect.isclass(obj) and issubclass(obj, Exception) and obj.__module__ == name \
                    and not issubclass(obj, ForceuError):
                offenders.append(f"{name}.{obj.__name__}")
    assert not offenders, f"user-facing errors must derive from twin.errors.ForceuError: {offenders}"


def _module_level_imports(name, path):
    tree = ast.parse(path.read_text())
    is_pkg = path.name == "__init__.py"
    for node in tree.body:
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_pkg else name.split(".")[:-1]
                module = ".".join(base[: len(base) - node.level + 1] + ([node.module] if node.module else []))
            else:
                module = node.module
            yield module
            yield from (f"{module}.{a.name}" for a in node.names)


def test_no_module_level_import_cycle():
    modules = dict(_modules(PACKAGES))
    graph = {n: {t for t in _module_level_imports(n, p) if t in modules and t != n} for n, p in modules.items()}
    state, cycles = {}, []

    def visit(node, trail):
        state[node] = "open"
        for dep in graph[node]:
            if state.get(dep) == "open":
                cycles.append(trail[trail.index(dep):] + [dep])
            elif dep not in state:
                visit(dep, trail + [dep])
        state[node] = "done"

    for node in graph:
        if node not in state:
            visit(node, [node])
    assert not cycles, f"module-level import cycles: {cycles}"


def test_no_function_is_longer_than_60_lines():
    long = []
    for name, path in _modules(PACKAGES):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.end_lineno - node.lineno >= 60:
                long.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name} "
                            f"({node.end_lineno - node.lineno + 1} lines)")
    assert not long, long


@pytest.mark.parametrize("package", ["scenarios.runner", "scenarios.sweep", "scenarios.report",
                                     "scenarios.dataset", "scenarios.policies"])
def test_sub_packages_import_nothing_until_asked(package):
    code = (f"import sys, {package} as p; mods = [m for m in sys.modules if m.startswith('{package}.')]; "
            f"assert not mods, mods; assert all(getattr(p, n) is not None for n in p.__all__)")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


def test_the_test_tree_mirrors_the_scenarios_packages():
    packages = {m.name for m in pkgutil.iter_modules([str(ROOT / "scenarios")]) if m.ispkg}
    missing = sorted(p for p in packages if not (ROOT / "tests" / "scenarios" / p).is_dir())
    assert not missing, f"tests/scenarios/ lacks folders for {missing}"


# ---------------------------------------------------------------- the arrows run down (imports inside functions count)
ABOVE_TWIN = ("controllers", "vla", "scenarios")


def _all_imports(name, path):
    """(imported module, line) of every import of a module, at the top or inside a function or block."""
    is_pkg = path.name == "__init__.py"
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            yield from ((a.name, node.lineno) for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_pkg else name.split(".")[:-1]
                module = ".".join(base[: len(base) - node.level + 1] + ([node.module] if node.module else []))
            else:
                module = node.module
            yield module, node.lineno
            yield from ((f"{module}.{a.name}", node.lineno) for a in node.names)


def _unit(module):
    """A package's sub-package (``twin.anatomy``, ``scenarios.sweep``) or its top-level module (``twin.spec``)."""
    return ".".join(module.split(".")[:2])


def _unit_edges():
    modules = dict(_modules(PACKAGES))
    edges = {}
    for name, path in modules.items():
        for target, line in _all_imports(name, path):
            if target in modules and _unit(target) != _unit(name):
                edges.setdefault((_unit(name), _unit(target)), f"{path.relative_to(ROOT)}:{line} imports {target}")
    return edges


def _cycles(edges):
    graph = {}
    for a, b in edges:
        graph.setdefault(a, set()).add(b)
    found = []

    def reach(start, node, trail):
        for nxt in sorted(graph.get(node, ())):
            if nxt == start:
                found.append(trail + [start])
            elif nxt not in trail and nxt > start:  # each cycle once, from its smallest unit
                reach(start, nxt, trail + [nxt])

    for start in sorted(graph):
        reach(start, start, [start])
    return found


def test_the_cycle_finder_finds_a_cycle():
    assert _cycles({("a", "b"): "", ("b", "c"): "", ("c", "a"): "", ("c", "d"): ""}) == [["a", "b", "c", "a"]]
    assert _cycles({("a", "b"): "", ("b", "c"): ""}) == []


def test_no_sub_package_cycle_counting_imports_inside_functions():
    edges = _unit_edges()
    cycles = _cycles(edges)
    evidence = [[edges[(c[i], c[i + 1])] for i in range(len(c) - 1)] for c in cycles]
    assert not cycles, f"sub-package import cycles: {list(zip(cycles, evidence))}"


def test_twin_imports_nothing_above_it():
    upward = [f"{path.relative_to(ROOT)}:{line} imports {target}" for name, path in _modules(("twin",))
              for target, line in _all_imports(name, path) if target and target.split(".")[0] in ABOVE_TWIN]
    assert not upward, upward


# ---------------------------------------------------------------- one success rule: twin.tasks.Task.evaluate
TASKS_MODULE = ROOT / "twin" / "tasks.py"
TOLERANCE_TERMS = {"angle_rad", "offset_m", "visible_frac"}
BAND_NAMES = {"FORCE_BAND_N", "force_band_n"}
PLANE_OK = {"ok", "plane_ok", "ok_breath"}


def _where(path):
    return path.relative_to(ROOT) if path.is_relative_to(ROOT) else path


def _names_in(node):
    for sub in ast.walk(node):
        if isinstance(sub, ast.Name):
            yield sub.id
        elif isinstance(sub, ast.Attribute):
            yield sub.attr
        elif isinstance(sub, ast.Constant) and isinstance(sub.value, str):
            yield sub.value


def _is_the_hold(node):
    """``SUCCESS_HOLD_S``, ``<x>.hold_steps`` or ``<task>.hold_s`` (a hold passed in as a number is a diagnosis's,
    and the controllers' integration ``hold_s`` is another hold)."""
    if isinstance(node, ast.Name):
        return node.id == "SUCCESS_HOLD_S"
    return isinstance(node, ast.Attribute) and (node.attr == "hold_steps" or node.attr == "hold_s" and any(
        "task" in n.lower() for n in _names_in(node.value)))


def _success_rule_offences(path):
    """What in one module decides success outside Task.evaluate: a tolerance term or the hold compared, or one
    function comparing the force with the band and also reading the plane's acceptance."""
    tree, out = ast.parse(path.read_text()), []
    for node in ast.walk(tree):
        if isinstance(node, ast.Compare):
            if any(_is_the_hold(sub) for sub in ast.walk(node)):
                out.append(f"{_where(path)}:{node.lineno} compares the hold")
            for sub in ast.walk(node):
                if isinstance(sub, ast.Attribute) and sub.attr in TOLERANCE_TERMS and \
                        {"tolerance", "tol"} & set(_names_in(sub.value)):
                    out.append(f"{_where(path)}:{node.lineno} compares a tolerance term")
    for fn in (n for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))):
        band = set(BAND_NAMES)  # names unpacked from the band in this function count as the band
        for node in ast.walk(fn):
            if isinstance(node, ast.Assign) and BAND_NAMES & set(_names_in(node.value)):
                band |= {t.id for target in node.targets for t in ast.walk(target) if isinstance(t, ast.Name)}
        compares = [node for node in ast.walk(fn) if isinstance(node, ast.Compare)]
        if any(band & set(_names_in(c)) for c in compares) and PLANE_OK & set(_names_in(fn)):
            out.append(f"{_where(path)}:{fn.lineno} {fn.name} judges the force band and the plane")
    return out


def test_the_success_rule_check_finds_a_rule_of_its_own(tmp_path):
    rogue = tmp_path / "rogue.py"
    rogue.write_text("def judge(q, f, held):\n    lo, hi = FORCE_BAND_N\n    return q['ok'] and lo <= f <= hi\n\n"
                     "def hold(task, held):\n    return held >= task.hold_steps\n\n"
                     "def plane(q, tol):\n    return q.angle <= tol.angle_rad\n\n"
                     "def metric(f):\n    lo, hi = FORCE_BAND_N\n    return (f >= lo) & (f <= hi)\n")
    offences = _success_rule_offences(rogue)
    assert [o.split()[1:] for o in offences] == [["compares", "the", "hold"], ["compares", "a", "tolerance", "term"],
                                                 ["judge", "judges", "the", "force", "band", "and", "the", "plane"]]


def test_every_success_decision_goes_through_task_evaluate():
    offences = [o for _, path in _modules(PACKAGES) if path != TASKS_MODULE for o in _success_rule_offences(path)]
    assert not offences, offences
    loop = ast.parse((ROOT / "scenarios" / "runner" / "loop.py").read_text())
    calls = {n.func.attr for n in ast.walk(loop) if isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute)}
    assert "evaluate" in calls, "the episode loop must judge its steps with Task.evaluate"


# ---------------------------------------------------------------- doc references resolve
DOC_REFERENCE = re.compile(r"docs/([\w./-]+?\.md)(?:``)?(?:,? \"([^\"]+)\"|#([\w-]+))?")


def _headings(doc):
    """A page's headings: its ``#`` lines and the bold run-in titles that open a paragraph or an item."""
    text = re.sub(r"```.*?```", "", doc.read_text(), flags=re.S)
    lines = text.splitlines()
    marked = [line.lstrip("#").strip() for line in lines if line.startswith("#")]
    run_in = [m.group(1) for line in lines if (m := re.match(r"(?:[-*] )?\*\*(.+?)\*\*", line))]
    return [re.sub(r"[`*]", "", h) for h in marked + run_in]


def _anchor(heading):
    return re.sub(r"[^\w\- ]", "", heading.lower()).replace(" ", "-")


def _comments_and_strings(path):
    """The text of every comment (consecutive comment lines joined) and string literal of a Python file."""
    source = path.read_text()
    block, out = [], []
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.COMMENT:
            block.append(tok.string.lstrip("#").strip())
            continue
        if tok.type in (tokenize.NL, tokenize.NEWLINE) and block:
            continue
        if block:
            out.append((tok.start[0], " ".join(block)))
            block = []
        if tok.type == tokenize.STRING:
            out.append((tok.start[0], tok.string))
    return out + ([(0, " ".join(block))] if block else [])


def doc_reference_problems(path):
    """References in a file's comments and strings to a page of docs/ (its path, optionally followed by
    ``, "Heading"`` or ``#anchor``) whose page or heading does not exist."""
    problems = []
    for line, text in _comments_and_strings(path):
        for doc, heading, anchor in DOC_REFERENCE.findall(" ".join(text.split())):
            target = ROOT / "docs" / doc
            if not target.is_file():
                problems.append(f"{_where(path)}:{line} docs/{doc} does not exist")
                continue
            headings = _headings(target)
            if heading and not any(h.lower().startswith(heading.lower()) for h in headings):
                problems.append(f"{_where(path)}:{line} docs/{doc} has no heading {heading!r}")
            if anchor and anchor not in {_anchor(h) for h in headings}:
                problems.append(f"{_where(path)}:{line} docs/{doc} has no heading #{anchor}")
    return problems


def test_the_reference_check_finds_a_missing_heading(tmp_path):
    cited = tmp_path / "cites.py"
    cited.write_text('# docs/design.md, "The UR7e arm" and docs/design.md, "No such heading"\n'
                     'X = "docs/no_such_doc.md"  # docs/design.md#the-five-tasks\n')
    problems = doc_reference_problems(cited)
    assert len(problems) == 2 and "'No such heading'" in problems[0] and "no_such_doc" in problems[1]


def test_every_doc_reference_in_the_code_names_a_heading_that_exists():
    files = [path for _, path in _modules(PACKAGES)] + sorted((ROOT / "scripts").glob("*.py")) + \
        [path for path in sorted((ROOT / "tests").rglob("*.py")) if path != Path(__file__).resolve()]
    problems = [p for path in files for p in doc_reference_problems(path)]
    assert not problems, problems
    assert not [p for p in files if "DESIGN §" in p.read_text()], "cite docs/design.md, not DESIGN §N"


@pytest.mark.parametrize("command", ["reproduce", "dagger", "train"])
def test_resumable_state_is_written_atomically(command):
    """A kill mid-write must leave the last state (twin.io's atomic writer), not half a JSON file."""
    tree = ast.parse((ROOT / "scenarios" / "commands" / f"{command}.py").read_text())
    plain = [n.lineno for n in ast.walk(tree) if isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute)
             and n.func.attr in ("write_text", "write_bytes")]
    writes = [n for n in ast.walk(tree) if isinstance(n, ast.Call) and getattr(n.func, "id", "") == "atomic_write_json"]
    assert not plain and writes, f"scenarios/commands/{command}.py writes with write_text at lines {plain}"
