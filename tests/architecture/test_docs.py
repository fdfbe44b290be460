"""The repository carries its own documentation: the README documents every key of the task
file's schema, every command and every note kind; nothing points a reader at a document
outside the repository; the changelog is versioned with the package."""

from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path

import pytest
import yaml
from click.testing import CliRunner

from cli.main import cli
from planner.diagnostics import NoteKind
from planner.task.schema import task_schema

ROOT = Path(__file__).resolve().parents[2]
README = (ROOT / "README.md").read_text()


def _section(title: str) -> str:
    start = README.index(f"\n## {title}\n")
    end = README.find("\n## ", start + 1)
    return README[start: end if end > 0 else None]


def _schema_keys(schema: dict) -> set[str]:
    keys = set(schema["properties"])
    for d in schema["$defs"].values():
        keys |= set(d.get("properties", {}))
    return keys


def test_every_key_of_the_schema_is_in_the_task_file_reference():
    reference = _section("Task-file reference")
    missing = sorted(k for k in _schema_keys(task_schema()) if f"`{k}`" not in reference)
    assert not missing, f"task-file keys missing from the README's reference: {missing}"


def test_the_reference_test_sees_a_missing_key():
    schema = task_schema()
    schema["$defs"]["Timing"]["properties"]["an_undocumented_key"] = {}
    assert "an_undocumented_key" in _schema_keys(schema)
    assert "`an_undocumented_key`" not in _section("Task-file reference")


def test_every_command_and_note_kind_is_documented():
    commands = _section("Commands")
    assert not [c for c in cli.commands if f"`redplan {c}" not in commands]
    output = _section("Output")
    assert not [k.value for k in NoteKind if f"`{k.value}`" not in output]


def test_the_schema_command_prints_a_schema_every_problem_meets():
    jsonschema = pytest.importorskip("jsonschema")
    res = CliRunner().invoke(cli, ["schema"])
    assert res.exit_code == 0, res.output
    schema = json.loads(res.output)
    jsonschema.Draft202012Validator.check_schema(schema)
    validator = jsonschema.Draft202012Validator(schema)
    for task in sorted((ROOT / "problems").rglob("*.yaml")):
        errors = [e.message for e in validator.iter_errors(yaml.safe_load(task.read_text()))]
        assert not errors, (task.name, errors)
    assert list(validator.iter_errors({"robot": {"model": "panda", "modle": 1}}))  # a misspelt key


def test_no_file_points_at_a_document_outside_the_repository():
    outside = "|".join([r"\.\./shared", "shared" + "/design", "design" + r"\.md"])  # not this file's own text
    out = subprocess.run(["git", "grep", "-n", "-E", outside, "--", "."], cwd=ROOT, capture_output=True, text=True)
    if out.returncode not in (0, 1):
        pytest.skip("not a git checkout")
    assert not out.stdout, out.stdout


def test_the_changelog_is_versioned_with_the_package():
    version = re.search(r'^version = "([^"]+)"', (ROOT / "pyproject.toml").read_text(), re.M).group(1)
    changelog = (ROOT / "CHANGELOG.md").read_text()
    headings = re.findall(r"^## \[([^\]]+)\]", changelog, re.M)
    assert headings[0] == "Unreleased" or headings[0] == version, headings[:2]
    assert version in headings
    for v in headings:
        assert v == "Unreleased" or re.fullmatch(r"\d+\.\d+\.\d+", v), v
    assert re.search(rf"^## \[{re.escape(version)}\] - \d{{4}}-\d{{2}}-\d{{2}}$", changelog, re.M)
    res = CliRunner().invoke(cli, ["--version"])
    assert version in res.output
