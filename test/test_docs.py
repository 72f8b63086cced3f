"""The interface pages in docs/ stay true to the code: the CLI page to the parser, the
metrics page to what evaluate and demo write."""

from __future__ import annotations

import argparse
import ast
import re
from pathlib import Path

from dmp_handover.cli import build_parser
from dmp_handover.experiment.results import Result

DOCS = Path(__file__).resolve().parents[1] / "docs"
PACKAGE = Path(__file__).resolve().parents[1] / "dmp_handover"


def _subcommands() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def _documented_sections(text: str) -> dict[str, str]:
    parts = re.split(r"^## `([a-z-]+)`\s*$", text, flags=re.M)
    return dict(zip(parts[1::2], parts[2::2], strict=True))


def test_every_subcommand_and_option_is_documented_and_nothing_else():
    sections = _documented_sections((DOCS / "cli.md").read_text())
    commands = _subcommands()
    assert set(sections) == set(commands), "docs/cli.md sections vs dmp-handover's commands"
    for name, sub in commands.items():
        options = {s for a in sub._actions for s in a.option_strings if s.startswith("--")}
        options.discard("--help")
        positionals = {_positional(a) for a in sub._actions if not a.option_strings}
        documented = set(re.findall(r"^\| `(--[a-z-]+)", sections[name], flags=re.M))
        assert documented == options, f"docs/cli.md `{name}`: {documented} vs parser {options}"
        rows = set(re.findall(r"^\| `([A-Z]+)", sections[name], flags=re.M))
        assert rows == positionals, f"docs/cli.md `{name}` positionals: {rows} vs {positionals}"


def _positional(action: argparse.Action) -> str:
    """``BAG`` for ``bag`` and for ``bags`` taking several (``BAG ...`` in the page)."""
    name = (action.metavar or action.dest).upper()
    return name[:-1] if action.nargs in ("*", "+") and name.endswith("S") else name


def _written_keys(path: Path, function: str) -> set[str]:
    """String keys of the dict literals and ``update`` calls in ``function`` of ``path``."""
    tree = ast.parse(path.read_text())
    keys: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef) and node.name == function:
            for inner in ast.walk(node):
                if isinstance(inner, ast.Dict):
                    keys |= {k.value for k in inner.keys
                             if isinstance(k, ast.Constant) and isinstance(k.value, str)}
    return keys


def test_every_metrics_key_written_is_documented():
    text = (DOCS / "metrics.md").read_text()
    documented = set(re.findall(r"`([a-z_0-9]+)`", text))
    written = set(Result._names()) | {"demo", "results"}  # the rows, and the file's own keys
    demo = PACKAGE / "orchestration"
    written |= _written_keys(demo / "results.py", "demo_metrics")
    written |= _written_keys(demo / "demo.py", "run_demo") - {"bag_replay"}
    assert written - documented == set(), f"not in docs/metrics.md: {written - documented}"


def test_every_topic_and_service_of_the_nodes_is_on_the_ros_graph_page():
    import sys

    sys.path.insert(0, str(PACKAGE.parent / "tools"))
    try:
        import gen_node_docs
    finally:
        sys.path.pop(0)
    text = (DOCS / "ros_graph.md").read_text()
    names = set(re.findall(r"`/?([a-z_<>/]+)`", text))
    missing = []
    for doc in gen_node_docs.describe_nodes():
        for topic in [*doc.publishes, *doc.subscribes, *doc.services]:
            if topic.lstrip("/") not in names:
                missing.append(f"{doc.executable}: {topic}")
    assert not missing, f"not in docs/ros_graph.md: {missing}"


def test_the_dmp_file_keys_are_documented(tmp_path):
    import numpy as np
    import yaml

    from dmp_handover.dmp import DMP

    t = np.linspace(0.0, 1.0, 200)
    dmp = DMP.learn(t, np.column_stack([t**2, t]), n_basis=10)
    data = yaml.safe_load(dmp.save(tmp_path / "d.yaml").read_text())
    text = (DOCS / "dmp.md").read_text()
    table = set(re.findall(r"^\| `([a-z_]+)`", text, flags=re.M))
    assert set(data) == table, f"docs/dmp.md file keys vs save: {set(data) ^ table}"
    nested = set(data["parameters"]) | set(data["demonstration"])
    assert nested <= set(re.findall(r"`([A-Za-z_]+)`", text)), nested


# ------------------------------------------------------------------ the recording format
REPO = PACKAGE.parent
#: Bundled bags whose /experiment/info the page must cover: a synthetic one, a raw and a
#: processed KTH recording (the importer writes different fields for the two kinds).
INFO_BAGS = ("bags/handover_00", "bags/kth/P1_S1_handover_2", "bags/kth/P3_S1_handover_2")


def _section(text: str, heading: str) -> str:
    """The body of the ``###`` (or ``##``) section ``heading`` of a page, up to the next one."""
    match = re.search(rf"^#{{2,3}} {re.escape(heading)}\s*$(.*?)(?=^#{{2,3}} |\Z)", text,
                      flags=re.M | re.S)  # fmt: skip
    assert match, f"docs/recordings.md: no section {heading!r}"
    return match.group(1)


