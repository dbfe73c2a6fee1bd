"""Size of the package's code: lines (all, and without blank and comment-only lines), the largest
modules and the largest functions (issue 21's benchmark). ``python benchmarks/code_size.py [ROOT]``
measures ROOT/modelgen (default: this checkout), so two checkouts can be compared."""

from __future__ import annotations

import ast
import sys
from pathlib import Path


def measure(root: Path) -> dict:
    files = sorted((root / "modelgen").rglob("*.py"))
    total = code = 0
    modules, functions = [], []
    for path in files:
        text = path.read_text()
        lines = text.splitlines()
        total += len(lines)
        code += sum(1 for ln in lines if ln.strip() and not ln.strip().startswith("#"))
        rel = str(path.relative_to(root))
        modules.append((len(lines), rel))
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                functions.append((node.end_lineno - node.lineno + 1, f"{rel}:{node.lineno} {node.name}"))
    return {
        "files": len(files),
        "lines": total,
        "code_lines": code,
        "largest_modules": sorted(modules, reverse=True)[:5],
        "largest_functions": sorted(functions, reverse=True)[:5],
    }


def main() -> None:
    root = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).resolve().parents[1]
    m = measure(root)
    print(f"{root}: {m['files']} files, {m['lines']} lines ({m['code_lines']} without blank and comment lines)")
    print("largest modules: " + "; ".join(f"{p} {n}" for n, p in m["largest_modules"]))
    print("largest functions: " + "; ".join(f"{p} {n}" for n, p in m["largest_functions"]))


if __name__ == "__main__":
    main()
