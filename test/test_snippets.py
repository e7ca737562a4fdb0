"""Every fenced bash/sh and python block of README.md and docs/*.md runs as written (issue 22, item 14), in order,
in a copy of the repository's working tree with the user's environment after the README's setup (the venv
active, no ROS_DOMAIN_ID: `vbi run` leases its own). A block preceded by ``<!-- snippet: skip (reason) -->`` is
not run; yaml blocks must parse; every table must render as one table with as many cells per row as its header.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import yaml
from markdown_it import MarkdownIt

from test.conftest import ROOT

DOCUMENTS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
#: fence language -> how a block of it is run
RUNNERS = {"bash": "bash", "sh": "bash", "shell": "bash", "python": "python", "py": "python"}
SKIP = re.compile(r"<!--\s*snippet:\s*skip\s*\((?P<reason>[^)]*)\)\s*-->")
BLOCK_TIMEOUT_S = 900.0


@dataclass(frozen=True)
class Snippet:
    document: Path
    line: int  # 1-based line of the opening fence
    language: str
    code: str
    skip_reason: str | None

    def __str__(self) -> str:
        return f"{self.document.relative_to(ROOT)}:{self.line} ({self.language})"


def _parser() -> MarkdownIt:
    return MarkdownIt("commonmark").enable("table")


def snippets(document: Path) -> list[Snippet]:
    """The fenced blocks of a document, in order (in list items too), each with the reason of a skip marker on
    the last non-blank line before it."""
    text = document.read_text()
    lines = text.splitlines()
    found = []
    for token in _parser().parse(text):
        if token.type != "fence":
            continue
        above = [line.strip() for line in lines[: token.map[0]] if line.strip()]
        marker = SKIP.fullmatch(above[-1]) if above else None
        found.append(Snippet(document, token.map[0] + 1, token.info.strip().split(" ")[0].lower(), token.content,
                             marker.group("reason").strip() if marker else None))
    return found


def working_copy(destination: Path) -> Path:
    """The repository's working tree (tracked and untracked files, not ignored ones) copied with their times,
    the venv linked: what a user who cloned it and ran scripts/setup.sh has."""
    listed = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=ROOT,
                            capture_output=True, check=True).stdout.decode().split("\0")
    for name in filter(None, listed):
        source = ROOT / name
        if source.is_file():
            (destination / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source, destination / name)
    stamp = ROOT / ".venv" / ".vbi-installed"
    stale = [name for name in ("requirements.txt", "setup.py")
             if not stamp.exists() or (ROOT / name).stat().st_mtime > stamp.stat().st_mtime]
    if stale:  # the copy's scripts/setup.sh would reinstall the venv, and its editable install, from the copy
        pytest.fail(f"the venv is older than {', '.join(stale)}: run bash scripts/setup.sh first")
    (destination / ".venv").symlink_to(ROOT / ".venv")
    return destination


def user_environment(copy: Path) -> dict[str, str]:
    """A shell after ``source .venv/bin/activate``, with no ROS domain of its own; the copy's code first on the
    path (the venv's editable install points at the repository)."""
    environment = {key: value for key, value in os.environ.items() if key not in ("ROS_DOMAIN_ID", "ROS_STATIC_PEERS")}
    environment["PYTHONPATH"] = str(copy)
    environment["VIRTUAL_ENV"] = str(copy / ".venv")
    environment["PATH"] = f"{copy / '.venv' / 'bin'}{os.pathsep}{environment.get('PATH', '')}"
    environment["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    environment["MPLBACKEND"] = "Agg"
    return environment


def run_snippet(snippet: Snippet, copy: Path, scripts: Path) -> subprocess.CompletedProcess:
    script = scripts / f"{snippet.document.stem}_{snippet.line}.{'sh' if RUNNERS[snippet.language] == 'bash' else 'py'}"
    script.write_text(snippet.code)
    command = ["bash", "-eo", "pipefail", str(script)] if RUNNERS[snippet.language] == "bash" else \
        [str(copy / ".venv" / "bin" / "python"), str(script)]
    return subprocess.run(command, cwd=copy, env=user_environment(copy), stdin=subprocess.DEVNULL,
                          capture_output=True, text=True, timeout=BLOCK_TIMEOUT_S)


def document_id(document: Path) -> str:
    return str(document.relative_to(ROOT))


@pytest.fixture(scope="module")
def ran(tmp_path_factory):
    """document -> (its working copy, [(snippet, completed process)]), each document's runnable blocks run once,
    in order, in a copy of its own."""
    results = {}

    def run(document: Path):
        if document not in results:
            base = tmp_path_factory.mktemp(document.stem)
            copy, scripts = working_copy(base / "repo"), base / "scripts"
            scripts.mkdir()
            runs = []
            for snippet in snippets(document):
                if snippet.language in RUNNERS and snippet.skip_reason is None:
                    runs.append((snippet, run_snippet(snippet, copy, scripts)))
                    if runs[-1][1].returncode != 0:
                        break
            results[document] = copy, runs
        return results[document]
    return run


@pytest.mark.timeout(3 * BLOCK_TIMEOUT_S)
@pytest.mark.parametrize("document", DOCUMENTS, ids=document_id)
def test_every_snippet_runs_as_written(document, ran):
    _, runs = ran(document)
    for snippet, completed in runs:
        assert completed.returncode == 0, (
            f"{snippet} exited {completed.returncode}\n--- code\n{snippet.code}--- stdout\n{completed.stdout[-3000:]}"
            f"--- stderr\n{completed.stderr[-3000:]}")


def test_the_quick_starts_run_and_skips_are_rare_and_justified():
    every = [s for document in DOCUMENTS for s in snippets(document) if s.language in RUNNERS]
    skipped = [s for s in every if s.skip_reason is not None]
    assert all(len(s.skip_reason.split()) >= 3 for s in skipped), [str(s) for s in skipped]
    assert len(skipped) <= max(1, len(every) // 5), [str(s) for s in skipped]
    readme = [s for s in every if s.document.name == "README.md"]
    assert any("vbi run" in s.code and s.skip_reason is None for s in readme)  # the ROS quick start
    assert any("vbi export" in s.code and s.skip_reason is None for s in readme)  # the monitoring quick start
    assert any("xr.open_zarr" in s.code and s.skip_reason is None for s in readme)


def test_the_snippet_parser_sees_markers_languages_and_lines(tmp_path):
    """The parser itself, on a document written here: a test that cannot tell the blocks apart would pass."""
    document = tmp_path / "doc.md"
    document.write_text("# t\n\n```bash\necho one\n```\n\n<!-- snippet: skip (needs a cluster of ours) -->\n"
                        "```python\nprint(2)\n```\n\n- item\n\n  ```sh\n  echo three\n  ```\n\n```\nplain\n```\n"
                        "- item\n\n  <!-- snippet: skip (a fragment in a list) -->\n  ```python\n  f()\n  ```\n")
    found = snippets(document)
    assert [(s.line, s.language, s.code, s.skip_reason) for s in found] == [
        (3, "bash", "echo one\n", None), (8, "python", "print(2)\n", "needs a cluster of ours"),
        (14, "sh", "echo three\n", None), (18, "", "plain\n", None), (24, "python", "f()\n", "a fragment in a list")]


def _cells(line: str) -> int:
    """Cells of a GFM table row: pipes split it unless escaped (in code spans too)."""
    return len(re.split(r"(?<!\\)\|", line.strip().strip("|")))


@pytest.mark.parametrize("document", DOCUMENTS, ids=document_id)
def test_tables_render_whole(document):
    """Every table line is in a rendered table (a blank line inside a table leaves the rest as a paragraph) and
    every row has its header's cells (extra cells are silently dropped)."""
    text = document.read_text()
    lines = text.splitlines()
    tokens = _parser().parse(text)
    in_table, in_fence = set(), set()
    for token in tokens:
        if token.type == "table_open":
            start, stop = token.map
            in_table.update(range(start, stop))
            header = _cells(lines[start])
            for number in range(start, stop):
                assert _cells(lines[number]) == header, f"{document.name}:{number + 1}: {lines[number][:80]}"
        if token.type == "fence":
            in_fence.update(range(*token.map))
    stray = [number + 1 for number, line in enumerate(lines)
             if line.strip()[:1] == line.strip()[-1:] == "|" and number not in in_table | in_fence]
    assert not stray, f"{document.name}: table lines outside a table at {stray}"
    rendered = _parser().render(text)
    assert rendered.count("<table>") == sum(t.type == "table_open" for t in tokens)


@pytest.mark.parametrize("document", DOCUMENTS, ids=document_id)
def test_yaml_snippets_parse(document):
    for snippet in snippets(document):
        if snippet.language in ("yaml", "yml"):
            try:
                yaml.safe_load(snippet.code)
            except yaml.YAMLError as error:
                pytest.fail(f"{snippet}: {error}")


def test_table_checks_catch_a_split_table(tmp_path):
    broken = tmp_path / "t.md"
    broken.write_text("| a | b |\n| --- | --- |\n| 1 | 2 |\n\n| 3 | 4 |\n")
    with pytest.raises(AssertionError, match="outside a table"):
        test_tables_render_whole(broken)
    wide = tmp_path / "w.md"
    wide.write_text("| a | b |\n| --- | --- |\n| 1 | 2 `x|y` |\n")
    with pytest.raises(AssertionError, match="w.md:3"):
        test_tables_render_whole(wide)


# --- what the quick starts produce (items 15, 16, 21) -----------------------------------------------------------

def test_the_quick_start_leaves_the_domain_to_vbi_run():
    """No runnable snippet sets ROS_DOMAIN_ID (it would turn vbi run's lease off), and the README says so."""
    for document in DOCUMENTS:
        for snippet in snippets(document):
            if snippet.language in RUNNERS and snippet.skip_reason is None:
                assert "ROS_DOMAIN_ID=" not in snippet.code, str(snippet)
    readme = " ".join((ROOT / "README.md").read_text().split())
    assert "Setting `ROS_DOMAIN_ID` yourself (to watch a run from another terminal) turns the lease off" in readme


def test_vbi_run_leases_a_domain_only_when_none_is_set(monkeypatch, tmp_path):
    """What the README's quick start says: without ROS_DOMAIN_ID vbi run leases one (held: another lease gets
    another domain); with it, the user's domain is used and nothing is leased."""
    from vbi.ros.ros_env import DomainLease
    from vbi.ros.run import RunRequest, SuiteRun

    request = RunRequest(scenario=ROOT / "msg_config/paper_three_span.yaml", speed_m_s=20.0, bag=tmp_path / "b.mcap")
    monkeypatch.delenv("ROS_DOMAIN_ID", raising=False)
    suite = SuiteRun(request)
    try:
        leased = suite.environment()["ROS_DOMAIN_ID"]
        with DomainLease(preferred=int(leased)) as other:
            assert str(other.domain_id) != leased
    finally:
        suite.close(keep_logs=False)
    monkeypatch.setenv("ROS_DOMAIN_ID", "87")
    suite = SuiteRun(request)
    try:
        assert suite.environment()["ROS_DOMAIN_ID"] == "87" and suite.lease is None
    finally:
        suite.close(keep_logs=False)


@pytest.mark.timeout(3 * BLOCK_TIMEOUT_S)  # runs the README's snippets when selected alone
def test_the_monitoring_quick_start_outputs_state_their_g_convention(ran):
    """The export of the damaged run and the README's dataset store: each says whether its accelerations
    include g, and its first sample (the deck at rest before the vehicle enters: a = 0) agrees."""
    copy, runs = ran(ROOT / "README.md")
    assert runs and all(completed.returncode == 0 for _, completed in runs)
    export = copy / "out" / "damaged"
    metadata = json.loads((export / "metadata.json").read_text())
    assert metadata["vbi.run"]["bridge_acceleration_includes_gravity"] is True
    assert metadata["vbi.run"]["gravity_m_s2"] == 9.81
    stream = metadata["vbi.export"]["streams"]["bridge_sensors_p5_acceleration"]
    assert stream["includes_gravity"] is True and stream["columns"] == ["acceleration_plus_g_m_s2"]
    first = np.load(export / "streams.npz")["bridge_sensors_p5_acceleration__values"][0]
    assert first == pytest.approx(9.81, abs=1e-9)
    import xarray as xr

    with xr.open_zarr(copy / "out" / "study.zarr") as study:
        assert study.attrs["acceleration_includes_gravity"] is False
        np.testing.assert_allclose(study.acceleration.isel(sample=0).values, 0.0, atol=1e-9)


@pytest.mark.timeout(3 * BLOCK_TIMEOUT_S)  # runs the README's snippets when selected alone
def test_the_monitoring_quick_start_export_names_its_columns(ran):
    """Tyre-load and DOF arrays have their column names (npz, CSV header with units, metadata.json)."""
    copy, _ = ran(ROOT / "README.md")
    export = copy / "out" / "damaged"
    arrays = np.load(export / "streams.npz")
    tyres = ["front_left", "front_right", "rear_left", "rear_right"]
    assert arrays["vehicle_vehicle_tyre_loads__values"].shape[1] == 4
    assert list(arrays["vehicle_vehicle_tyre_loads__columns"]) == [f"{t}_force_n" for t in tyres]
    assert arrays["vehicle_vehicle_dofs__values"].shape[1] == 7
    assert list(arrays["vehicle_vehicle_dofs__columns"]) == [
        "z_acceleration_m_s2", "theta_acceleration_rad_s2", "phi_acceleration_rad_s2", "z1_acceleration_m_s2",
        "phi1_acceleration_rad_s2", "z2_acceleration_m_s2", "phi2_acceleration_rad_s2"]
    metadata = json.loads((export / "metadata.json").read_text())
    assert metadata["vbi.export"]["tyre_names"] == {"vehicle": tyres} == metadata["vbi.run"]["tyre_names"]
    header = (export / "vehicle_vehicle_tyre_loads.csv").read_text().splitlines()[0]
    assert header == "time_s," + ",".join(f"{t}_force_n" for t in tyres)
    # the static loads at t = 0 (the vehicle at rest on the smooth road): they sum to its weight, down positive
    loads = arrays["vehicle_vehicle_tyre_loads__values"][0]
    weight_n = 9.81 * (17000.0 + 600.0 + 1000.0)
    assert loads.sum() == pytest.approx(weight_n, rel=1e-9) and np.all(loads > 0)