def _quoted(text: str) -> set[str]:
    return set(re.findall(r"`([^`]+)`", text))


def _keys(value) -> set[str]:
    """Every key of a JSON value, at any depth."""
    if isinstance(value, dict):
        return set(value) | {k for v in value.values() for k in _keys(v)}
    if isinstance(value, list):
        return {k for v in value for k in _keys(v)}
    return set()


def test_every_topic_type_and_frame_of_the_contract_is_on_the_recordings_page():
    from dmp_handover.recordings import contract

    text = (DOCS / "recordings.md").read_text()
    quoted = _quoted(_section(text, "Topics")) | _quoted(_section(text, "Frames"))
    wanted = {contract.mocap_topic(s, g) for s in contract.SUBJECTS for g in contract.SEGMENTS}
    wanted |= {contract.SKELETON_TOPIC, contract.INFO_TOPIC, contract.POSE_STAMPED,
               contract.MARKER_ARRAY, contract.STRING, contract.MOCAP_FRAME,
               contract.CAMERA_FRAME, "lwr_base", *contract.SUBJECTS, *contract.SEGMENTS}
    assert wanted - quoted == set(), f"not in docs/recordings.md: {wanted - quoted}"
    rows = dict(re.findall(r"^\| `(/[^`]+)` \| `([^`]+)`", text, flags=re.M))
    assert rows == {"/mocap/<subject>/<segment>": contract.POSE_STAMPED,
                    contract.SKELETON_TOPIC: contract.MARKER_ARRAY,
                    contract.INFO_TOPIC: contract.STRING}, "the topic table's types"
    assert contract.expected_type(contract.mocap_topic("giver", "hand")) == contract.POSE_STAMPED


def test_the_skeleton_table_is_the_joint_order_of_the_code():
    from dmp_handover.recordings.azure_kinect import IDS_PER_BODY, JOINT_NAMES

    section = _section((DOCS / "recordings.md").read_text(), "The skeleton (`/body_tracking_data`)")
    documented = {int(i): name for i, name in re.findall(r"\| (\d+) \| `([A-Z_]+)`", section)}
    assert documented == dict(enumerate(JOINT_NAMES))
    assert f"id = body_id * {IDS_PER_BODY} + joint" in section


def test_every_info_field_and_custom_datum_of_the_bundled_bags_is_documented():
    import yaml

    from dmp_handover.recordings import load_recording

    text = (DOCS / "recordings.md").read_text()
    info_doc = _quoted(_section(text, "`/experiment/info`"))
    custom_doc = _quoted(_section(text, "`metadata.yaml` custom data"))
    missing = []
    for bag in INFO_BAGS:
        info = load_recording(REPO / bag, skeleton=False).info
        missing += [f"{bag}: info {k}" for k in sorted(_keys(info) - info_doc)]
        meta = yaml.safe_load((REPO / bag / "metadata.yaml").read_text())
        custom = meta["rosbag2_bagfile_information"]["custom_data"]
        missing += [f"{bag}: custom_data {k}" for k in sorted(set(custom) - custom_doc)]
    assert not missing, f"not in docs/recordings.md: {missing}"


# ------------------------------------------------------------------ self-contained references
#: Files still being rewritten elsewhere that keep such references for now (to be emptied).
REFERENCES_ALLOWED: frozenset[str] = frozenset()
#: A file outside the repository, or a tracker's issue number ("issue 7", "issues 7 and 8").
OUTSIDE_REFERENCE = re.compile(r"CONTRACTS(\.md)?|\bissues? #?\d+", re.IGNORECASE)
#: This file names what it looks for (its own examples are checked below instead).
THIS_FILE = Path(__file__).resolve().relative_to(REPO).as_posix()


def _tracked_sources() -> list[str]:
    import subprocess

    listed = subprocess.run(["git", "ls-files"], cwd=REPO, capture_output=True, text=True,
                            check=True).stdout.split()  # fmt: skip
    return [p for p in listed
            if p.endswith((".py", ".md", ".yaml")) or Path(p).name == "Makefile"]  # fmt: skip


def test_no_reference_to_a_file_outside_the_repository_nor_to_an_issue_number():
    found = []
    sources = _tracked_sources()
    assert "dmp_handover/cli.py" in sources and "Makefile" in sources  # the listing works
    for path in sources:
        if path in REFERENCES_ALLOWED or path == THIS_FILE or not (REPO / path).is_file():
            continue
        for number, line in enumerate((REPO / path).read_text().splitlines(), start=1):
            if OUTSIDE_REFERENCE.search(line):
                found.append(f"{path}:{number}: {line.strip()}")
    assert not found, "references to CONTRACTS.md or issue numbers:\n" + "\n".join(found)


def test_the_reference_pattern_finds_what_it_must():
    for text in ("see CONTRACTS.md §2", "(CONTRACTS §1)", "robustness (issue 8)", "issues 7, 8",
                 "Issue #14"):  # fmt: skip
        assert OUTSIDE_REFERENCE.search(text), text
    for text in ("synchros2 PR #84", "docs/performance.md #10-#12", "the issue's targets"):
        assert not OUTSIDE_REFERENCE.search(text), text
