"""The layout rules of docs/architecture.md, checked on the source: layers import downward only,
siblings in a layer are independent, no module takes part in an import cycle, everything is
inside the `myoarm` namespace, every package folder ships in the wheel, and nothing in the
repository points at files outside it."""

from __future__ import annotations

import ast
import functools
import re
import subprocess
import tomllib
import unicodedata
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
# repository folder → its package in the `myoarm` namespace (pyproject.toml's package-dir)
FOLDERS = {"host": "host", "sim": "sim", "bench": "bench", "firmware_profiles": "firmware_profiles",
           "configs": "configs"}

# Bottom to top: a module may import its own component and any component of a lower layer;
# components of one layer do not import each other. docs/architecture.md explains each.
LAYERS = [
    ["host", "host.errors", "host.argtypes", "host.console", "configs"],
    ["firmware_profiles", "host.model", "host.files"],
    ["host.dynamics", "host.motion_estimation"],
    ["host.muscles"],
    ["host.config"],
    ["host.opensim", "host.paper"],
    ["host.bus"],
    ["host.recording", "host.render"],
    ["host.replay", "sim"],
    ["host.crosscheck", "host.animation"],
    ["host.identify", "host.live"],
    ["bench"],
    ["host.cli"],
]
LAYER = {component: k for k, layer in enumerate(LAYERS) for component in layer}


