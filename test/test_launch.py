"""launch/pam_control.launch.py, checked without launch/launch_ros (not installed here).

The file is parsed (``ast``), never imported: every ``Node(...)`` must name this package, an
executable of setup.py's console scripts, parameter files that exist in ``config/``, parameter
names the node declares, and remappings from names the node actually uses; every
``LaunchConfiguration`` must be declared; setup.py must install the file.
"""

from __future__ import annotations

import ast
import importlib
import re

import pytest
from pam_test_utils import REPO

LAUNCH = REPO / "launch" / "pam_control.launch.py"


def _setup_executables() -> dict[str, str]:
    tree = ast.parse((REPO / "setup.py").read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", "") == "EXECUTABLES":
            return ast.literal_eval(node.value)
    raise AssertionError("setup.py has no EXECUTABLES table")


def _calls(tree: ast.AST, name: str) -> list[ast.Call]:
    return [n for n in ast.walk(tree) if isinstance(n, ast.Call)
            and getattr(n.func, "id", getattr(n.func, "attr", None)) == name]


def _kw(call: ast.Call, name: str) -> ast.expr | None:
    return next((k.value for k in call.keywords if k.arg == name), None)


def _nodes() -> list[ast.Call]:
    return _calls(ast.parse(LAUNCH.read_text()), "Node")


def _node_id(call: ast.Call) -> str:
    return ast.literal_eval(_kw(call, "executable"))


def test_the_launch_file_is_installed_and_names_the_whole_graph() -> None:
    assert 'glob("launch/*.launch.py")' in (REPO / "setup.py").read_text()
    names = sorted(_node_id(c) for c in _nodes())
    assert names == sorted(["fake_hardware", "angle_sensor", "valve_driver",
                            "afsmc_controller", "reference_generator"])
    tree = ast.parse(LAUNCH.read_text())
    # the drivers: after the fake rig (TimerAction) or at once (a real rig), never both
    for action in ("TimerAction", "GroupAction"):
        (call,) = _calls(tree, action)
        assert _calls(call, "drivers"), f"{action} does not start the drivers"
        assert _kw(call, "condition") is not None
    assert any(isinstance(n, ast.FunctionDef) and n.name == "generate_launch_description"
               for n in tree.body)


@pytest.mark.parametrize("call", _nodes(), ids=_node_id)
def test_every_node_names_what_exists(call: ast.Call) -> None:
    executables = _setup_executables()
    package = _kw(call, "package")
    assert getattr(package, "id", "") == "PACKAGE" or ast.literal_eval(package) == "pam_control"
    assert 'PACKAGE = "pam_control"' in LAUNCH.read_text()
    exe = _node_id(call)
    assert exe in executables, f"{exe} is not a console script of setup.py"
    module = importlib.import_module(executables[exe].split(":")[0])
    declared = {spec.name for spec in module.PARAMS}
    params = _kw(call, "parameters")
    assert isinstance(params, ast.List) and params.elts
    tree = ast.parse(LAUNCH.read_text())
    files = [c for c in ast.walk(params) if isinstance(c, ast.Constant)
             and isinstance(c.value, str) and c.value.endswith(".yaml")]
    assert [f.value for f in files] == [f"{exe}.yaml"]
    # then the joint description (a name bound to config/joint.yaml), before any override
    names = [e.id for e in params.elts if isinstance(e, ast.Name)]
    assert names[:1] == ["joint"] and params.elts[1].id == "joint"
    (bound,) = [n for n in ast.walk(tree) if isinstance(n, ast.Assign)
                and getattr(n.targets[0], "id", "") == "joint"]
    files += [c for c in ast.walk(bound) if isinstance(c, ast.Constant)
              and str(c.value).endswith(".yaml")]
    assert files[-1].value == "joint.yaml"
    for f in files:
        assert (REPO / "config" / f.value).is_file(), f"config/{f.value} missing"
    launch_text = LAUNCH.read_text()
    for elt in params.elts:
        if isinstance(elt, ast.Dict):
            for key in elt.keys:
                assert ast.literal_eval(key) in declared, f"{exe} declares no {key.value}"
        elif isinstance(elt, ast.Name) and elt.id != "joint":  # a shared dict (can_params)
            assign = next(n for n in ast.walk(ast.parse(launch_text))
                          if isinstance(n, ast.Assign) and getattr(n.targets[0], "id", "")
                          == elt.id)
            for key in assign.value.keys:
                assert ast.literal_eval(key) in declared, f"{exe} declares no {key.value}"
    source = (REPO / (module.__name__.replace(".", "/") + ".py")).read_text()
    remaps = _kw(call, "remappings")
    for pair in (remaps.elts if remaps is not None else []):
        old = ast.literal_eval(pair.elts[0])
        assert re.search(rf'["\']{re.escape(old)}["\']', source), \
            f"{exe} has no topic/service {old!r} to remap"


def test_every_launch_configuration_is_declared() -> None:
    tree = ast.parse(LAUNCH.read_text())
    declared = {ast.literal_eval(c.args[0]) for c in _calls(tree, "DeclareLaunchArgument")}
    used = {ast.literal_eval(c.args[0]) for c in _calls(tree, "LaunchConfiguration")}
    assert used <= declared, f"undeclared launch arguments: {used - declared}"
    assert declared <= used, f"declared but unused: {declared - used}"
