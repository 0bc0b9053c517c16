"""The architecture as a test: layers import in one direction, and no module imports in a circle.

```
hil.cli            the commands                       (may import everything below)
hil.live           telemetry, control channel, live session, hil monitor's UI
hil.report hil.bench hil.campaign   the report | bench tests (hil.Bench, plugin) | campaigns
hil.run            clocks, closed loop, node processes, summaries
hil.faults         fault specs and the bus-level injector
hil.restbus        the plant node and the ECUs it emulates
hil.env hil.bus hil.io    driving environment (pure) | bus plumbing | traces and logs
hil.errors         the exception tree
ecu_sim  (node.py may use dbc, services.py dbc and isotp (frames from dbc.services); the core and the protocol
          logic of XCP, UDS and the fault memory are pure)
dbc      the CAN contract (dbc.mapped: bring-your-own DBC, above the contract core)
plant    pure physics
```
Every import counts, at module level or inside a function; the layer rules leave out those
under ``if TYPE_CHECKING:``, the circle test is run both without and with them.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("plant", "dbc", "ecu_sim", "hil")
FORBIDDEN_PURE = {"can", "cantools", "time", "threading", "hil", "dbc", "ecu_sim", "asyncio"}

#: hil's rooms, lowest first: a room may import its own modules and lower rooms only.
HIL_RANK = {
    "hil.errors": 0,
    "hil.env": 1,
    "hil.bus": 1,
    "hil.io": 1,
    "hil.restbus": 2,
    "hil.faults": 3,
    "hil.run": 4,
    "hil.report": 5,
    "hil.bench": 5,
    "hil.campaign": 5,
    "hil.live": 6,
    "hil.cli": 7,
}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _all_modules() -> dict[str, Path]:
    return {_module_name(p): p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))}


MODULES = _all_modules()


class _Imports(ast.NodeVisitor):
    """Absolute names imported by one module (relative imports resolved)."""

    def __init__(self, module: str, is_pkg: bool, *, types: bool = False) -> None:
        self.module, self.is_pkg, self.names = module, is_pkg, set()
        self.types = types  # count the imports under ``if TYPE_CHECKING:`` too

    def visit_If(self, node: ast.If) -> None:
        t = node.test
        if self.types:
            self.generic_visit(node)
            return
        if (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or (
            isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING"
        ):
            for n in node.orelse:
                self.visit(n)
            return
        self.generic_visit(node)

    def visit_Import(self, node: ast.Import) -> None:
        self.names.update(a.name for a in node.names)

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        if node.level:
            base = self.module.split(".")
            if not self.is_pkg:
                base = base[:-1]
            base = base[: len(base) - (node.level - 1)]
            mod = ".".join(base + ([node.module] if node.module else []))
        else:
            mod = node.module or ""
        self.names.add(mod)
        # `from pkg import submodule` imports the submodule
        self.names.update(f"{mod}.{a.name}" for a in node.names if f"{mod}.{a.name}" in MODULES)


def imports_of(module: str, *, types: bool = False) -> set[str]:
    path = MODULES[module]
    v = _Imports(module, path.name == "__init__.py", types=types)
    v.visit(ast.parse(path.read_text(encoding="utf-8")))
    return v.names


def _own(name: str) -> str | None:
    """The project module a dotted import name lands in (itself or its longest known prefix)."""
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def _top(names: set[str]) -> set[str]:
    return {n.split(".")[0] for n in names}


def _of(pkg: str) -> list[str]:
    return sorted(m for m in MODULES if m == pkg or m.startswith(pkg + "."))


@pytest.mark.parametrize("module", _of("plant"))
def test_plant_is_pure(module):
    bad = _top(imports_of(module)) & FORBIDDEN_PURE
    assert not bad, f"{module} imports {bad}"


#: What plant may import beyond the standard library: numerics and the TOML schema library.
PLANT_THIRD_PARTY = {"numpy", "scipy", "msgspec", "numba"}  # numba: the optional compiled kernel


@pytest.mark.parametrize("module", _of("plant"))
def test_plant_uses_only_numerics_and_the_schema_library(module):
    outside = _top(imports_of(module)) - set(sys.stdlib_module_names) - {"plant", "__future__"}
    assert outside <= PLANT_THIRD_PARTY, f"{module} imports {outside - PLANT_THIRD_PARTY}"


#: the ECU's glue to the bus: the node (contract) and its services (XCP/UDS frames, ISO-TP)
_ECU_GLUE = ("ecu_sim.node", "ecu_sim.services")


@pytest.mark.parametrize("module", [m for m in _of("ecu_sim") if m not in _ECU_GLUE])
def test_ecu_core_is_pure(module):
    bad = _top(imports_of(module)) & ((FORBIDDEN_PURE - {"ecu_sim"}) | {"plant"})
    assert not bad, f"{module} imports {bad}"


def test_ecu_node_uses_only_the_contract():
    bad = _top(imports_of("ecu_sim.node")) & {"hil", "plant", "can", "cantools"}
    assert not bad


def test_ecu_services_glue_knows_no_bench():
    """The services glue builds frames (through dbc.services, can-isotp), nothing more."""
    bad = _top(imports_of("ecu_sim.services")) & {
        "hil",
        "plant",
        "can",
        "cantools",
        "time",
        "threading",
    }
    assert not bad


@pytest.mark.parametrize("module", _of("dbc"))
def test_dbc_knows_no_bench(module):
    assert not _top(imports_of(module)) & {"hil", "plant", "ecu_sim"}


@pytest.mark.parametrize("module", [m for m in _of("dbc") if not m.startswith("dbc.mapped")])
def test_contract_core_knows_no_mapping(module):
    """The contract core stands alone; the bring-your-own-DBC mapping sits above it."""
    assert not {n for n in imports_of(module) if n.startswith("dbc.mapped")}


@pytest.mark.parametrize("module", _of("hil.env"))
def test_driving_environment_is_pure(module):
    """Cycles, driver, shift strategy, scenarios: time arrives as data; no bus, no clock."""
    names = imports_of(module)
    bad = _top(names) & {"can", "cantools", "time", "threading", "asyncio", "dbc", "ecu_sim"}
    bad |= {
        n for n in names if n.startswith("hil.") and not n.startswith(("hil.env", "hil.errors"))
    }
    assert not bad, f"{module} imports {bad}"


def _room(module: str) -> str | None:
    for room in sorted(HIL_RANK, key=len, reverse=True):
        if module == room or module.startswith(room + "."):
            return room
    return None


@pytest.mark.parametrize("module", [m for m in _of("hil") if m not in ("hil", "hil.__main__")])
def test_hil_rooms_import_downwards(module):
    room = _room(module)
    assert room is not None, f"{module} is in no room of HIL_RANK: add its package there"
    for name in imports_of(module):
        target = _own(name)
        if target is None or not target.startswith("hil") or target in ("hil",):
            continue
        other = _room(target)
        assert other is not None, f"{module} imports {target}, which is in no room"
        assert other == room or HIL_RANK[other] < HIL_RANK[room], (
            f"{module} ({room}, rank {HIL_RANK[room]}) imports {target} "
            f"({other}, rank {HIL_RANK[other]}): imports go downwards only"
        )


def test_hil_top_level_holds_only_the_public_face():
    flat = sorted(p.name for p in (ROOT / "hil").glob("*.py"))
    assert flat == ["__init__.py", "__main__.py", "errors.py"], flat


def test_every_subpackage_says_what_lives_there():
    for init in sorted(p for pkg in PACKAGES for p in (ROOT / pkg).rglob("__init__.py")):
        doc = ast.get_docstring(ast.parse(init.read_text(encoding="utf-8")))
        assert doc, f"{init.relative_to(ROOT)} has no docstring"


def _graph(*, types: bool = False) -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {}
    for m in MODULES:
        deps = {t for n in imports_of(m, types=types) if (t := _own(n)) and t != m}
        # importing a.b.c runs a/__init__ and a/b/__init__ first
        graph[m] = deps | {
            p for d in deps for p in _parents(d) if p != m and not m.startswith(p + ".")
        }
    return graph


def _parents(module: str) -> list[str]:
    parts = module.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts)) if ".".join(parts[:i]) in MODULES]


def find_circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    circles: list[list[str]] = []

    def strong(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                strong(w)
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
                circles.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            strong(v)
    return circles


@pytest.mark.parametrize("types", [False, True], ids=["runtime", "with-type-imports"])
def test_no_import_circles(types):
    """No circle at run time, and none either when the ``TYPE_CHECKING`` imports count."""
    circles = find_circles(_graph(types=types))
    assert not circles, "import circles: " + "; ".join(" <-> ".join(c) for c in circles)


def test_the_circle_finder_can_fail():
    """A synthetic circle is found; TYPE_CHECKING imports do not count."""
    assert find_circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert find_circles({"a": {"b"}, "b": set()}) == []
    v = _Imports("plant._step", False)
    v.visit(
        ast.parse("from plant import model\nif TYPE_CHECKING:\n    from hil.run import clock\n")
    )
    assert "plant.model" in v.names and not any(n.startswith("hil") for n in v.names)


def test_rpm_conversion_is_one_number():
    """The pure ECU core repeats the plant's rpm conversion (it may not import plant)."""
    from ecu_sim.params import RPM_TO_RAD_S
    from plant.units import RAD_S_PER_RPM, RPM_PER_RAD_S

    assert RPM_TO_RAD_S == RAD_S_PER_RPM
    assert RAD_S_PER_RPM * RPM_PER_RAD_S == pytest.approx(1.0, rel=1e-15)
    own = [p for p in MODULES.values() if "math.pi / 30" in p.read_text(encoding="utf-8")]
    allowed = {
        ROOT / "plant" / "units.py",
        ROOT / "ecu_sim" / "params.py",
        ROOT / "dbc" / "mapped" / "format.py",
    }
    assert set(own) <= allowed, f"rpm conversion written again in {sorted(set(own) - allowed)}"