def _modules() -> dict[str, Path]:
    """Every module of the namespace, dotted name without the "myoarm." prefix → file."""
    found = {}
    for folder, package in FOLDERS.items():
        for path in sorted((ROOT / folder).rglob("*.py")):
            parts = list(path.relative_to(ROOT / folder).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            found[".".join([package, *parts])] = path
    return found


MODULES = _modules()


def _component(module: str) -> str:
    if module == "host":
        return "host"
    best = max((c for c in LAYER if c != "host" and (module == c or module.startswith(c + "."))),
               key=len, default=None)
    assert best is not None, f"myoarm.{module} is in no layer: add its package to LAYERS"
    return best


def _imports(module: str, path: Path) -> set[str]:
    """The namespace modules `module` imports (anywhere in the file, lazy imports included);
    `from pkg import name` counts as importing pkg.name when that is a module."""
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
                names = [f"myoarm.{target}"]
            else:
                names = [node.module or ""]
            names += [f"{names[0]}.{a.name}" for a in node.names]
        else:
            continue
        for name in names:
            if name.startswith("myoarm."):
                name = name.removeprefix("myoarm.")
                while name and name not in MODULES:
                    name = name.rpartition(".")[0]
                if name and name != module:
                    out.add(name)
    return out


@functools.cache
def graph() -> dict[str, set[str]]:
    """Every module's imports, parsed once, when a test first asks (not at collection)."""
    return {m: _imports(m, p) for m, p in MODULES.items()}


def test_every_module_is_in_a_layer():
    for module in MODULES:
        _component(module)


def test_layers_import_downward_only():
    wrong = []
    for module, targets in graph().items():
        here = _component(module)
        for target in targets:
            there = _component(target)
            if there == here or there == "host":
                continue
            if LAYER[there] > LAYER[here]:
                wrong.append(f"myoarm.{module} imports myoarm.{target}: {there} is above {here}")
            elif LAYER[there] == LAYER[here]:
                wrong.append(f"myoarm.{module} imports myoarm.{target}: {there} and {here} are "
                             "independent components of one layer")
    assert not wrong, "\n".join(sorted(wrong))


# The host reaches the emulator through its bus backend (an entry point, never an import) and
# its control channel; only the user's emulator commands import it (`myoarm sim serve`, and
# `sim replay-servo` / `identify-servo`, which drive an emulated servo in process).
HOST_TO_SIM = {"host.cli.sim": {"sim.options", "sim.serve"},
               "host.cli.replay_servo": {"sim.replay_servo", "sim.servo_log"},
               "host.cli.identify_servo": {"sim.fit_servo", "sim.servo_log"}}


def test_the_host_imports_the_emulator_only_for_its_command():
    wrong = sorted(f"myoarm.{module} imports myoarm.{target}"
                   for module, targets in graph().items() if _component(module).startswith("host")
                   for target in targets if _component(target) == "sim"
                   and target not in HOST_TO_SIM.get(module, set()))
    assert not wrong, "\n".join(wrong)


def test_the_emulator_neither_imports_nor_starts_the_command_line():
    # `python -m myoarm.sim` is the emulator's entry: a lower layer does not launch the top one
    wrong = sorted(f"myoarm.{module}" for module, path in MODULES.items()
                   if _component(module) == "sim" and (
                       any(_component(t) == "host.cli" for t in graph()[module])
                       or "myoarm.host.cli" in path.read_text(encoding="utf-8")))
    assert not wrong, wrong


def test_no_import_cycles():
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles = []

    def visit(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph()[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            scc = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                scc.append(w)
                if w == v:
                    break
            # a package's __init__ re-exporting its own modules is not a cycle of design
            if len(scc) > 1 and not _only_package_reexports(scc):
                cycles.append(sorted(scc))

    for v in sorted(graph()):
        if v not in index:
            visit(v)
    assert not cycles, "import cycles: " + "; ".join(" ↔ ".join(c) for c in cycles)


def _only_package_reexports(scc: list[str]) -> bool:
    inits = [m for m in scc if MODULES[m].name == "__init__.py"]
    if len(inits) != 1:
        return False
    package = inits[0]
    return all(m == package or m.startswith(package + ".") for m in scc) and all(
        package not in graph()[m] for m in scc if m != package)


def test_nothing_imports_the_bare_folders():
    # the repository's folders are reachable only as myoarm.*; a bare `import host` would find
    # the clone's folder by accident and load a second copy of every module
    bare = re.compile(r"^\s*(?:from|import)\s+(host|sim|bench|configs|firmware_profiles)\b",
                      re.M)
    offenders = [str(p.relative_to(ROOT)) for p in [*MODULES.values(),
                                                    *sorted((ROOT / "tests").rglob("*.py"))]
                 if bare.search(p.read_text(encoding="utf-8"))]
    assert not offenders


def test_every_package_folder_ships_in_the_wheel():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    setup = config["tool"]["setuptools"]
    assert {f"myoarm.{p}": f for p, f in FOLDERS.items()} == setup["package-dir"]
    listed = set(setup["packages"])
    wanted = set()
    for folder, package in FOLDERS.items():
        for d in [ROOT / folder, *sorted(p for p in (ROOT / folder).rglob("*") if p.is_dir())]:
            if "__pycache__" in d.parts:
                continue
            if (d / "__init__.py").is_file() or any(d.glob("*.toml")):
                rel = d.relative_to(ROOT / folder).parts
                wanted.add(".".join(["myoarm", package, *rel]))
    assert wanted == listed, f"missing: {sorted(wanted - listed)}, stale: {sorted(listed - wanted)}"


# Pointers to material that is not in the repository: the steering notes, their numbered
# sections and the tracker's issue numbers. Built from parts so this file does not match.
OUTSIDE = re.compile("|".join([r"\.\./" + "shared", r"\b" + "SP" + "EC" + r"\b",
                               "REFER" + r"ENCE\.md", r"\b[Ii]ssue" + r"s? #?\d"]))


def _tracked_files() -> list[Path]:
    try:
        out = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT,
                             capture_output=True, text=True, check=True).stdout
        return [ROOT / line for line in out.splitlines() if line]
    except (OSError, subprocess.CalledProcessError):  # not a git checkout (an sdist)
        return [p for p in ROOT.rglob("*") if p.is_file() and ".venv" not in p.parts]


@pytest.mark.parametrize("suffixes", [(".py", ".toml", ".md", ".txt", ".cfg", "")])
def test_nothing_points_outside_the_repository(suffixes):
    hits = []
    for path in _tracked_files():
        if path.suffix not in suffixes or not path.is_file():
            continue
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue
        for n, line in enumerate(text.splitlines(), 1):
            if OUTSIDE.search(line):
                hits.append(f"{path.relative_to(ROOT)}:{n}: {line.strip()[:90]}")
    assert not hits, f"{len(hits)} lines point outside the repository:\n" + "\n".join(hits)


def _slug(heading: str) -> str:
    """GitHub's anchor of a Markdown heading: lower case, punctuation dropped, spaces → -."""
    text = re.sub(r"[`*]", "", heading.strip().lower())
    kept = (c for c in text if c.isalnum() or c in "-_ " or unicodedata.category(c)[0] == "M")
    return "".join(kept).replace(" ", "-")


def test_documentation_links_resolve():
    docs = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    link = re.compile(r"\]\(([^)\s]+)\)")
    broken = []
    for doc in docs:
        for n, line in enumerate(doc.read_text(encoding="utf-8").splitlines(), 1):
            for target in link.findall(line):
                if re.match(r"[a-z]+:", target):
                    continue  # a web address: not checked here
                path, _, anchor = target.partition("#")
                file = (doc.parent / path).resolve() if path else doc
                if not file.exists():
                    broken.append(f"{doc.relative_to(ROOT)}:{n}: {target} (no such file)")
                elif anchor and file.suffix == ".md":
                    heads = [_slug(h) for h in re.findall(r"^#+ (.*)$", file.read_text(
                        encoding="utf-8"), re.M)]
                    if anchor not in heads:
                        broken.append(f"{doc.relative_to(ROOT)}:{n}: {target} (no such heading)")
    assert not broken, "\n".join(broken)
