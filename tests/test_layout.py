"""The repository's shape: imports go one way down the pipeline (no circle, function-local imports included), and
the README stays an answer-first page for users."""
import ast
import re
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "ymlab"


def import_graph() -> dict[str, set[str]]:
    """ymlab module -> the ymlab modules it imports anywhere in its file (top level or inside functions)."""
    modules = {p.stem for p in PACKAGE.glob("*.py")}
    graph = {m: set() for m in modules}
    for path in PACKAGE.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level == 1:
                targets = [node.module.split(".")[0]] if node.module else [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "ymlab":
                targets = [node.module.split(".")[1]] if "." in node.module else [a.name for a in node.names]
            elif isinstance(node, ast.Import):
                targets = [a.name.split(".")[1] for a in node.names if a.name.startswith("ymlab.")]
            else:
                continue
            graph[path.stem] |= {t for t in targets if t in modules and t != path.stem}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm)."""
    index, low, stack, on, found, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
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
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_cycle_finder_finds_a_circle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_ymlab_has_no_import_circle():
    graph = import_graph()
    assert {"store", "files", "configs", "dataset", "meshes", "grasps"} <= set(graph)  # the graph was read
    assert "dataset" in graph["training"] and "files" in graph["meshes"]
    assert cycles(graph) == [], "an import circle: a module imports (maybe inside a function) one that imports it back"


def test_the_lowest_modules_import_nothing_of_ymlab():
    graph = import_graph()
    for module in ("files", "forces", "gripper", "threads", "objects"):
        assert graph[module] == set(), f"{module} is at the bottom of the pipeline: {graph[module]}"


def test_the_readme_answers_first_for_users():
    text = (ROOT / "README.md").read_text()
    words = len(text.split())
    assert words <= 1500, f"README.md has {words} words"
    cells = [c.strip() for line in text.splitlines() if line.startswith("|") for c in line.strip("|").split("|")]
    assert cells and max(len(c) for c in cells) <= 300
    assert not re.search(r"\bissues? \d+", text, re.IGNORECASE)
    assert "⟨" not in text, "a placeholder is left in the README"
    for heading in ("## Results", "## Reproduce the thesis", "## Estimate E of your own object", "## Licence and citation"):
        assert heading in text
    for link in re.findall(r"\]\(([^)#]+)", text):  # every relative link resolves
        if not link.startswith("http"):
            assert (ROOT / link).exists(), link


def test_licence_and_citation():
    assert "MIT License" in (ROOT / "LICENSE").read_text()
    assert 'license = "MIT"' in (ROOT / "pyproject.toml").read_text()
    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    assert cff["cff-version"] == "1.2.0" and cff["license"] == "MIT" and cff["references"][0]["type"] == "thesis"


def test_the_narrative_and_the_studies_have_their_places():
    """notebooks/ holds the main narrative (Parts I and II); every study is a folder of studies/ with a README.md of
    findings, a LOG.md of its history and its notebooks or script, and every relative link in them resolves."""
    from ymlab.runner import PARTS, STUDIES, notebook_paths, study_names, study_notebooks

    narrative = {p.stem[:2] for p in (ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb")}
    assert narrative == set(PARTS["thesis"] + PARTS["beyond"])
    studies = study_names()
    assert sorted(n for s in studies for n in study_notebooks(s)) == sorted(PARTS["studies"])
    assert len(notebook_paths()) == len(narrative) + len(PARTS["studies"])
    assert (STUDIES / "README.md").exists()
    for s in studies:
        folder = STUDIES / s
        assert (folder / "LOG.md").exists(), f"studies/{s} has no LOG.md"
        assert study_notebooks(s) or list(folder.glob("*.py")), f"studies/{s} has neither notebooks nor a script"
        for doc in ("README.md", "LOG.md"):
            text = (folder / doc).read_text()
            assert not re.search(r"\bissues? \d+", text, re.IGNORECASE), f"studies/{s}/{doc} names an issue"
            for link in re.findall(r"\]\(([^)#]+)", text):
                if not link.startswith("http"):
                    assert (folder / link).exists(), f"studies/{s}/{doc}: {link}"
        readme = (folder / "README.md").read_text()
        assert len(readme.split()) <= 700, f"studies/{s}/README.md is longer than a screen or two"
        assert not re.search(r"\b20\d\d-\d\d-\d\d\b", readme), f"studies/{s}/README.md carries dates: they go in LOG.md"


def test_the_package_names_no_notebook():
    """ymlab is the core: its code and docstrings cite a study's folder, never a notebook by number."""
    for path in PACKAGE.glob("*.py"):
        hits = re.findall(r"\bnotebooks? \d\d\b", path.read_text())
        assert not hits, f"{path.name} names {hits}"
