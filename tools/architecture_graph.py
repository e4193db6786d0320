#!/usr/bin/env python3
"""Print (or write into docs/architecture.md) the layer graph read from the code's imports.

The layers are those of ``tests/helpers/import_graph.py`` (the table the layer test checks);
each arrow is labelled with the number of import statements behind it. Also prints the
modules and functions over the size limits of issue 15 (600 lines, 80 lines).

Usage::

    python tools/architecture_graph.py            # print the Mermaid graph and the size report
    python tools/architecture_graph.py --write    # refresh the block in docs/architecture.md
"""

from __future__ import annotations

import argparse
import ast
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from helpers.import_graph import import_graph, layer_violations, mermaid, module_cycles, module_files  # noqa: E402

DOC = ROOT / "docs" / "architecture.md"
MODULE_LINES = 600
FUNCTION_LINES = 80


def size_report() -> list[str]:
    """Modules over MODULE_LINES lines and functions over FUNCTION_LINES lines."""
    out = []
    for mod, path in module_files().items():
        text = path.read_text(encoding="utf-8")
        n = text.count("\n")
        if n > MODULE_LINES:
            out.append(f"module   {n:5d} lines  {path.relative_to(ROOT)}")
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                length = node.end_lineno - node.lineno + 1
                if length > FUNCTION_LINES:
                    out.append(f"function {length:5d} lines  {path.relative_to(ROOT)}:{node.lineno} {node.name}")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--write", action="store_true", help="refresh the generated block in docs/architecture.md")
    args = ap.parse_args(argv)
    graph = import_graph()
    text = mermaid(graph)
    if args.write:
        doc = DOC.read_text(encoding="utf-8")
        new, n = re.subn(r"(<!-- layer-graph -->\n```mermaid\n).*?(```\n<!-- /layer-graph -->)",
                         lambda m: m.group(1) + text + m.group(2), doc, flags=re.S)
        if n != 1:
            print(f"{DOC}: no <!-- layer-graph --> block", file=sys.stderr)
            return 2
        DOC.write_text(new, encoding="utf-8")
        print(f"wrote {DOC.relative_to(ROOT)}")
    else:
        print(text)
    problems = layer_violations(graph) + [" <-> ".join(c) for c in module_cycles(graph)]
    for line in problems:
        print("LAYER", line)
    for line in size_report():
        print(line)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
