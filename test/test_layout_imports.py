"""The layout's import rules, checked on the import graph of the files under ``src/``.

Every ``import`` and ``from ... import`` is read with :mod:`ast` (module level and inside functions, as
lazy imports are still dependencies), relative imports are resolved, and a string constant that names
one of the project's modules (``"dov_align_ros.offline.experiments.table2"``, as handed to
``importlib.import_module``) counts as an import too. The rules (issue 9):

- ``dov_align_ros.core`` is ROS-free: the standard library and numpy only (no rclpy or ROS messages,
  no rosbags, matplotlib, yaml, tqdm), nothing of ``ros``/``offline``/the package facade above it, and
  nothing of the simulator (its physics is the estimator's independent twin);
- nothing in ``imu_sim_ros`` imports ``dov_align_ros`` (truth and estimator are written independently);
- the simulator's physics (``imu_sim_ros`` outside ``imu_sim_ros.ros``) imports numpy, scipy and yaml only:
  no ROS, rosbags or matplotlib, and nothing of its ROS node ``imu_sim_ros.ros`` (so not rclpy through it);
- the simulator's node ``imu_sim_ros.ros`` imports the physics, rclpy and the ROS messages, and numpy,
  scipy and yaml; nothing else;
- ``dov_align_ros.offline`` does not import ``imu_sim_ros.ros`` (a ROS adapter, as ``dov_align_ros.ros``),
  and ``dov_align_ros.core`` nothing of the simulator at all;
- ``dov_align_ros.ros`` and ``dov_align_ros.offline`` never import each other (they meet in ``core``);
- no module inside ``dov_align_ros`` imports the facade ``dov_align_ros/__init__.py``;
- no two layers import each other (the layer graph is acyclic).

``test_rules_catch_violations`` runs the same checker on a small tree with one violation of each rule.
"""

from __future__ import annotations

import ast
import re
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
OWN = ("dov_align_ros", "imu_sim_ros")
ROS = {"rclpy", "rcl_interfaces", "rosidl_runtime_py", "builtin_interfaces", "std_msgs", "std_srvs",
       "sensor_msgs", "geometry_msgs", "diagnostic_msgs", "rosgraph_msgs", "ament_index_python"}
CORE_THIRD_PARTY = {"numpy"}
SIM_THIRD_PARTY = {"numpy", "scipy", "yaml"}
_MODULE_NAME = re.compile(r"(dov_align_ros|imu_sim_ros)(\.[A-Za-z_]\w*)+")


def module_name(path: Path, src: Path) -> tuple[str, bool]:
    """Dotted name of a source file and whether it is a package ``__init__``."""
    parts = list(path.relative_to(src).with_suffix("").parts)
    is_pkg = parts[-1] == "__init__"
    if is_pkg:
        parts.pop()
    return ".".join(parts), is_pkg


def imports_of(path: Path, src: Path) -> Iterator[tuple[str, int]]:
    """(imported module, line) for every import in the file, relative ones resolved."""
    name, is_pkg = module_name(path, src)
    package = name if is_pkg else name.rpartition(".")[0]
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            yield target, node.lineno
            for alias in node.names:  # `from . import messages` imports the submodule
                yield f"{target}.{alias.name}", node.lineno
        elif (isinstance(node, ast.Constant) and isinstance(node.value, str)
              and _MODULE_NAME.fullmatch(node.value)):
            yield node.value, node.lineno


def layer_of(module: str) -> str | None:
    """The layer of one of the project's modules (``core``, ``ros``, ``offline``, ``facade``, and the
    simulator's ``sim`` (physics) and ``sim_ros`` (its node, ``imu_sim_ros.ros``))."""
    parts = module.split(".")
    if parts[0] == "imu_sim_ros":
        return "sim_ros" if len(parts) > 1 and parts[1] == "ros" else "sim"
    if parts[0] != "dov_align_ros":
        return None
    if len(parts) == 1 or parts[1] == "__version__":
        return "facade"
    return parts[1] if parts[1] in ("core", "ros", "offline") else "facade"


def _third_party(target: str) -> str | None:
    root = target.split(".")[0]
    if root in OWN or root in sys.stdlib_module_names or root == "__future__":
        return None
    return root


