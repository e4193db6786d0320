"""The architecture holds: imports go one way down the layers, no import cycles (issue 15).

The layers and what each may use are written down once, in ``tests/helpers/import_graph.py``;
``docs/architecture.md`` carries the diagram drawn from the same graph (``python
tools/architecture_graph.py --write``), and the last test fails when the diagram is stale.
"""

from __future__ import annotations

import re

from helpers.import_graph import (BY_NAME, LAYERS, ROOT, cycles, import_graph, layer_of, layer_violations,
                                  mermaid, module_cycles, module_files, package_graph)


def test_every_module_belongs_to_a_declared_layer():
    for mod in module_files():
        assert layer_of(mod).name in BY_NAME


def test_layers_only_use_layers_declared_before_them():
    seen: set[str] = set()
    for layer in LAYERS:
        assert set(layer.uses) <= seen, f"{layer.name} uses a layer declared after it"
        seen.add(layer.name)


def test_imports_follow_the_layers():
    assert layer_violations(import_graph()) == []


def test_no_import_cycle_between_modules():
    assert module_cycles(import_graph()) == []


def test_no_import_cycle_between_packages():
    assert cycles(package_graph(import_graph())) == []


def test_the_checker_catches_an_import_against_the_layers(tmp_path):
    """A planted upward import (the world importing the command line) is reported with its line."""
    g = import_graph()
    g = {**g, "missionplan.world.grid": g["missionplan.world.grid"] | {("missionplan.cli.main", 7)}}
    assert layer_violations(g) == [
        "missionplan.world.grid:7 imports missionplan.cli.main: layer 'world' may not use 'cli'"]
    g["missionplan.cli.main"] = g["missionplan.cli.main"] | {("missionplan.world.grid", 1)}
    assert ["missionplan.cli.main", "missionplan.world.grid"] in module_cycles(g)


def test_architecture_diagram_is_generated_from_the_code():
    doc = (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8")
    block = re.search(r"<!-- layer-graph -->\n```mermaid\n(.*?)```\n<!-- /layer-graph -->", doc, re.S)
    assert block, "docs/architecture.md has no generated layer graph"
    assert block.group(1) == mermaid(import_graph()), "stale: run python tools/architecture_graph.py --write"
