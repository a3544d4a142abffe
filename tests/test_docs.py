"""The README stays short, links every docs/ page, and every relative link in README.md and docs/*.md resolves."""

import glob
import os
import re

import pytest
from conftest import ROOT

README = os.path.join(ROOT, "README.md")
PAGES = sorted(glob.glob(os.path.join(ROOT, "docs", "*.md")))
MAX_README_LINES = 220
LINK = re.compile(r"!?\[(?:[^\]\[]|\[[^\]]*\])*\]\(([^)\s]+)\)")  # [text](target), ![alt](target); [x] in text


def prose(text):
    """``text`` without fenced code blocks and inline code, where a bracket is not a link."""
    text = re.sub(r"^```.*?^```", "", text, flags=re.S | re.M)
    return re.sub(r"`[^`\n]*`", "", text)


def links(path):
    return LINK.findall(prose(open(path, encoding="utf-8").read()))


def anchors(path):
    """GitHub's heading anchors: lower case, punctuation dropped, spaces to '-', repeats numbered -1, -2, ..."""
    seen, out = {}, set()
    for heading in re.findall(r"^#{1,6}\s+(.+?)\s*#*\s*$", prose(open(path, encoding="utf-8").read()), flags=re.M):
        slug = re.sub(r"[^\w\- ]", "", heading.lower()).replace(" ", "-")
        out.add(f"{slug}-{seen[slug]}" if slug in seen else slug)
        seen[slug] = seen.get(slug, 0) + 1
    return out


def broken_links(path, root=ROOT):
    bad = []
    for target in links(path):
        if re.match(r"[a-z][a-z0-9+.-]*:", target):  # http:, https:, mailto: - not checked here
            continue
        file, _, anchor = target.partition("#")
        dest = os.path.normpath(os.path.join(os.path.dirname(path), file)) if file else path
        if not os.path.exists(dest):
            bad.append(f"{target}: no such file")
        elif not os.path.realpath(dest).startswith(os.path.realpath(root) + os.sep):
            bad.append(f"{target}: outside the repository")
        elif anchor and (not dest.endswith(".md") or anchor not in anchors(dest)):
            bad.append(f"{target}: no heading #{anchor} in {os.path.relpath(dest, root)}")
    return bad


def test_docs_pages_exist():
    assert len(PAGES) >= 5, "docs/*.md pages expected"


@pytest.mark.parametrize("path", [README, *PAGES], ids=lambda p: os.path.relpath(p, ROOT))
def test_relative_links_resolve(path):
    assert broken_links(path) == []


def test_every_docs_page_is_linked_from_the_readme():
    linked = {os.path.normpath(os.path.join(ROOT, t.partition("#")[0])) for t in links(README)}
    assert [os.path.relpath(p, ROOT) for p in PAGES if p not in linked] == []


def test_every_docs_page_starts_with_a_title_and_a_sentence():
    for path in PAGES:
        lines = open(path, encoding="utf-8").read().split("\n")
        assert lines[0].startswith("# ") and not lines[1].strip() and lines[2].strip(), path


def test_readme_is_short():
    n = len(open(README, encoding="utf-8").read().splitlines())
    assert n <= MAX_README_LINES, f"README.md has {n} lines (at most {MAX_README_LINES}): move depth into docs/"


def test_readme_gives_the_test_command_ci_runs():
    ci = open(os.path.join(ROOT, ".ci", "run"), encoding="utf-8").read()
    commands = [line.strip() for line in ci.splitlines() if line.strip().startswith("python -m pytest")]
    assert len(commands) == 1 and "-m" not in commands[0].split()[3:], f"CI runs the whole suite, once: {commands}"
    blocks = re.findall(r"^```bash\n(.*?)^```", open(README, encoding="utf-8").read(), flags=re.S | re.M)
    assert any(line.split("#")[0].strip() == commands[0] for b in blocks for line in b.splitlines())


def test_link_checker_catches_broken_links(tmp_path):
    (tmp_path / "a.md").write_text("# A page\n\n## Two words\n")
    page = tmp_path / "page.md"
    page.write_text(
        "# P\n\n[ok](a.md) [ok](a.md#two-words) [ok](#p) ![x [y]](a.md) [web](https://example.org/none)\n"
        "[gone](b.md) [bad anchor](a.md#three) `[code](c.md)`\n```\n[fenced](d.md)\n```\n"
    )
    assert links(str(page)) == ["a.md", "a.md#two-words", "#p", "a.md", "https://example.org/none", "b.md",
                                "a.md#three"]
    expected = ["b.md: no such file", "a.md#three: no heading #three in a.md"]
    assert broken_links(str(page), root=str(tmp_path)) == expected
    assert broken_links(str(page), root=str(tmp_path / "sub"))[0] == "a.md: outside the repository"
    assert anchors(README) >= {"results", "set-up-and-run"}


EXCERPT = re.compile(r'^```python title="([^"]+)"\n(.*?)^```', flags=re.S | re.M)  # a quoted excerpt of a file


def stale_excerpts(path, root=ROOT):
    """The ```python title="FILE"``` blocks of a page that are no longer lines of FILE, verbatim and in a row."""
    bad = []
    for name, block in EXCERPT.findall(open(path, encoding="utf-8").read()):
        quoted = block.rstrip("\n").split("\n")
        source = open(os.path.join(root, name), encoding="utf-8").read().split("\n")
        windows = (source[i : i + len(quoted)] for i in range(len(source) - len(quoted) + 1))
        if quoted not in windows:
            bad.append(f"{name}: {quoted[0].strip()} ...")
    return bad


def test_the_code_excerpts_of_the_docs_are_the_code(tmp_path):
    pages = [p for p in PAGES if EXCERPT.search(open(p, encoding="utf-8").read())]
    assert os.path.join(ROOT, "docs", "method.md") in pages
    assert {p: stale_excerpts(p) for p in pages} == {p: [] for p in pages}
    # the check fails on an excerpt that has drifted from its file
    (tmp_path / "a.py").write_text("x = 1\ny = 2\nz = 3\n")
    page = tmp_path / "page.md"
    page.write_text('```python title="a.py"\ny = 2\nz = 3\n```\n\n```python title="a.py"\nx = 1\nz = 3\n```\n')
    assert stale_excerpts(str(page), root=str(tmp_path)) == ["a.py: x = 1 ..."]
