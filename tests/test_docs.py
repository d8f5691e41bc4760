"""The documentation holds together: every relative link and image in README.md
and docs/*.md resolves (the file exists; a ``#anchor`` names a heading of the
page it points to), and docs/design.md's table of layer arrows is the
architecture test's ``ALLOWED`` (tests/test_architecture.py), row for row.

Pure: the files are read and parsed, nothing is imported or run.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md"] + sorted((ROOT / "docs").glob("*.md"))

FENCE = re.compile(r"^(```|~~~).*?^\1[ \t]*$", re.M | re.S)
CODE_SPAN = re.compile(r"(`+)(?!`).*?(?<!`)\1(?!`)", re.S)
LINK = re.compile(r"!?\[(?:[^\[\]]|\[[^\]]*\])*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
HEADING = re.compile(r"^(#{1,6})[ \t]+(.+?)[ \t]*#*[ \t]*$", re.M)


def prose(text: str) -> str:
    """The page without its fenced code blocks (their ``#`` lines are no headings)."""
    return FENCE.sub("", text)


def links(text: str) -> list[str]:
    body = CODE_SPAN.sub("", prose(text))
    return LINK.findall(body)


def slug(heading: str) -> str:
    """GitHub's anchor for a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading)      # a link keeps its text
    text = re.sub(r"[^\w\- ]", "", text.lower())
    return text.replace(" ", "-")


def anchors(page: Path) -> set[str]:
    seen: dict[str, int] = {}
    out = set()
    for _level, title in HEADING.findall(prose(page.read_text())):
        base = slug(title)
        n = seen.get(base, 0)
        seen[base] = n + 1
        out.add(base if n == 0 else f"{base}-{n}")
    return out


def test_slugs_follow_github():
    assert slug("Sweeps: `amm sweep`") == "sweeps-amm-sweep"
    assert slug("6. The process, in layers") == "6-the-process-in-layers"
    assert slug("Figures (measured here: 2-core Xeon VM, Python 3.11)") == \
        "figures-measured-here-2-core-xeon-vm-python-311"
    assert slug("Link budget (companion/mavlink/budget.py)") == "link-budget-companionmavlinkbudgetpy"


def test_links_skip_code():
    text = "a [x](one.md) `[y](two.md)`\n\n```sh\n[z](three.md)\n```\n\n![w](four.png \"a title\")\n"
    assert links(text) == ["one.md", "four.png"]


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_resolves(page):
    bad = []
    for target in links(page.read_text()):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target):          # http:, https:, mailto: ...
            continue
        path, _, anchor = target.partition("#")
        dest = (page.parent / path).resolve() if path else page
        if not dest.exists():
            bad.append(f"{target}: no such file")
        elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            bad.append(f"{target}: no heading #{anchor} in {dest.relative_to(ROOT)}")
    assert not bad, f"{page.relative_to(ROOT)}:\n" + "\n".join(bad)


def allowed_rule() -> dict[str, set[str]]:
    """``ALLOWED`` as tests/test_architecture.py writes it (parsed, not imported)."""
    tree = ast.parse((ROOT / "tests" / "test_architecture.py").read_text())
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(getattr(t, "id", "") == "ALLOWED" for t in node.targets):
            return {k: set(v) for k, v in ast.literal_eval(node.value).items()}
    raise AssertionError("tests/test_architecture.py has no ALLOWED")


def design_arrows() -> dict[str, set[str]]:
    """The "layer | may import" table of docs/design.md."""
    text = prose((ROOT / "docs" / "design.md").read_text())
    start = text.index("| layer | may import |")
    rows = {}
    for line in text[start:].splitlines()[2:]:
        if not line.startswith("|"):
            break
        layer, may = (c.strip() for c in line.strip("|").split("|"))
        rows[layer.strip("`")] = set(re.findall(r"`(\w+)`", may))
    return rows


def test_design_arrows_are_the_architecture_rules():
    rule = {layer: imports - {layer} for layer, imports in allowed_rule().items()}
    assert design_arrows() == rule
