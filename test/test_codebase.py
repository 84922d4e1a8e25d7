"""One home for each concept, checked on the source tree (no ROS needed; read with ``ast``, nothing imported).

- every graph topic name of :mod:`crs_common.ros.interfaces` is a string literal in exactly one source file
  outside the tests (``src/*/<pkg>/`` and ``scripts/``): the interface table itself;
- ZYX Euler conversions (scipy's ``from_euler``/``as_euler`` with ``"ZYX"``/``"zyx"``) live in one module;
- the pose-error metric is one function;
- no two modules (in one package or in two) define a public top-level class or function of the same name;
- every ``package.xml`` declares what its package imports (project and ROS packages, rosdep keys);
- no library module imports ``scipy.stats`` when it is imported (it costs each process ~1.5 CPU-s).
"""

from __future__ import annotations

import ast
import functools
import importlib.metadata
import re
import sys
import xml.etree.ElementTree as ET
from collections import defaultdict
from pathlib import Path

from crs_common.ros import interfaces as itf

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src"
PACKAGES = sorted(p.name for p in SRC.iterdir() if (p / "package.xml").is_file())


def _modules(package: str) -> list[Path]:
    """The package's library modules (``src/<pkg>/<pkg>/**.py``), tests excluded."""
    return sorted((SRC / package / package).rglob("*.py"))


def _source_files() -> list[Path]:
    return [m for p in PACKAGES for m in _modules(p)] + sorted((ROOT / "scripts").rglob("*.py"))


@functools.cache  # one parse per file for all the checks of the module (the trees are only read)
def _tree(path: Path) -> ast.Module:
    return ast.parse(path.read_text(encoding="utf-8"), filename=str(path))


def _string_literals(tree: ast.Module) -> set[str]:
    """Every string constant, including the literal parts of f-strings."""
    return {n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)}


def test_the_scan_sees_the_packages() -> None:
    assert PACKAGES == ["crs_common", "crs_pbvs", "crs_pose_estimation", "crs_robot_sim", "crs_vision_sim"]
    assert len(_source_files()) > 50


def test_each_topic_name_is_a_literal_in_exactly_one_source_file() -> None:
    table = SRC / "crs_common" / "crs_common" / "ros" / "interfaces.py"
    literals = {path: _string_literals(_tree(path)) for path in _source_files()}
    where: dict[str, list[str]] = {}
    for name in itf.TOPICS:
        where[name] = [str(p.relative_to(ROOT)) for p, lits in literals.items() if name in lits]
    assert {n: w for n, w in where.items() if w != [str(table.relative_to(ROOT))]} == {}


def _calls_with_zyx(tree: ast.Module, methods: set[str]) -> int:
    """Calls ``<x>.from_euler("ZYX", ...)``-style: a method of ``methods`` with a ZYX axis string."""
    count = 0
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr in methods:
            args = [a.value for a in node.args if isinstance(a, ast.Constant) and isinstance(a.value, str)]
            count += any(a.lower() == "zyx" for a in args)
    return count


def test_zyx_euler_conversions_live_in_one_module() -> None:
    users = [p for p in _source_files() if _calls_with_zyx(_tree(p), {"from_euler", "as_euler"})]
    assert [str(p.relative_to(ROOT)) for p in users] == ["src/crs_common/crs_common/se3.py"]


def _public_top_level(path: Path) -> set[str]:
    tree = _tree(path)
    return {
        n.name
        for n in tree.body
        if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef) and not n.name.startswith("_")
    }


def test_one_pose_error_function() -> None:
    defined = [
        (str(p.relative_to(ROOT)), name)
        for p in _source_files()
        for name in _public_top_level(p) | {n.name for n in ast.walk(_tree(p)) if isinstance(n, ast.FunctionDef)}
        if re.fullmatch(r"_?pose_errors?", name)
    ]
    assert defined == [("src/crs_common/crs_common/metrics.py", "pose_error")]


def test_no_public_name_is_defined_twice() -> None:
    """Across packages and within one: each public top-level class or function name has one module. The
    exception is ``main``, the console-script entry point every executable module has by convention."""
    owners: dict[str, list[str]] = defaultdict(list)
    for package in PACKAGES:
        for module in _modules(package):
            for name in _public_top_level(module) - {"main"}:
                owners[name].append(str(module.relative_to(SRC)))
    assert {name: where for name, where in owners.items() if len(where) > 1} == {}


def _imported_packages(package: str) -> set[str]:
    imported: set[str] = set()
    for module in _modules(package):
        for node in ast.walk(_tree(module)):
            if isinstance(node, ast.Import):
                imported |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                imported.add(node.module.split(".")[0])
    return imported


def _declared(package: str) -> set[str]:
    root = ET.parse(SRC / package / "package.xml").getroot()
    tags = ("depend", "exec_depend", "build_depend", "build_export_depend")
    return {e.text.strip() for tag in tags for e in root.iter(tag) if e.text}


