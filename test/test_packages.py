"""Every ament package declares the crs_* packages it imports, and the declared graph has a build order.

No ``colcon`` here, so this checks what ``colcon build`` relies on: each ``src/<pkg>/package.xml`` names
every sibling package its code imports (``exec_depend``) or its tests import (``test_depend`` or
``exec_depend``), and the dependency graph is acyclic (a topological order exists).
"""

import ast
import xml.etree.ElementTree as ET
from graphlib import CycleError, TopologicalSorter
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"
PACKAGES = sorted(p.parent.name for p in SRC.glob("*/package.xml"))


def _declared(pkg: str, tags: tuple[str, ...]) -> set[str]:
    root = ET.parse(SRC / pkg / "package.xml").getroot()
    assert root.get("format") == "3" and root.findtext("name") == pkg
    return {e.text or "" for tag in tags for e in root.iter(tag)} & set(PACKAGES)


def _imported(folder: Path) -> set[str]:
    found: set[str] = set()
    for path in folder.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                found.update(alias.name.split(".")[0] for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                found.add(node.module.split(".")[0])
    return found & set(PACKAGES)


def test_there_are_five_ament_python_packages():
    assert PACKAGES == ["crs_common", "crs_pbvs", "crs_pose_estimation", "crs_robot_sim", "crs_vision_sim"]
    for pkg in PACKAGES:
        assert (SRC / pkg / "resource" / pkg).is_file()
        root = ET.parse(SRC / pkg / "package.xml").getroot()
        assert root.findtext("export/build_type") == "ament_python"
        assert f"script_dir=$base/lib/{pkg}" in (SRC / pkg / "setup.cfg").read_text(encoding="utf-8")


def test_every_imported_sibling_package_is_declared():
    missing = {}
    for pkg in PACKAGES:
        run = _imported(SRC / pkg / pkg) - {pkg} - _declared(pkg, ("exec_depend", "depend"))
        tests = _imported(SRC / pkg / "test") - {pkg} - _declared(pkg, ("exec_depend", "depend", "test_depend"))
        if run or tests:
            missing[pkg] = sorted(run | tests)
    assert missing == {}


def test_the_declared_dependencies_have_a_build_order_with_the_common_core_first():
    graph = {pkg: _declared(pkg, ("exec_depend", "depend", "build_depend")) for pkg in PACKAGES}
    try:
        order = list(TopologicalSorter(graph).static_order())
    except CycleError as exc:  # pragma: no cover - the assertion message is the point
        raise AssertionError(f"dependency cycle: {exc.args[1]}") from None
    assert order[0] == "crs_common" and order[-1] == "crs_pbvs"
    assert graph["crs_common"] == set()