def violations(src: Path) -> list[str]:
    """Every broken rule, as ``file:line: rule``; empty when the layout holds."""
    out: list[str] = []
    edges: dict[tuple[str, str], str] = {}
    for path in sorted(src.rglob("*.py")):
        name, _ = module_name(path, src)
        here = layer_of(name)
        if here is None:
            continue
        where = f"{path.relative_to(src)}"
        seen: set[tuple[str, int]] = set()
        for target, line in imports_of(path, src):
            if (target, line) in seen:
                continue
            seen.add((target, line))
            there = layer_of(target)
            root = _third_party(target)
            at = f"{where}:{line}: {name} imports {target}"
            if here == "core":
                if root in ROS:
                    out.append(f"{at}: core imports ROS")
                elif root is not None and root not in CORE_THIRD_PARTY:
                    out.append(f"{at}: core imports {root} (core is numpy only)")
                if there in ("ros", "offline", "facade", "sim", "sim_ros"):
                    out.append(f"{at}: core imports a layer above it ({there})")
            if here in ("sim", "sim_ros") and there not in (None, "sim", "sim_ros"):
                out.append(f"{at}: the simulator imports the alignment")
            if here == "sim":
                if there == "sim_ros":
                    out.append(f"{at}: the simulator's physics imports its ROS node")
                if root in ROS:
                    out.append(f"{at}: the simulator's physics imports ROS")
                elif root is not None and root not in SIM_THIRD_PARTY:
                    out.append(f"{at}: the simulator imports {root}")
            if here == "sim_ros" and root is not None and root not in SIM_THIRD_PARTY | ROS:
                out.append(f"{at}: the simulator's node imports {root}")
            if {here, there} == {"ros", "offline"}:
                out.append(f"{at}: ros and offline import each other's modules")
            if here == "offline" and there == "sim_ros":
                out.append(f"{at}: offline imports the simulator's ROS node")
            if there == "facade" and here != "facade" and target.split(".")[0] == "dov_align_ros" \
                    and name != "dov_align_ros":
                out.append(f"{at}: a module imports the package facade")
            if there is not None and there != here:
                edges.setdefault((here, there), at)
    for (a, b), at in sorted(edges.items()):
        if a < b and (b, a) in edges:
            out.append(f"layers {a} and {b} import each other: {at} / {edges[(b, a)]}")
    return _once_per_line(out)


def _once_per_line(found: list[str]) -> list[str]:
    """``from m import name`` yields both ``m`` and ``m.name``: report a broken rule once per line."""
    seen: set[tuple[str, str]] = set()
    out = []
    for v in found:
        key = (v.split(" ", 1)[0], v.rsplit(": ", 1)[-1])
        if key not in seen:
            seen.add(key)
            out.append(v)
    return out


def test_layout_rules_hold_on_src():
    found = violations(SRC)
    assert found == [], "\n".join(found)


def test_checker_sees_the_whole_tree():
    """The rules look at every source file, including imports inside functions."""
    files = {module_name(p, SRC)[0] for p in SRC.rglob("*.py")}
    assert {"dov_align_ros.core.pipeline", "dov_align_ros.ros.alignment_node",
            "dov_align_ros.offline.replay", "imu_sim_ros.simulator", "imu_sim_ros.ros.sim_node"} <= files
    assert layer_of("imu_sim_ros.ros.sim_node") == "sim_ros" and layer_of("imu_sim_ros.simulator") == "sim"
    assert layer_of("imu_sim_ros.ros") == "sim_ros" and layer_of("imu_sim_ros") == "sim"
    lazy = set(imports_of(SRC / "dov_align_ros" / "offline" / "play.py", SRC))
    assert any(t == "rclpy" for t, _ in lazy)  # imported inside a function there


