"""No import cycle in the installed package (import-linter's layer contracts, run by `make check`,
say nothing about cycles): every direct import, deferred ones inside functions included, is
checked for a chain back to its importer, with grimp, the graph library import-linter uses."""
from __future__ import annotations

import grimp


def cycles(graph: grimp.ImportGraph) -> set[tuple[str, str]]:
    found = set()
    for importer in graph.modules:
        for imported in graph.find_modules_directly_imported_by(importer):
            if graph.chain_exists(importer=imported, imported=importer):
                found.add((min(importer, imported), max(importer, imported)))
    return found


def test_the_package_has_no_import_cycle() -> None:
    graph = grimp.build_graph('excavator_payload', exclude_type_checking_imports=True)
    assert len(graph.modules) > 60
    assert cycles(graph) == set()


def test_a_cycle_would_be_found() -> None:
    """lifts imports the kinematics (through estimation): the reverse import closes a cycle."""
    graph = grimp.build_graph('excavator_payload', exclude_type_checking_imports=True)
    graph.add_import(importer='excavator_payload.kinematics', imported='excavator_payload.lifts')
    assert any('excavator_payload.kinematics' in pair for pair in cycles(graph))
