"""The package's layers (docs/design.md, "Layers"): every import of a granular module, at the top
of a file or inside a function, goes to the same layer or one above it, and no two modules import
each other, directly or round a longer cycle (``typing.TYPE_CHECKING`` imports included). The
table in the docs is the one the test reads, so the map and the code cannot part."""

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "granular"


def layer_table() -> dict[str, tuple[int, str]]:
    """Module (or ``package.module``) -> (layer index, layer name), from docs/design.md."""
    text = (ROOT / "docs" / "design.md").read_text()
    section = text.split("## Layers", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in section.splitlines() if line.startswith("| ") and "`" in line]
    table = {}
    for index, row in enumerate(rows):
        name, modules = [cell.strip() for cell in row.strip("|").split("|")][:2]
        for module in re.findall(r"`([\w.]+)`", modules):
            table[module] = (index, name)
    return table


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE).with_suffix("").parts)
    if parts[-1] == "__init__" and len(parts) > 1:
        parts = parts[:-1]
    return ".".join(parts)


def imports_of(path: Path) -> list[tuple[str, int, bool]]:
    """(imported granular module relative to the package, line, at the top level) for one file."""
    package = list(path.relative_to(PACKAGE).parts[:-1])
    tree = ast.parse(path.read_text())
    top_level = {id(node) for node in tree.body}
    for node in tree.body:  # `if TYPE_CHECKING:` blocks count as top level
        if isinstance(node, ast.If):
            top_level.update(id(n) for n in ast.walk(node))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[:len(package) - node.level + 1]
                target = base + (node.module.split(".") if node.module else [])
            elif (node.module or "").startswith("granular"):
                target = node.module.split(".")[1:]
            else:
                continue
            def submodule(name: str) -> bool:
                return PACKAGE.joinpath(*target, name + ".py").exists() or PACKAGE.joinpath(*target, name).is_dir()

            names = [target + [a.name] for a in node.names if submodule(a.name)]
            if len(names) < len(node.names) and target:  # names defined in the module itself
                names.append(target)
            for t in names:
                found.append((".".join(t), node.lineno, id(node) in top_level))
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("granular."):
                    found.append((a.name.split(".", 1)[1], node.lineno, id(node) in top_level))
    return found


def placed(module: str, table: dict) -> tuple[int, str] | None:
    """The layer of a module: its own row, else its package's (``render.settings`` before ``render``)."""
    parts = module.split(".")
    for k in range(len(parts), 0, -1):
        if ".".join(parts[:k]) in table:
            return table[".".join(parts[:k])]
    return None


def files():
    return sorted(p for p in PACKAGE.rglob("*.py") if "scenes" not in p.parts)


def test_every_module_is_placed_in_a_layer():
    table = layer_table()
    assert len(table) > 20
    unplaced = [module_name(p) for p in files() if placed(module_name(p), table) is None]
    assert not unplaced, f"add these to docs/design.md's Layers table: {unplaced}"


def test_imports_go_down_the_layers():
    table = layer_table()
    upward = []
    for path in files():
        me = module_name(path)
        mine = placed(me, table)
        for target, line, _ in imports_of(path):
            theirs = placed(target, table)
            if theirs is not None and mine is not None and theirs[0] > mine[0]:
                upward.append(f"{path.relative_to(ROOT)}:{line} ({mine[1]}) imports {target} ({theirs[1]})")
    assert not upward, "\n".join(upward)


def test_no_import_cycles():
    """Between modules, at their top level (a function's own import runs after both are loaded)."""
    names = {module_name(p): p for p in files()}
    graph = {}
    for name, path in names.items():
        deps = set()
        for target, _, top in imports_of(path):
            if not top:
                continue
            while target and target not in names:
                target = target.rpartition(".")[0]
            if target and target != name and not name.startswith(target + ".") and target != "__init__":
                deps.add(target)
        graph[name] = deps
    cycles, seen = [], set()

    def walk(node, trail):
        if node in trail:
            cycles.append(trail[trail.index(node):] + [node])
            return
        if node in seen:
            return
        for dep in graph.get(node, ()):
            walk(dep, trail + [node])
        seen.add(node)

    for name in graph:
        walk(name, [])
    assert not cycles, " ; ".join(" -> ".join(c) for c in cycles)
