"""The house's import arrows, checked from the source (DESIGN.md "The house", issue 24).

`sim/` is in rooms by stage. A module may import from its own room and from
rooms of earlier stages only; rooms of one stage never import each other; no
import circle anywhere under sim/. Module-level and function-level imports
count alike (a local import hides nothing). `planner/`, `controller/` and
`perception/` never import `sim` or each other; only `perception` imports
MuJoCo (ray casting).
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]
# Earliest stage first: each stage may import the stages before it, never one after.
STAGES = (
    ("physics",),           # the vehicles in MuJoCo and the compiled closed loop
    ("faults",),            # injected faults: their kinds, their injection, the monitors that notice them
    ("world",),             # scenario -> exact world geometry, site contents -> MjModel
    ("record", "sites", "inflight"),  # run folders and their readers; site proposal; the in-flight map
    ("mission",),           # routes on the prior map, the executive, the rover's drives
    ("campaign",),          # campaigns' executors and the per-instance reuse in their workers
    ("experiments",),       # many missions and closed-loop experiments
    ("cli",),               # `landsite`: argument parsing and printing
)
STAGE_OF = {room: i for i, rooms in enumerate(STAGES) for room in rooms}
LIBRARIES = ("planner", "controller", "perception")
MAX_ROOM_LINES = 3000


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports_of(path: Path, package: str | None = None) -> list[tuple[str, int]]:
    """Every module `path` imports (absolute names, `from a import b` as a.b too), with its line;
    relative imports resolve against `package` (default: the package `path` is in)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    if package is None:
        package = module_name(path) if path.name == "__init__.py" else module_name(path).rpartition(".")[0]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")
                anchor = anchor[:len(anchor) - (node.level - 1)]
                base = ".".join(anchor + ([base] if base else []))
            found.append((base, node.lineno))
            found += [(f"{base}.{a.name}", node.lineno) for a in node.names if a.name != "*"]
        elif (isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", None))
              == "import_module" and node.args):
            arg = node.args[0]
            text = arg.value if isinstance(arg, ast.Constant) else (
                arg.values[0].value if isinstance(arg, ast.JoinedStr) and arg.values
                and isinstance(arg.values[0], ast.Constant) else None)
            if isinstance(text, str):
                found.append((text.rstrip("."), node.lineno))
    return found


def sim_modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted((ROOT / "sim").rglob("*.py"))}


def room_of(module: str) -> str | None:
    """`sim.world.build` -> "world"; `sim` itself -> None."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[0] == "sim" else None


def sim_edges(modules: dict[str, Path]) -> list[tuple[str, str, int]]:
    """(importer, imported sim module, line): `from sim.world import build` resolves to sim.world.build."""
    edges = []
    for name, path in modules.items():
        for target, line in imports_of(path):
            if target != "sim" and not target.startswith("sim."):
                continue
            while target not in modules and "." in target:
                target = target.rpartition(".")[0]  # a name imported from a module
            if target != name:
                edges.append((name, target, line))
    return edges


def test_every_room_has_a_stage():
    rooms = {p.name for p in (ROOT / "sim").iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    assert rooms == set(STAGE_OF), "a room of sim/ without a stage (or a stage without its room)"
    loose = [p.name for p in (ROOT / "sim").glob("*.py") if p.name != "__init__.py"]
    assert not loose, f"modules outside the rooms: {loose}"


def test_imports_point_down_the_stages():
    wrong = []
    for source, target, line in sim_edges(sim_modules()):
        a, b = room_of(source), room_of(target)
        if a == b:
            continue
        if a is None or b is None:
            wrong.append(f"{source}:{line} imports {target} (sim/__init__.py holds and imports nothing)")
        elif STAGE_OF[b] > STAGE_OF[a]:
            wrong.append(f"{source}:{line} imports {target}: {a} (stage {STAGE_OF[a]}) may not import the later "
                         f"{b} (stage {STAGE_OF[b]})")
        elif STAGE_OF[b] == STAGE_OF[a]:
            wrong.append(f"{source}:{line} imports {target}: {a} and {b} are one stage and never import each other")
    assert not wrong, "imports against the stage order:\n" + "\n".join(dict.fromkeys(wrong))


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One cycle per strongly connected component of more than one node (Tarjan)."""
    index, low, stack, on_stack, out = {}, {}, [], set(), []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_circles():
    edges = sim_edges(sim_modules())
    modules: dict[str, set[str]] = {}
    rooms: dict[str, set[str]] = {}
    for source, target, _ in edges:
        modules.setdefault(source, set()).add(target)
        if room_of(source) != room_of(target):
            rooms.setdefault(str(room_of(source)), set()).add(str(room_of(target)))
    assert not _cycles(rooms), f"rooms importing each other in a circle: {_cycles(rooms)}"
    assert not _cycles(modules), f"modules importing each other in a circle: {_cycles(modules)}"


@pytest.mark.parametrize("library", LIBRARIES)
def test_libraries_stand_alone(library):
    """planner, controller and perception import neither sim nor each other; only perception imports mujoco."""
    forbidden = {"sim", *LIBRARIES} - {library}
    if library != "perception":
        forbidden.add("mujoco")
    wrong = [f"{p.relative_to(ROOT)}:{line} imports {target}"
             for p in sorted((ROOT / library).rglob("*.py")) for target, line in imports_of(p)
             if target.split(".")[0] in forbidden]
    assert not wrong, "\n".join(wrong)


def test_each_room_says_what_it_holds_and_may_import():
    for room in STAGE_OF:
        doc = ast.get_docstring(ast.parse((ROOT / "sim" / room / "__init__.py").read_text(encoding="utf-8")))
        assert doc and len(doc.strip().splitlines()) == 3, f"sim/{room}/__init__.py: a three-line docstring"
        assert "import" in doc, f"sim/{room}/__init__.py: its docstring says what the room may import"


def test_rooms_stay_small():
    for room in STAGE_OF:
        lines = sum(len(p.read_text(encoding="utf-8").splitlines()) for p in (ROOT / "sim" / room).rglob("*.py"))
        assert lines < MAX_ROOM_LINES, f"sim/{room}/ holds {lines} lines: split it before it grows further"


def test_the_checker_sees_every_kind_of_import(tmp_path):
    """A local import, a relative import and importlib count as much as a top-level import."""
    source = tmp_path / "x.py"
    source.write_text("import sim.world.build\n"
                      "def f():\n"
                      "    from sim.mission import executive\n"
                      "    from ..record import video\n"
                      "    import importlib\n"
                      "    importlib.import_module(f'sim.cli.{f}')\n")
    names = {name for name, _ in imports_of(source, package="sim.physics")}
    assert {"sim.world.build", "sim.mission.executive", "sim.record.video", "sim.cli"} <= names
