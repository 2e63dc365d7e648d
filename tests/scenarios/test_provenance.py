"""Provenance: the code version a record or report names is the git commit of the checkout it ran from."""

import subprocess

from scenarios.provenance import code_version, source_root


def _git(repo, *args):
    return subprocess.run(["git", "-C", str(repo), "-c", "user.name=t", "-c", "user.email=t@example.org", *args],
                          capture_output=True, text=True, check=True).stdout.strip()


def test_code_version_is_the_commit_of_the_checkout_holding_a_nested_module(tmp_path):
    repo = tmp_path / "checkout"
    module = repo / "scenarios" / "report" / "document.py"  # two folders below the root, as a report module
    module.parent.mkdir(parents=True)
    module.write_text("# a module\n")
    _git(tmp_path, "init", "-q", str(repo))
    _git(repo, "add", ".")
    _git(repo, "commit", "-q", "-m", "one")
    sha = _git(repo, "rev-parse", "--short", "HEAD")
    assert source_root(module) == repo.resolve()
    assert code_version(module) == f"git {sha}"
    module.write_text("# changed\n")
    assert code_version(module.parent) == f"git {sha}-dirty"


def test_code_version_without_a_checkout_names_the_package(tmp_path):
    loose = tmp_path / "site-packages" / "scenarios" / "provenance.py"
    loose.parent.mkdir(parents=True)
    loose.write_text("")
    assert source_root(loose) is None  # a temporary folder is in no checkout
    assert code_version(loose).startswith("forceu-twin ")
