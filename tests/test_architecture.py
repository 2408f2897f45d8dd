"""The layers of docs/architecture.md hold (import-linter contracts), no module imports in a circle, imports sit at
the top of their files except at the named boundaries, and the registry is the one list of algorithms: no
algorithm is named in cli/ or experiments/, and docs/architecture.md's worked example works as written."""

from __future__ import annotations

import ast
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "rilnav"

LAZY_BOUNDARIES = {
    "rilnav/__init__.py": "`rilnav.train` and `rilnav.load` bring in torch when first used",
    "rilnav/worlds/__init__.py": "GridNav's world (its Numba kernels) loads when a GridNav world is first made",
}
"""The modules allowed imports inside functions without a comment: the library's two lazy boundaries (the CLI's
is `importlib` in `rilnav.cli.main`, which is not an import statement)."""


def test_the_import_contracts_are_kept(monkeypatch):
    importlinter_cli = pytest.importorskip("importlinter.cli")
    monkeypatch.chdir(ROOT)
    assert importlinter_cli.lint_imports(config_filename=str(ROOT / "pyproject.toml")) == 0


def import_cycles() -> list[list[str]]:
    """The strongly connected sets of rilnav's modules in its import graph (every import, those inside functions
    and under TYPE_CHECKING included), each of more than one module: every import circle is in one of them."""
    grimp = pytest.importorskip("grimp")
    graph = grimp.build_graph("rilnav")
    modules = sorted(graph.modules)
    edges = {m: sorted(set(graph.find_modules_directly_imported_by(m)) & set(modules)) for m in modules}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    cycles = []

    def visit(module: str) -> None:  # Tarjan's strongly connected components
        index[module] = low[module] = len(index)
        stack.append(module)
        for other in edges[module]:
            if other not in index:
                visit(other)
                low[module] = min(low[module], low[other])
            elif other in stack:
                low[module] = min(low[module], index[other])
        if low[module] == index[module]:
            component = []
            while True:
                member = stack.pop()
                component.append(member)
                if member == module:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 5000))
    for module in modules:
        if module not in index:
            visit(module)
    return cycles


def test_no_module_imports_in_a_circle():
    assert import_cycles() == []


def _function_imports(path: Path) -> list[tuple[int, str]]:
    """(line, text) of every import statement inside a function of the file."""
    source = path.read_text()
    lines = source.splitlines()
    found = []

    def visit(node: ast.AST, inside: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if inside and isinstance(child, (ast.Import, ast.ImportFrom)):
                found.append((child.lineno, lines[child.lineno - 1]))
            visit(child, inside or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)))

    visit(ast.parse(source), False)
    return found


def test_imports_inside_functions_are_boundaries_or_say_why():
    """Imports go at the top of a file. Inside a function only at a lazy boundary (`LAZY_BOUNDARIES`), or with a
    comment on the line saying why (an optional dependency)."""
    unexplained = []
    for path in sorted(SRC.rglob("*.py")):
        name = str(path.relative_to(SRC.parent))
        for line, text in _function_imports(path):
            if name not in LAZY_BOUNDARIES and "#" not in text:
                unexplained.append(f"{name}:{line}: {text.strip()}")
    assert unexplained == []


def _string_literals(path: Path) -> list[tuple[int, str]]:
    """(line, value) of the string constants of a file, attribute names of getattr/setattr calls left out."""
    tree = ast.parse(path.read_text())
    attribute_names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and len(node.args) >= 2 and isinstance(node.args[1], ast.Constant):
            callee = node.func.attr if isinstance(node.func, ast.Attribute) else getattr(node.func, "id", "")
            if callee in ("getattr", "setattr", "hasattr", "__setattr__"):
                attribute_names.add(id(node.args[1]))
    return [(node.lineno, node.value) for node in ast.walk(tree)
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in attribute_names]


def test_no_algorithm_is_named_in_the_cli_or_the_experiments():
    """The CLI and the experiments ask the registry (names, roles, labels); adding or renaming an algorithm
    touches its own module only."""
    from rilnav.agents import registry

    names = set(registry.names())
    named = [f"{path.relative_to(SRC)}:{line}: {value!r}"
             for folder in ("cli", "experiments") for path in sorted((SRC / folder).rglob("*.py"))
             for line, value in _string_literals(path) if value in names]
    assert named == []


