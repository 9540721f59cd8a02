"""The package's import graph runs downwards only (docs/design.md, "Layers").

Every module belongs to a layer: core and lib at the bottom (the ROS-free math and
helpers), vision above them, then the nodes and the command-line tools, then sim_bridge,
then the benchmarks. A module may import from its own group or from a lower layer, never
from a higher one or from another group of its own layer. The graph is read from the
source with ast (module-level and function-level imports alike).
"""

import ast
import collections
import pathlib

ROOT = pathlib.Path(__file__).resolve().parents[1]

#: group -> layer (0 is the bottom)
LAYERS = {"clhbvs_ros.core": 0, "clhbvs_ros.lib": 0, "clhbvs_ros.vision": 1,
          "clhbvs_ros.nodes": 2, "clhbvs_ros (tools)": 2, "sim_bridge": 3,
          "clhbvs_ros.bench": 4}


def group(module):
    """The layer group of a dotted module name."""
    parts = module.split(".")
    if parts[0] == "sim_bridge":
        return "sim_bridge"
    if len(parts) > 1 and f"clhbvs_ros.{parts[1]}" in LAYERS:
        return f"clhbvs_ros.{parts[1]}"
    return "clhbvs_ros (tools)"


def import_graph(root=ROOT):
    """{module: {imported package modules}} of clhbvs_ros/ and sim_bridge/."""
    graph = collections.defaultdict(set)
    paths = list(root.glob("clhbvs_ros/**/*.py")) + list(root.glob("sim_bridge/**/*.py"))
    for path in sorted(paths):
        rel = path.relative_to(root).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        module = ".".join(parts)
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:                 # relative: from the module's package
                    package = parts[:-node.level] if rel.name != "__init__" else \
                        parts[:len(parts) + 1 - node.level]
                    base = ".".join(package + ([base] if base else []))
                names = [base] if "." in base else [f"{base}.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            else:
                continue
            for name in names:
                if name.split(".")[0] in ("clhbvs_ros", "sim_bridge"):
                    graph[module].add(name)
    return graph


def upward_imports(graph):
    """["a imports b (layer i -> j)"] for every import that is not downwards."""
    bad = []
    for a, targets in sorted(graph.items()):
        for b in sorted(targets):
            ga, gb = group(a), group(b)
            if ga == gb or b in ("clhbvs_ros", "sim_bridge"):
                continue
            if LAYERS[gb] >= LAYERS[ga]:
                bad.append(f"{a} ({ga}, layer {LAYERS[ga]}) imports {b} ({gb}, layer "
                           f"{LAYERS[gb]})")
    return bad


def test_no_import_runs_up_the_layers():
    graph = import_graph()
    assert len(graph) > 35                 # the package was found and read
    assert upward_imports(graph) == []


def test_the_check_sees_an_upward_import():
    graph = {"clhbvs_ros.vision.x": {"clhbvs_ros.nodes.cdr"},
             "clhbvs_ros.core.y": {"clhbvs_ros.lib.paths"},
             "clhbvs_ros.nodes.z": {"clhbvs_ros.core.geometry"}}
    assert upward_imports(graph) == [
        "clhbvs_ros.core.y (clhbvs_ros.core, layer 0) imports clhbvs_ros.lib.paths "
        "(clhbvs_ros.lib, layer 0)",
        "clhbvs_ros.vision.x (clhbvs_ros.vision, layer 1) imports clhbvs_ros.nodes.cdr "
        "(clhbvs_ros.nodes, layer 2)"]


#: the ids of docs/design.md's layer picture
_PICTURE_IDS = {"bench": "clhbvs_ros.bench", "sim_bridge": "sim_bridge",
                "nodes": "clhbvs_ros.nodes", "tools": "clhbvs_ros (tools)",
                "vision": "clhbvs_ros.vision", "core": "clhbvs_ros.core",
                "lib": "clhbvs_ros.lib"}


def group_arrows(graph):
    """{(group a, group b)}: a module of a imports one of b (a != b)."""
    return {(group(a), group(b)) for a, targets in graph.items() for b in targets
            if b not in ("clhbvs_ros", "sim_bridge") and group(a) != group(b)}


def picture_arrows(text):
    """{(group a, group b)} of the ``a --> b`` lines of design.md's mermaid picture."""
    block = text.split("```mermaid", 1)[1].split("```", 1)[0]
    arrows = set()
    for line in block.splitlines():
        if "-->" in line:
            a, b = (x.strip() for x in line.split("-->"))
            arrows.add((_PICTURE_IDS[a], _PICTURE_IDS[b]))
    return arrows


def test_the_design_picture_draws_the_code_s_arrows():
    """docs/design.md's layer picture has exactly the group-to-group imports of the code."""
    drawn = picture_arrows((ROOT / "docs" / "design.md").read_text(encoding="utf-8"))
    code = group_arrows(import_graph())
    assert drawn - code == set(), f"drawn, not in the code: {sorted(drawn - code)}"
    assert code - drawn == set(), f"in the code, not drawn: {sorted(code - drawn)}"
    assert all(LAYERS[a] > LAYERS[b] for a, b in drawn)
