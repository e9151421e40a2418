"""The package's import graph by layer; exits 1 if a lower layer imports a higher one.

Layers, lowest first (a module belongs to the first layer whose prefix it matches):
  core      errors, options, guards, compute, runlog, resume, tasks, methods, layers, viz: what every layer uses
  library   envs, tracking, data, planner, policy, experts, agent: what a user builds on or deploys
  training  train/ (planner, pretrain, online, online_vpt: the stages that train) and eval/ (the evaluation loop)
  pipeline  pipeline/ (run, sweep, report) and diagnose/: stages put together
  cli       the command line
Every import counts, at module level or inside a function. Usage: python scripts/import_layers.py [--quiet]
"""
from __future__ import annotations

import ast
import sys
from collections import defaultdict
from pathlib import Path

SRC = Path(__file__).resolve().parent.parent / "src"
LAYERS = [  # (layer, module prefixes)
    ("core", ("hinflow.errors", "hinflow.options", "hinflow.guards", "hinflow.compute", "hinflow.runlog",
              "hinflow.resume", "hinflow.tasks", "hinflow.methods", "hinflow.layers", "hinflow.viz", "hinflow.workers")),
    ("library", ("hinflow.envs", "hinflow.tracking", "hinflow.data", "hinflow.planner", "hinflow.policy",
                 "hinflow.experts", "hinflow.agent")),
    ("training", ("hinflow.train", "hinflow.eval")),
    ("pipeline", ("hinflow.pipeline", "hinflow.diagnose")),
    ("cli", ("hinflow.cli", "hinflow.commands")),
]
ORDER = ["core", "library", "training", "pipeline", "cli"]


def layer_of(module: str) -> str | None:
    if module == "hinflow":  # the package marker only
        return "core"
    for layer, prefixes in LAYERS:
        if any(module == p or module.startswith(p + ".") for p in prefixes):
            return layer
    return None


def modules() -> dict[str, Path]:
    out = {}
    for path in sorted((SRC / "hinflow").rglob("*.py")):
        parts = list(path.relative_to(SRC).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def imports(path: Path, module: str) -> list[tuple[str, int, bool]]:
    """(imported hinflow module, line, inside a function) for every import in the file."""
    tree = ast.parse(path.read_text())
    found = []

    def visit(node, in_function: bool):
        for child in ast.iter_child_nodes(node):
            inner = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef))
            if isinstance(child, ast.Import):
                found.extend((a.name, child.lineno, inner) for a in child.names if a.name.startswith("hinflow"))
            elif isinstance(child, ast.ImportFrom) and child.module and child.module.startswith("hinflow"):
                found.append((child.module, child.lineno, inner))
            visit(child, inner)

    visit(tree, False)
    return found


def main() -> int:
    quiet = "--quiet" in sys.argv
    mods = modules()
    unplaced = [m for m in mods if layer_of(m) is None]
    edges = defaultdict(lambda: defaultdict(int))
    violations, lazy = [], 0
    for mod, path in mods.items():
        here = layer_of(mod)
        for target, line, inner in imports(path, mod):
            there = layer_of(target)
            lazy += inner
            if here is None or there is None:
                continue
            edges[here][there] += 1
            if ORDER.index(there) > ORDER.index(here):
                violations.append(f"{path.relative_to(SRC.parent)}:{line}: {mod} ({here}) imports {target} ({there})")
    if not quiet:
        for layer in ORDER:
            members = sorted(m for m in mods if layer_of(m) == layer)
            uses = ", ".join(f"{k} {v}" for k, v in sorted(edges[layer].items(), key=lambda kv: ORDER.index(kv[0])))
            print(f"{layer:9s} {len(members):3d} modules; imports of: {uses or '-'}")
        print(f"{sum(sum(v.values()) for v in edges.values())} imports between hinflow modules, {lazy} inside functions")
    for m in unplaced:
        print(f"unplaced module (add it to a layer in {Path(__file__).name}): {m}", file=sys.stderr)
    for v in violations:
        print(f"layer violation: {v}", file=sys.stderr)
    return 1 if violations or unplaced else 0


if __name__ == "__main__":
    raise SystemExit(main())