def test_every_registered_algorithm_declares_what_applies():
    from rilnav.agents import registry
    from rilnav.agents.base.entry import LearnerConfig

    for name in registry.names():
        entry = registry.get(name)
        assert entry.name == name and entry.policy_type.algo == name
        assert set(entry.budgets) <= set(registry.BUDGETS) and entry.summary
        assert issubclass(entry.config_type, LearnerConfig)
        assert all(registry.names().index(part) < registry.names().index(name) for part in entry.reuses)
        if entry.online:
            assert type(entry.config_type().run_dqn).__name__ == "DQNConfig"
    with pytest.raises(ValueError, match="algo='nope' is unknown: allowed rl, il, ril, qtable"):
        registry.get("nope")


def test_an_entry_is_keyword_only_plain_data():
    from rilnav.agents.base.entry import Algorithm
    from rilnav.agents.bc.bc import ENTRY, BCConfig, train

    with pytest.raises(TypeError):
        Algorithm("x", "X", "summary", BCConfig, train, ENTRY.policy_type)  # positional arguments are refused
    with pytest.raises(ValueError, match="policy_type BCPolicy.algo must be 'x'"):
        Algorithm(name="x", label="X", summary="s", config_type=BCConfig, train=train, policy_type=ENTRY.policy_type)
    with pytest.raises(ValueError, match="budgets \\['updates'\\] unknown"):
        Algorithm(name="il", label="X", summary="s", config_type=BCConfig, train=train,
                  policy_type=ENTRY.policy_type, budgets=("updates",))


def test_a_failing_algorithm_import_surfaces_as_that_error(tmp_path):
    """The registry imports its algorithms at the top: a module that cannot be imported is its own error, not a
    registry that answers "unknown algorithm"."""
    import subprocess

    broken = tmp_path / "sitecustomize.py"
    broken.write_text("import sys, importlib.abc\n"
                      "class Block(importlib.abc.MetaPathFinder):\n"
                      "    def find_spec(self, name, path, target=None):\n"
                      "        if name == 'rilnav.agents.dqn.sqil':\n"
                      "            raise ImportError('sqil is broken on purpose')\n"
                      "sys.meta_path.insert(0, Block())\n")
    done = subprocess.run([sys.executable, "-c", "from rilnav.agents import registry; registry.get('rl')"],
                          capture_output=True, text=True, env={"PYTHONPATH": str(tmp_path), "PATH": ""})
    assert done.returncode != 0 and "sqil is broken on purpose" in done.stderr


def _worked_example() -> tuple[str, str]:
    """The two Python blocks of docs/architecture.md's worked example: the algorithm's module, and its
    registration."""
    text = (ROOT / "docs" / "architecture.md").read_text()
    section = text[text.index("### Adding an algorithm: a worked example"):]
    blocks = re.findall(r"```python\n(.*?)```", section, flags=re.S)
    return blocks[0], blocks[1]


def test_the_worked_example_of_docs_architecture_works_as_written(tmp_path, monkeypatch, capsys):
    """Its module and its registration, run as written: then `rilnav train`, `rilnav eval` and the loader know
    the new algorithm, and an argument that does not apply is refused by the rules its entry states."""
    from rilnav.agents import registry
    from rilnav.agents.api import load
    from rilnav.cli.main import main

    module, registration = _worked_example()
    package = tmp_path / "example"
    package.mkdir()
    (package / "bigbc.py").write_text(module)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(registry, "ALGORITHMS", dict(registry.ALGORITHMS))
    exec(compile(registration.replace("from rilnav.agents.bc import bigbc", "from example import bigbc"),
                 "docs/architecture.md", "exec"), {})
    assert "bigbc" in registry.names()
    monkeypatch.chdir(tmp_path)
    assert main(["train", "bigbc", "--num-demos", "30", "--no-learning-check", "--out", "run"]) == 0
    assert main(["eval", "run", "--test-maps", "5"]) == 0
    assert load(tmp_path / "run").algo == "bigbc"
    assert main(["train", "bigbc", "--episodes", "5", "--out", "other"]) == 2
    assert "--episodes does not apply to bigbc (it takes no budget)" in capsys.readouterr().err


def test_the_cli_help_lists_what_the_registry_holds(capsys):
    from rilnav.agents import registry
    from rilnav.cli.main import main

    with pytest.raises(SystemExit):
        main(["train", "--help"])
    shown = "".join(capsys.readouterr().out.split())  # argparse wraps (and hyphenates) the lines
    for name in registry.names():
        assert "".join(f"{name}: {registry.get(name).summary}".split()) in shown
    assert "".join(f"gradient updates ({', '.join(registry.applies_to('iterations'))};".split()) in shown


def test_the_readme_table_of_algorithms_is_the_registry():
    from rilnav.agents import registry

    assert registry.markdown_table() in (ROOT / "README.md").read_text()
