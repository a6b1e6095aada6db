"""The parsed trees of problem files read before: the same tree and the same problem as the
YAML loader gives, without importing PyYAML; never an error kept; a bounded folder.

References: ``parse_yaml`` of the same text (the YAML loader itself), and a child
interpreter's ``sys.modules`` (PyYAML imported on the first read, not on the second).
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
import yaml

from helpers import subprocess_env

from gaussopt.problem import ProblemError, load_problem, resolve_problem
from gaussopt.problem import files
from gaussopt.problem.files import parse_yaml, tree_cache_dir


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("GAUSSOPT_CACHE_DIR", str(tmp_path / "cache"))
    return tmp_path / "cache" / "problems"


def _problem_file(tmp_path, name="p.yaml", duration=0.5):
    data = yaml.safe_load(resolve_problem("seed_turn").read_text(encoding="utf-8"))
    data["simulation"]["duration"] = duration
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return path


def test_a_file_read_again_gives_the_trees_and_problem_of_the_loader(tmp_path, cache):
    path = _problem_file(tmp_path)
    first = load_problem(path)
    assert tree_cache_dir() == cache and len(list(cache.glob("*.tree"))) == 1
    again = load_problem(path)
    assert repr(again) == repr(first) and again == first
    text = path.read_text(encoding="utf-8")
    assert files._cached_tree(text, str(path)) == parse_yaml(text)


def test_an_edited_file_is_parsed_anew(tmp_path, cache):
    path = _problem_file(tmp_path, duration=0.5)
    assert load_problem(path).simulation.duration == 0.5
    path = _problem_file(tmp_path, duration=0.25)
    assert load_problem(path).simulation.duration == 0.25
    assert len(list(cache.glob("*.tree"))) == 2


def test_a_broken_entry_is_parsed_as_if_absent(tmp_path, cache):
    path = _problem_file(tmp_path)
    first = load_problem(path)
    (entry,) = cache.glob("*.tree")
    entry.write_bytes(b"\x00garbage")
    assert repr(load_problem(path)) == repr(first)
    entry.write_bytes(b"")
    assert repr(load_problem(path)) == repr(first)


def test_errors_are_never_kept(tmp_path, cache):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nname: y\n", encoding="utf-8")
    messages = []
    for _ in range(2):
        with pytest.raises(ProblemError) as err:
            load_problem(bad)
        messages.append(str(err.value))
    assert messages[0] == messages[1] and "duplicate key" in messages[0]
    assert not cache.exists() or not list(cache.glob("*.tree"))


def test_a_tree_marshal_cannot_hold_is_not_kept(tmp_path, cache):
    path = _problem_file(tmp_path)
    path.write_text(path.read_text(encoding="utf-8").replace("name: seed_turn", "name: 2020-01-02"), encoding="utf-8")
    messages = []
    for _ in range(2):
        with pytest.raises(ProblemError) as err:
            load_problem(path)
        messages.append(str(err.value))
    assert messages[0] == messages[1]
    assert not cache.exists() or not list(cache.glob("*.tree"))


def test_the_folder_keeps_the_most_recently_read(tmp_path, cache, monkeypatch):
    monkeypatch.setattr(files, "TREE_CACHE_ENTRIES", 3)
    for k in range(6):
        load_problem(_problem_file(tmp_path, f"p{k}.yaml", duration=0.1 * (k + 1)))
    assert len(list(cache.glob("*.tree"))) == 3


def test_a_folder_that_cannot_be_written_still_reads(tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder", encoding="utf-8")
    monkeypatch.setenv("GAUSSOPT_CACHE_DIR", str(blocker))
    path = _problem_file(tmp_path)
    assert load_problem(path).simulation.duration == 0.5


RUNNER = """
import json, sys
from gaussopt.problem import load_problem
p = load_problem(sys.argv[1])
print(json.dumps({"yaml": "yaml" in sys.modules, "repr": repr(p)}))
"""


def test_a_second_process_reads_the_problem_without_pyyaml(tmp_path):
    path = _problem_file(tmp_path)
    env = subprocess_env(GAUSSOPT_CACHE_DIR=str(tmp_path / "cache"))
    runs = []
    for _ in range(2):
        proc = subprocess.run([sys.executable, "-c", RUNNER, str(path)], capture_output=True, text=True, env=env,
                              timeout=300)
        assert proc.returncode == 0, proc.stderr[-2000:]
        runs.append(json.loads(proc.stdout.strip().splitlines()[-1]))
    assert runs[0]["yaml"] and not runs[1]["yaml"]
    assert runs[0]["repr"] == runs[1]["repr"]


def test_without_the_readers_source_files_are_parsed_every_time(tmp_path, cache, monkeypatch):
    def unreadable() -> bytes:
        raise OSError("no source")

    monkeypatch.setattr(files, "_reader_key", unreadable)
    path = _problem_file(tmp_path)
    assert load_problem(path).simulation.duration == 0.5
    assert not cache.exists() or not list(cache.glob("*.tree"))
