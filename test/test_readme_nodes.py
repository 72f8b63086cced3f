"""The README's node reference is what the nodes declare.

``tools/gen_node_docs.py`` instantiates every node and writes its topics, services and
parameters between the README's ``nodes`` markers; these tests fail when the README no longer
matches, or when a node declares a parameter, topic or service the README does not name.
"""

from __future__ import annotations

import re

import pytest
from ros_helpers import REPO, load_tool

pytestmark = pytest.mark.ros





gen = load_tool("gen_node_docs")


@pytest.fixture(scope="module")
def docs():
    return gen.describe_nodes()


@pytest.fixture(scope="module")
def section() -> str:
    return gen.readme_section((REPO / "README.md").read_text())


def _node_part(section: str, executable: str) -> str:
    """The README text of one node: from its heading to the next one."""
    match = re.search(rf"^### `{re.escape(executable)}`$(.*?)(?=^### |\Z)", section,
                      flags=re.MULTILINE | re.DOTALL)  # fmt: skip
    assert match, f"README: no section for node {executable}"
    return match.group(1)


def test_readme_section_is_what_the_generator_writes(docs, section):
    expected = gen.render(docs)
    assert section == expected, "README node reference is stale: run python tools/gen_node_docs.py"


def test_every_declared_parameter_is_documented_under_its_node(docs, section):
    for doc in docs:
        part = _node_part(section, doc.executable)
        documented = set(re.findall(r"^\| `([^`]+)` \|", part, flags=re.MULTILINE))
        missing = doc.parameter_names - documented
        assert not missing, f"{doc.executable} declares parameters the README lacks: {missing}"
        stale = documented - doc.parameter_names
        assert not stale, f"README lists parameters {doc.executable} does not declare: {stale}"
    for implicit in gen.IMPLICIT_PARAMETERS:
        assert f"`{implicit}`" in section


def test_every_topic_and_service_is_documented_under_its_node(docs, section):
    for doc in docs:
        part = _node_part(section, doc.executable)
        for name in [*doc.publishes, *doc.subscribes, *doc.services]:
            assert f"`{name}`" in part, f"{doc.executable}: {name} is not in the README"


def test_the_documented_graph_has_every_node_and_the_contract_topics(docs, section):
    names = {d.executable for d in docs}
    assert names == set(gen.NODES)
    diagram = section.split("```mermaid", 1)[1].split("```", 1)[0]
    for node in gen.GRAPH_NODES:
        assert node in diagram
    # docs/ros_graph.md: who publishes and subscribes what.
    by_name = {d.executable: d for d in docs}
    assert "human/hand" in by_name["skeleton_adapter"].publishes
    assert {"human/hand", "joint_states"} <= set(by_name["dmp_node"].subscribes)
    assert {"lwr/joint_trajectory", "dmp/cartesian_setpoint", "dmp/markers"} <= set(
        by_name["dmp_node"].publishes
    )
    assert set(by_name["dmp_node"].services) == {"dmp/start", "dmp/reset"}
    assert {"joint_states", "lwr/ee_pose"} <= set(by_name["lwr_driver"].publishes)
    assert "lwr/joint_trajectory" in by_name["lwr_driver"].subscribes
    assert "/clock" in by_name["bag_replay"].publishes
