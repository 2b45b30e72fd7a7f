"""The layout keeps its promises (issue 10): every module says what it is for and what it may
use, and uses nothing else; no module is over about 400 lines; fesmj's core never imports the
controllers (only the command line and the registry, fesmj.tracking, resolve names), and the
controllers use fesmj's public names only."""

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MODULES = sorted(p for d in ("fesmj", "controllers") for p in (ROOT / d).rglob("*.py")
                 if "__pycache__" not in p.parts)
#: The modules that may resolve a controller by name.
NAME_RESOLVERS = ("fesmj/cli/", "fesmj/tracking.py")
MAX_LINES = 400
#: What every module may use without saying so: the error types and the version. Modules of one
#: subpackage may use each other.
UNIVERSAL = ("fesmj.errors", "fesmj.version")


def _rel(path: Path) -> str:
  return path.relative_to(ROOT).as_posix()


def _imports(path: Path) -> set[str]:
  found = set()
  for node in ast.walk(ast.parse(path.read_text())):
    if isinstance(node, ast.Import):
      found.update(a.name for a in node.names)
    elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
      found.update(f"{node.module}.{a.name}" for a in node.names)
  return found


def _may_use(path: Path) -> str:
  doc = ast.get_docstring(ast.parse(path.read_text())) or ""
  match = re.search(r"May use:(.*)", doc, flags=re.S)
  return " ".join(match.group(1).split()) if match else ""


@pytest.mark.parametrize("path", MODULES, ids=_rel)
def test_module_says_what_it_may_use_and_uses_nothing_else(path):
  text = path.read_text()
  if not text.strip():
    pytest.skip(f"{_rel(path)} is empty")
  allowed = _may_use(path)
  assert allowed, f"{_rel(path)}: its docstring has no 'May use:' line"
  if "every module of fesmj" in allowed or "every fesmj module" in allowed:
    return
  named = re.findall(r":mod:`([\w.]+)`", allowed)
  own = _rel(path).removesuffix(".py").removesuffix("/__init__").replace("/", ".")
  package = own.rsplit(".", 1)[0]
  for module in _imports(path):
    top = module.split(".")[0]
    if top not in ("fesmj", "controllers") or module.startswith(own + ".") or module == own:
      continue
    if module == "fesmj" or module in UNIVERSAL or module.startswith(tuple(u + "." for u in UNIVERSAL)):
      continue
    ok = any(module == n or module.startswith(n + ".") for n in named)
    ok = ok or (package not in ("fesmj", "controllers") and module.startswith(package + "."))
    ok = ok or (top == "controllers" and "controllers" in allowed)
    assert ok, f"{_rel(path)} imports {module}, not in its 'May use: {allowed}'"


@pytest.mark.parametrize("path", MODULES, ids=_rel)
def test_no_module_is_over_400_lines(path):
  assert len(path.read_text().splitlines()) <= MAX_LINES, _rel(path)


def test_fesmj_core_never_imports_the_controllers():
  offenders = [_rel(p) for p in MODULES if _rel(p).startswith("fesmj/")
               and not _rel(p).startswith(NAME_RESOLVERS)
               and any(m.split(".")[0] == "controllers" for m in _imports(p))]
  assert offenders == []


def test_controllers_use_only_public_names_of_fesmj():
  private = [(_rel(p), m) for p in MODULES if _rel(p).startswith("controllers/")
             for m in _imports(p) if m.startswith("fesmj")
             and any(part.startswith("_") for part in m.split("."))]
  assert private == []


def test_no_module_imports_another_modules_private_names():
  found = []
  for path in MODULES:
    for node in ast.walk(ast.parse(path.read_text())):
      if isinstance(node, ast.ImportFrom) and node.module and node.level == 0 \
          and node.module.split(".")[0] in ("fesmj", "controllers"):
        found += [(_rel(path), f"{node.module}.{a.name}") for a in node.names
                  if a.name.startswith("_") and a.name != "__version__"]
  assert found == []


# --- layers and circles (issue 23): the import graph, every import counted, those inside
# functions too ------------------------------------------------------------------------------

#: From the bottom: (layer, its modules by prefix, what it is). A module imports only from its
#: own layer or those below. docs/architecture.md lists the same (checked below).
LAYERS = (
    ("foundations", ("fesmj.errors", "fesmj.version", "fesmj.records", "fesmj.state",
                     "fesmj.layouts", "fesmj.exact", "fesmj.jit", "fesmj.gl", "fesmj.presets",
                     "fesmj.profiles", "fesmj.timing", "fesmj.user_code"),
     "errors, the version, parameter records, the state's declaration, array layouts, "
     "arithmetic without BLAS, compilation, GL, presets, profiles, timing, a user's code by "
     "name"),
    ("parts", ("fesmj.plant", "fesmj.stimulator", "fesmj.sensors", "fesmj.scenarios"),
     "the knee and its muscles, the stimulator, the sensors, what a run is asked to do"),
    ("twin", ("fesmj.twin",), "the analytic twin's kernel"),
    ("loop", ("fesmj.loop",), "the simulation loop on either backend"),
    ("run records", ("fesmj.metrics", "fesmj.outputs", "fesmj.config"),
     "metrics, files and folders, the typed run configuration"),
    ("optimal control", ("fesmj.optimal",), "the solver library of fesmj optimal and nmpc"),
    ("controllers", ("controllers",), "the control laws"),
    ("runs", ("fesmj.tracking", "fesmj.compare", "fesmj.physical_limit", "fesmj.validation",
              "fesmj.render", "fesmj.reach"),
     "closed-loop runs by name, comparisons, the physical limit, validation, video, the "
     "knee's rest and reach"),
    ("studies", ("fesmj.identify", "fesmj.sweep"), "identification, sweeps"),
    ("environments", ("fesmj.envs",), "the Gymnasium environment"),
    ("bench", ("fesmj.bench",), "fesmj bench"),
    ("interfaces", ("fesmj.cli", "fesmj.__main__", "fesmj"), "the command line, the public API"),
)


