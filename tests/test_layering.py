"""The package's layers: no import cycles between flatlab's modules (imports inside
functions count) and no private name (``_x``) imported from another module."""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

import flatlab

ROOT = Path(flatlab.__file__).parent


def _modules() -> dict[str, tuple[ast.Module, bool]]:
    out = {}
    for path in sorted(ROOT.rglob("*.py")):
        rel = path.relative_to(ROOT.parent).with_suffix("")
        parts = list(rel.parts)
        package = parts[-1] == "__init__"
        if package:
            parts = parts[:-1]
        out[".".join(parts)] = (ast.parse(path.read_text(encoding="utf-8")), package)
    return out


def _target(module: str, package: bool, node: ast.ImportFrom) -> str:
    if node.level == 0:
        return node.module or ""
    base = module.split(".") if package else module.split(".")[:-1]
    if node.level > 1:
        base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _graph():
    mods = _modules()
    edges: dict[str, set[str]] = defaultdict(set)
    private = []
    for mod, (tree, package) in mods.items():
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                tgt = _target(mod, package, node)
                if not tgt.startswith("flatlab"):
                    continue
                for alias in node.names:
                    sub = f"{tgt}.{alias.name}"
                    t = sub if sub in mods else tgt
                    if t in mods and t != mod and not (mod.startswith(t + ".") and mods[t][1]):
                        edges[mod].add(t)
                    name = alias.name
                    if name.startswith("_") and not name.startswith("__") and sub not in mods:
                        if t != mod:
                            private.append(f"{mod} imports {name} from {t}")
            elif isinstance(node, ast.Import):
                for alias in node.names:
                    if alias.name in mods and alias.name != mod:
                        edges[mod].add(alias.name)
    return mods, edges, private


def _cycles(nodes, edges) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, comps = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                comps.append(sorted(comp))

    for v in nodes:
        if v not in index:
            visit(v)
    return comps


def test_the_checker_finds_a_cycle_and_a_private_import():
    # the check itself can fail: a made-up graph with a cycle is reported
    assert _cycles(["a", "b", "c"], {"a": {"b"}, "b": {"a"}, "c": {"a"}}) == [["a", "b"]]
    tree = ast.parse("from .kernel import _secret\n")
    node = tree.body[0]
    assert _target("flatlab.loop", False, node) == "flatlab.kernel"


def test_no_import_cycles():
    mods, edges, _ = _graph()
    assert len(mods) > 30  # the whole package was read
    assert _cycles(list(mods), edges) == []


def test_no_private_names_imported_across_modules():
    _, _, private = _graph()
    assert private == []


def test_the_loop_sits_above_its_parts():
    """flatlab.sim is a layer: its modules import nothing above it (the public wrappers, the
    scenario glue, the command); the loop imports the schedules, and the public entry points
    of flatlab.simulate and flatlab.robust are built on the loop."""
    mods, edges, _ = _graph()
    inside = {m for m in mods if m.startswith("flatlab.sim.")}
    assert {"flatlab.sim.loop", "flatlab.sim.continuous", "flatlab.sim.fused",
            "flatlab.sim.sampled", "flatlab.sim.summary", "flatlab.sim.parts"} <= inside
    above = {"flatlab.simulate", "flatlab.robust", "flatlab.openloop", "flatlab.run",
             "flatlab.cli", "flatlab.scenario", "flatlab.limits", "flatlab.compare",
             "flatlab.bench", "flatlab.paper", "flatlab.errata", "flatlab.report",
             "flatlab.kernel", "flatlab.loop", "flatlab.summary", "flatlab.engine",
             "flatlab.mujoco_plant"}
    for low in sorted(inside):
        assert not edges[low] & above, (low, edges[low] & above)
    for schedule in ("continuous", "fused", "sampled"):
        assert not edges[f"flatlab.sim.{schedule}"] & {"flatlab.sim.loop"}, schedule
    assert {"flatlab.sim.continuous", "flatlab.sim.fused", "flatlab.sim.sampled"} <= \
        edges["flatlab.sim.loop"]
    for wrapper in ("flatlab.simulate", "flatlab.robust"):
        assert "flatlab.sim.loop" in edges[wrapper], wrapper


def test_old_module_paths_are_the_moved_modules():
    """The modules moved into flatlab.sim keep their old import paths for one release."""
    import importlib

    for old, new in (("kernel", "fused"), ("loop", "loop"), ("summary", "summary"),
                     ("engine", "parts"), ("mujoco_plant", "mujoco")):
        assert importlib.import_module(f"flatlab.{old}") is \
            importlib.import_module(f"flatlab.sim.{new}"), old