def _tree(tmp_path: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        p = tmp_path / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    for pkg in ("dov_align_ros", "dov_align_ros/core", "dov_align_ros/ros", "dov_align_ros/offline",
                "imu_sim_ros", "imu_sim_ros/ros"):
        (tmp_path / pkg).mkdir(parents=True, exist_ok=True)
        (tmp_path / pkg / "__init__.py").touch()
    return tmp_path


def test_rules_catch_violations(tmp_path):
    src = _tree(tmp_path, {
        "dov_align_ros/core/good.py": "import math\nimport numpy as np\nfrom .other import x\n",
        "dov_align_ros/core/other.py": "x = 1\n",
        "dov_align_ros/core/bad_ros.py": "def f():\n    import rclpy\n    return rclpy\n",
        "dov_align_ros/core/bad_plot.py": "from matplotlib import pyplot\n",
        "dov_align_ros/core/bad_up.py": "from ..offline import replay\n",
        "dov_align_ros/core/bad_sim.py": "from imu_sim_ros.truth import Truth\n",
        "dov_align_ros/ros/bad_cross.py": "from ..offline.reader import BagReader\n",
        "dov_align_ros/offline/bad_name.py":
            "import importlib\nM = importlib.import_module('dov_align_ros.ros.params')\n",
        "dov_align_ros/offline/bad_facade.py": "from dov_align_ros import AlignmentPipeline\n",
        "imu_sim_ros/bad.py": "from dov_align_ros.core.rotations import skew\n",
        "imu_sim_ros/good_sim.py": "import numpy as np\nimport yaml\n"
                                   "from scipy.spatial.transform import Rotation\nfrom .units import DEG\n",
        "imu_sim_ros/bad_ros.py": "def f():\n    from sensor_msgs.msg import Imu\n    return Imu\n",
        "imu_sim_ros/bad_node.py": "from .ros.sim_node import main\n",
        "imu_sim_ros/bad_plot.py": "import matplotlib\n",
        "imu_sim_ros/ros/good_node.py": "import numpy as np\nimport rclpy\nfrom sensor_msgs.msg import Imu\n"
                                        "from ..simulator import Simulator\nfrom .runtime import run_node\n",
        "imu_sim_ros/ros/bad_align.py": "def f():\n    from dov_align_ros.ros.runtime import run_node\n",
        "imu_sim_ros/ros/bad_units.py": "from dov_align_ros.core.units import sec_nanosec\n",
        "imu_sim_ros/ros/bad_bag.py": "import rosbags\n",
        "dov_align_ros/ros/good_runtime.py": "from imu_sim_ros.ros.runtime import run_node\n",
        "dov_align_ros/offline/bad_simnode.py": "from imu_sim_ros.ros.sim_node import default_config_file\n",
        "dov_align_ros/offline/good_sim.py": "from imu_sim_ros.simulator import Simulator\n",
        "dov_align_ros/core/bad_simros.py": "from imu_sim_ros.ros import runtime\n",
    })
    found = violations(src)
    text = "\n".join(found)
    for file, rule in [
        ("core/bad_ros.py:2", "core imports ROS"),
        ("core/bad_plot.py:1", "core imports matplotlib"),
        ("core/bad_up.py:1", "core imports a layer above it (offline)"),
        ("core/bad_sim.py:1", "core imports a layer above it (sim)"),
        ("ros/bad_cross.py:1", "ros and offline import each other's modules"),
        ("offline/bad_name.py:2", "ros and offline import each other's modules"),
        ("offline/bad_facade.py:1", "a module imports the package facade"),
        ("imu_sim_ros/bad.py:1", "the simulator imports the alignment"),
        ("imu_sim_ros/bad_ros.py:2", "the simulator's physics imports ROS"),
        ("imu_sim_ros/bad_node.py:1", "the simulator's physics imports its ROS node"),
        ("imu_sim_ros/bad_plot.py:1", "the simulator imports matplotlib"),
        ("imu_sim_ros/ros/bad_align.py:2", "the simulator imports the alignment"),
        ("imu_sim_ros/ros/bad_units.py:1", "the simulator imports the alignment"),
        ("imu_sim_ros/ros/bad_bag.py:1", "the simulator's node imports rosbags"),
        ("offline/bad_simnode.py:1", "offline imports the simulator's ROS node"),
        ("core/bad_simros.py:1", "core imports a layer above it (sim_ros)"),
    ]:
        assert any(file in v and rule in v for v in found), f"{file}: {rule} not reported in\n{text}"
    assert any(v.startswith("layers offline and ros import each other") for v in found), text
    flagged = {v.split(":", 1)[0] for v in found if not v.startswith("layers ")}
    assert not any("/good" in f or f.endswith("other.py") for f in flagged), text
    assert any(v.startswith("layers ros and sim_ros import each other") for v in found), text
    assert any(v.startswith("layers sim and sim_ros import each other") for v in found), text


def test_source_tree_finds_its_config(monkeypatch):
    """Run from the source tree (no ament index), the tools find ``config/`` at the repository root."""
    config = SRC.parent / "config" / "sim_table1.yaml"
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    monkeypatch.setitem(sys.modules, "ament_index_python.packages", None)  # importing it fails
    from dov_align_ros.offline.experiments.runner import config_path
    from imu_sim_ros.ros.sim_node import default_config_file

    assert config_path("sim_table1.yaml") == config
    assert Path(default_config_file()) == config


def test_installed_config_is_found_without_the_ament_index(monkeypatch, tmp_path):
    """Installed by pip into a prefix and run without ``AMENT_PREFIX_PATH`` (a venv nobody sourced), the
    experiments find the config files under the interpreter's ``share/dov_align_ros/config``."""
    shipped = tmp_path / "share" / "dov_align_ros" / "config" / "only_installed.yaml"
    shipped.parent.mkdir(parents=True)
    shipped.write_text("{}\n")
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    monkeypatch.setitem(sys.modules, "ament_index_python.packages", None)  # importing it fails
    monkeypatch.setattr(sys, "prefix", str(tmp_path))
    from dov_align_ros.offline.experiments.runner import config_path

    assert config_path("only_installed.yaml") == shipped
    with pytest.raises(FileNotFoundError, match="share"):
        config_path("shipped_nowhere.yaml")


def test_simulator_loads_no_ros_and_nothing_of_the_alignment():
    """Importing every module of ``imu_sim_ros`` (its node's too: rclpy waits until the node runs) loads
    no rclpy, no ROS message and nothing of ``dov_align_ros``."""
    import subprocess

    modules = sorted(module_name(p, SRC)[0] for p in (SRC / "imu_sim_ros").rglob("*.py"))
    assert {"imu_sim_ros.simulator", "imu_sim_ros.ros.sim_node", "imu_sim_ros.ros.runtime"} <= set(modules)
    refused = sorted(ROS | {"dov_align_ros"})
    code = ("import importlib, sys\n"
            f"for m in {modules!r}:\n"
            "    importlib.import_module(m)\n"
            f"bad = sorted(m for m in sys.modules if m.split('.')[0] in {refused!r})\n"
            "assert not bad, bad\n"
            "print(len([m for m in sys.modules if m.startswith('imu_sim_ros')]))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                          env={"PYTHONPATH": str(SRC), "PATH": "/usr/bin:/bin"})
    assert proc.returncode == 0, proc.stderr
    assert int(proc.stdout) == len(modules)


def test_public_api_from_the_package_is_lazy_and_complete():
    """``import dov_align_ros`` imports no rclpy, rosbags or matplotlib; each API name resolves."""
    import subprocess

    code = ("import sys, dov_align_ros as d\n"
            "heavy = [m for m in ('rclpy', 'rosbags', 'matplotlib') if m in sys.modules]\n"
            "assert not heavy, heavy\n"
            "from dov_align_ros import AlignmentConfig, AlignmentPipeline, DovAlignError\n"
            "assert 'rosbags' not in sys.modules\n"
            "from dov_align_ros import ReplayOptions, replay_bag\n"
            "assert 'rclpy' not in sys.modules and 'matplotlib' not in sys.modules\n"
            "print(sorted(d.__all__))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                          env={"PYTHONPATH": str(SRC), "PATH": "/usr/bin:/bin"})
    assert proc.returncode == 0, proc.stderr
    import dov_align_ros
    from dov_align_ros.core.pipeline import AlignmentPipeline
    from dov_align_ros.offline.replay import replay_bag

    assert dov_align_ros.AlignmentPipeline is AlignmentPipeline and dov_align_ros.replay_bag is replay_bag
    for name in dov_align_ros.__all__:
        assert getattr(dov_align_ros, name) is not None


def test_library_modules_declare_all():
    """Every library module lists its public names in ``__all__``, and each listed name exists."""
    entry_points = {"cli", "alignment_node", "monitor", "bench"}
    for path in sorted((SRC / "dov_align_ros").rglob("*.py")):
        name, is_pkg = module_name(path, SRC)
        if is_pkg or path.stem in entry_points or ".experiments." in name:
            continue
        tree = ast.parse(path.read_text())
        declared = [n for n in tree.body if isinstance(n, ast.Assign)
                    and any(isinstance(t, ast.Name) and t.id == "__all__" for t in n.targets)]
        assert declared, f"{name} has no __all__"
        listed = ast.literal_eval(declared[0].value)
        defined = {n.name for n in tree.body if isinstance(n, (ast.FunctionDef, ast.ClassDef))}
        for n in tree.body:
            if isinstance(n, (ast.Assign, ast.AnnAssign)):
                defined |= {t.id for t in (n.targets if isinstance(n, ast.Assign) else [n.target])
                            if isinstance(t, ast.Name)}
            elif isinstance(n, ast.ImportFrom):
                defined |= {a.asname or a.name for a in n.names}
        missing = [x for x in listed if x not in defined]
        assert not missing, f"{name}.__all__ lists undefined {missing}"


def test_results_are_typed_end_to_end():
    """Replay outcomes carry ``AlignmentResult`` (no ``Any``), read without ``getattr`` fallbacks."""
    import typing

    from dov_align_ros.core.result import AlignmentResult
    from dov_align_ros.offline.replay import HistoryPoint, ReplayOutcome

    assert typing.get_type_hints(ReplayOutcome)["result"] is AlignmentResult
    assert typing.get_type_hints(HistoryPoint)["result"] is AlignmentResult
    for rel in ("offline/report.py", "offline/plots.py"):
        tree = ast.parse((SRC / "dov_align_ros" / rel).read_text())
        calls = [n.lineno for n in ast.walk(tree) if isinstance(n, ast.Call)
                 and isinstance(n.func, ast.Name) and n.func.id in ("getattr", "hasattr")]
        assert not calls, f"{rel}: getattr/hasattr at lines {calls}"


# rosdep key of each Python distribution in setup.py's install_requires, as rosdistro's rosdep/python.yaml
# has them (rosbags: a pip key, in rosdistro since June 2023; None would mean no key, see package.xml)
ROSDEP_KEYS = {"numpy": "python3-numpy", "scipy": "python3-scipy", "PyYAML": "python3-yaml",
               "matplotlib": "python3-matplotlib", "tqdm": "python3-tqdm", "rosbags": "python3-rosbags-pip",
               "apsw": None}  # None: no key of its own, package.xml says where it comes from
IMPORT_NAMES = {"PyYAML": "yaml", "dask": "distributed"}  # dask[distributed]: its client is `distributed`
TOOL_EXTRAS = ("ros", "test")  # extras_require that install tools, not imports of src/


def _install_requires() -> list[str]:
    tree = ast.parse((SRC.parent / "setup.py").read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.keyword) and node.arg == "install_requires":
            return [re.split(r"[<>=!~ ;\[]", s, maxsplit=1)[0] for s in ast.literal_eval(node.value)]
    raise AssertionError("setup.py has no install_requires")


def _optional_requires() -> list[str]:
    """Distributions of setup.py's extras_require that src/ imports (all but the tool extras)."""
    tree = ast.parse((SRC.parent / "setup.py").read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.keyword) and node.arg == "extras_require":
            extras = ast.literal_eval(node.value)
            return [re.split(r"[<>=!~ ;\[]", s, maxsplit=1)[0] for name, reqs in extras.items()
                    if name not in TOOL_EXTRAS for s in reqs]
    return []


def _module_level_imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    out = set()
    for node in tree.body:
        if isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
            out.add(node.module.split(".")[0])
    return out


def test_every_import_is_a_declared_dependency():
    """What src/ imports from outside the standard library is in setup.py or package.xml, and setup.py
    declares nothing src/ does not import."""
    import xml.etree.ElementTree as ET

    pkg = ET.parse(SRC.parent / "package.xml").getroot()
    exec_depends = {e.text for e in pkg.iter("exec_depend")}
    requires = _install_requires()
    optional = {IMPORT_NAMES.get(d, d) for d in _optional_requires()}
    imported: set[str] = set()
    for path in SRC.rglob("*.py"):
        imported |= {r for t, _ in imports_of(path, SRC) if (r := _third_party(t))}
        # an optional extra is imported where it is used, never at module level (the tool runs without it)
        assert not (_module_level_imports(path) & optional), f"{path}: an optional extra at module level"
    python = {IMPORT_NAMES.get(d, d) for d in requires}
    assert imported - python - optional - ROS == set(), "imported but not declared"
    assert (python | optional) - imported == set(), "declared in setup.py but imported nowhere under src/"
    for dist in _optional_requires():  # optional: no exec_depend, but package.xml says how to get it
        assert dist in (SRC.parent / "package.xml").read_text(), f"package.xml says nothing of {dist}"
    assert {r for r in imported & ROS if r not in exec_depends} == set(), "ROS package without exec_depend"
    for dist in requires:
        key = ROSDEP_KEYS[dist]
        if key is None:
            assert dist in (SRC.parent / "package.xml").read_text(), f"package.xml says nothing of {dist}"
        else:
            assert key in exec_depends, f"package.xml lacks <exec_depend>{key}</exec_depend>"
    assert "python3-pytest" in {e.text for e in pkg.iter("test_depend")}