def _module_name(path: Path) -> str:
  return _rel(path).removesuffix(".py").removesuffix("/__init__").replace("/", ".")


NAMES = {_module_name(p): p for p in MODULES}


def _target(name: str) -> str | None:
  """The module of fesmj or controllers an imported name lives in (its longest module prefix)."""
  parts = name.split(".")
  for k in range(len(parts), 0, -1):
    if ".".join(parts[:k]) in NAMES:
      return ".".join(parts[:k])
  return None


def _import_edges() -> dict[str, set[str]]:
  """module -> the modules of fesmj and controllers it imports, wherever the import stands.
  ``from P import M`` of a submodule M is an import of P.M; a package's own ``__init__`` run
  by Python on the way to a submodule is not counted (the package root is the API's facade)."""
  edges = {}
  for name, path in NAMES.items():
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
      if isinstance(node, ast.Import):
        found.update(_target(a.name) for a in node.names)
      elif isinstance(node, ast.ImportFrom):
        module = node.module or ""
        if node.level:
          base = name.split(".")[: len(name.split(".")) - node.level + (path.name == "__init__.py")]
          module = ".".join(base + ([module] if module else []))
        for a in node.names:
          full = f"{module}.{a.name}"
          found.add(_target(full) if full in NAMES else _target(module))
    edges[name] = {t for t in found if t is not None and t != name}
  return edges


def _layer(name: str) -> int:
  best, depth = None, -1
  for index, (_, prefixes, _) in enumerate(LAYERS):
    for prefix in prefixes:
      if (name == prefix or name.startswith(prefix + ".")) and len(prefix) > depth:
        best, depth = index, len(prefix)
  assert best is not None, f"{name} is in no layer of LAYERS"
  return best


def test_every_module_is_in_a_layer():
  for name in NAMES:
    _layer(name)


def test_no_import_goes_up_a_layer():
  upward = [f"{a} ({LAYERS[_layer(a)][0]}) imports {b} ({LAYERS[_layer(b)][0]})"
            for a, targets in _import_edges().items() for b in sorted(targets)
            if _layer(b) > _layer(a)]
  assert upward == []


def _cycles(edges: dict[str, set[str]]) -> list[list[str]]:
  """The strongly connected components of more than one module (Tarjan's algorithm)."""
  index: dict[str, int] = {}
  low: dict[str, int] = {}
  stack: list[str] = []
  on_stack: set[str] = set()
  found: list[list[str]] = []

  def visit(v: str) -> None:
    index[v] = low[v] = len(index)
    stack.append(v)
    on_stack.add(v)
    for w in edges.get(v, ()):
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
        found.append(sorted(component))

  for v in sorted(edges):
    if v not in index:
      visit(v)
  return found


def test_the_cycle_finder_finds_a_circle_through_three_modules():
  assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
  assert _cycles({"a": {"b"}, "b": {"c"}, "c": set()}) == []


def test_no_import_circle():
  assert _cycles(_import_edges()) == []


def test_the_architecture_page_lists_the_layers():
  text = (ROOT / "docs" / "architecture.md").read_text()
  block = text[text.index("<!-- layers: tests/test_architecture.py -->"):
               text.index("<!-- end layers -->")]
  listed = re.findall(r"^- \*\*(.+?)\*\*: (.+?)\. Modules: (.+)$", block, flags=re.M)
  assert listed == [(name, what, ", ".join(f"`{p}`" for p in prefixes))
                    for name, prefixes, what in LAYERS]


#: The most arguments a compiled function takes (issue 23: arrays cross compiled calls packed).
MAX_COMPILED_ARGUMENTS = 12
#: The names fesmj compiles a function through (fesmj.jit.compile_function and its aliases).
COMPILERS = {"compile_function", "_compiled", "_inline", "compiled", "C"}


def _compiled_functions() -> list[tuple[str, str, int]]:
  """(module, function, its argument count) of every function of fesmj and controllers that
  is compiled: passed to a compiler by name or as ``module.function`` (then every function of
  that name counts), or decorated by one."""
  trees = {path: ast.parse(path.read_text()) for path in MODULES}
  defs = [(path, n) for path, tree in trees.items() for n in ast.walk(tree)
          if isinstance(n, ast.FunctionDef)]
  local, anywhere = set(), set()
  for path, tree in trees.items():
    for node in ast.walk(tree):
      if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
          and node.func.id in COMPILERS and node.args):
        if isinstance(node.args[0], ast.Name):
          local.add((path, node.args[0].id))
        elif isinstance(node.args[0], ast.Attribute):
          anywhere.add(node.args[0].attr)
      if isinstance(node, ast.FunctionDef) and any(
          isinstance(d, ast.Name) and d.id in COMPILERS for d in node.decorator_list):
        local.add((path, node.name))
  found = set()
  for path, node in defs:
    if (path, node.name) in local or node.name in anywhere:
      a = node.args
      found.add((_rel(path), node.name, len(a.posonlyargs) + len(a.args) + len(a.kwonlyargs)))
  return sorted(found)


def test_no_compiled_function_takes_more_than_twelve_arguments():
  compiled = _compiled_functions()
  assert len(compiled) > 30  # the finder sees the kernels (it would pass on nothing)
  assert {name for _, name, _ in compiled} >= {"_mujoco_loop", "_twin_loop", "_before_step",
                                               "_env_step_single", "roll", "rhs"}
  assert [c for c in compiled if c[2] > MAX_COMPILED_ARGUMENTS] == []