#: rosdep keys (rosdistro's ``rosdep/python.yaml``) of the third-party modules the packages import.
ROSDEP_KEYS = {
    "numpy": "python3-numpy",
    "scipy": "python3-scipy",
    "cv2": "python3-opencv",
    "yaml": "python3-yaml",
    "matplotlib": "python3-matplotlib",
    "websockets": "python3-websockets",
    "rosbags": "python3-rosbags-pip",
}
#: ROS packages without wheels here (declared for a ROS install; never imported at run time here).
ROS_WITHOUT_WHEELS = {"tf2_msgs"}


def _requirements() -> set[str]:
    lines = (ROOT / "requirements.txt").read_text(encoding="utf-8").splitlines()
    return {re.split(r"[\[=<>~ ]", line.strip())[0].lower() for line in lines if line.strip() and line[0] != "#"}


def test_every_package_xml_declares_what_its_package_imports() -> None:
    """Project and ROS packages by name, other modules by rosdep key; a module without a rosdep key must at
    least be pinned in requirements.txt (rosdep cannot install it)."""
    from ament_index_python.packages import get_packages_with_prefixes

    ros = set(get_packages_with_prefixes()) | ROS_WITHOUT_WHEELS | set(PACKAGES)
    distributions = importlib.metadata.packages_distributions()
    requirements = _requirements()
    stdlib = set(sys.stdlib_module_names) | {"__future__"}
    missing: dict[str, list[str]] = {}
    for package in PACKAGES:
        declared = _declared(package)
        for module in sorted(_imported_packages(package) - stdlib - {package}):
            if module in ros or module in ROSDEP_KEYS:
                if ROSDEP_KEYS.get(module, module) not in declared:
                    missing.setdefault(package, []).append(ROSDEP_KEYS.get(module, module))
            elif not {d.lower() for d in distributions.get(module, [])} & requirements:
                missing.setdefault(package, []).append(f"{module} (neither a rosdep key nor in requirements.txt)")
    assert missing == {}


def _top_level_names(path: Path) -> set[str]:
    """Classes, functions and assigned names at the top level of a module."""
    names = _public_top_level(path)
    for node in _tree(path).body:
        if isinstance(node, ast.Assign | ast.AnnAssign):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            names |= {t.id for t in targets if isinstance(t, ast.Name)}
    return names


def test_the_readme_concept_table_names_files_that_own_what_it_says() -> None:
    """Each file of the README's concept table exists (one match under src/), and each name the concept
    column quotes is defined at the top level of one of the row's files."""
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    table = readme.split("Where each concept of DESIGN.md lives", 1)[1].split("\n\n", 2)[1]
    rows = [line.split("|")[1:3] for line in table.splitlines()[2:]]
    assert len(rows) >= 20
    library = [p for p in SRC.rglob("*.py") if "/test/" not in p.as_posix()]
    problems = []
    for concept, owner in rows:
        files = []
        for token in re.findall(r"`([^`]+\.py)`", owner):
            matches = [p for p in library if p.as_posix().endswith("/" + token.removeprefix("src/"))]
            if len(matches) != 1:
                problems.append(f"{token}: {len(matches)} files")
            files += matches
        defined = set().union(*(_top_level_names(f) for f in files)) if files else set()
        for name in re.findall(r"`([A-Za-z_]\w*)`", concept):
            if name not in defined:
                problems.append(f"{name} ({concept.strip()}): not defined in {owner.strip()}")
    assert problems == []


def test_the_package_graph_is_acyclic_with_the_core_at_the_bottom() -> None:
    """What colcon orders the build by: the project dependencies of the package.xml files."""
    deps = {p: _declared(p) & set(PACKAGES) for p in PACKAGES}
    order: list[str] = []
    while len(order) < len(PACKAGES):
        ready = sorted(p for p in PACKAGES if p not in order and deps[p] <= set(order))
        assert ready, f"a dependency cycle among {sorted(set(PACKAGES) - set(order))}"
        order += ready
    assert deps["crs_common"] == set() and order[0] == "crs_common" and order[-1] == "crs_pbvs"


def _import_time_imports(node: ast.AST) -> list[ast.Import | ast.ImportFrom]:
    """The import statements that run when the module is imported: everywhere but inside function bodies."""
    if isinstance(node, ast.Import | ast.ImportFrom):
        return [node]
    if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda):
        return []
    return [imp for child in ast.iter_child_nodes(node) for imp in _import_time_imports(child)]


def test_no_module_imports_scipy_stats_at_import_time() -> None:
    """``scipy.stats`` costs ~1.5 CPU-s to import, as much as the rest of a node's imports: every executable, each
    multi-process test and each cycle of the shutdown stress test would pay it (the EKF's chi-square gate uses
    ``scipy.special.gammaincinv``). Inside a function (imported when called) it is allowed."""
    offenders = []
    for path in _source_files():
        for imp in _import_time_imports(_tree(path)):
            if isinstance(imp, ast.Import):
                modules = [a.name for a in imp.names]
            else:
                base = imp.module or ""
                modules = [base, *(f"{base}.{a.name}" for a in imp.names)] if imp.level == 0 else []
            if any(m == "scipy.stats" or m.startswith("scipy.stats.") for m in modules):
                offenders.append(f"{path.relative_to(ROOT)}:{imp.lineno}")
    assert offenders == []
