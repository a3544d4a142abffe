"""The README stays short, links every docs/ page, and every relative link in README.md and docs/*.md resolves; the
numbers the pages quote from committed results are those results (the generated blocks, summary.json, the JSON of
the speed tables)."""

import glob
import json
import os
import re
import sys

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


# ---------------------------------------------------------------- numbers in the prose, checked against their source

def normalised(text):
    return " ".join(text.split())


def block(path, name):
    """The text between a page's <!-- name:start --> and <!-- name:end --> markers (written by report.py)."""
    text = open(path, encoding="utf-8").read()
    return text[text.index(f"<!-- {name}:start -->") : text.index(f"<!-- {name}:end -->")]


def prose_outside_blocks(path):
    """A page's text with its generated blocks and code left out, whitespace normalised."""
    text = re.sub(r"<!-- ([\w-]+):start -->.*?<!-- \1:end -->", "", open(path, encoding="utf-8").read(), flags=re.S)
    return normalised(re.sub(r"^```.*?^```", "", text, flags=re.S | re.M))


def tables(text):
    """Every markdown table of ``text`` as a list of {header: cell} rows, each row with the ### heading above it."""
    rows, header, heading = [], None, None
    for line in text.splitlines():
        if line.startswith("### "):
            heading = line[4:].strip()
        if not line.startswith("|"):
            header = None
            continue
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if header is None:
            header = cells
        elif not set("".join(cells)) <= set("-: "):
            rows.append({"###": heading, **dict(zip(header, cells))})
    return rows


def row(rows, **match):
    [found] = [r for r in rows if all(r.get(k) == v for k, v in match.items())]
    return found


def number(cell):
    """The leading number of a cell: '0.620 [0.580, 0.660]' -> 0.62, '500,000' -> 500000."""
    return float(re.match(r"-?[\d,]*\.?\d+", cell).group(0).replace(",", ""))


def agrees(quoted, source):
    """A number quoted in prose agrees with its source when it is the source rounded to the quoted digits (the
    source itself printed to 3 decimals)."""
    digits = len(quoted.partition(".")[2])
    return abs(float(quoted) - source) <= 0.5 * 10 ** -digits + 0.0005


def claim(text, pattern):
    found = re.search(pattern, text)
    assert found, f"no sentence matches {pattern!r}"
    return found.groups()


WORDS = {"two": 2, "three": 3, "four": 4, "five": 5, "six": 6, "seven": 7, "eight": 8}
FIDELITY = os.path.join(ROOT, "docs", "fidelity.md")


def test_readme_results_prose_is_the_generated_blocks():
    """The README's Results verdict paraphrases the results block below it and fidelity.md's generated blocks: each
    number it quotes is the block's, rounded, and each comparison it states holds there."""
    text = prose_outside_blocks(README)
    results = tables(block(README, "results"))
    side = tables(block(FIDELITY, "side-by-side"))
    late = tables(block(FIDELITY, "fidelity-slide-hier-5e5"))

    def ours(env, config, column="IQM (best) [95% CI]"):
        return number(row(results, **{"###": env, "Config": config})[column])

    # "The paper's order, HiER+ [HER] > HiER [HER] > Baseline [HER], holds on both envs": every pair agrees
    assert "The paper's order, HiER+ [HER] > HiER [HER] > Baseline [HER], holds on both envs" in text
    orderings = re.findall(r"(\d) agree, (\d) disagree", block(README, "results"))
    assert len(orderings) == 2 and all(d == "0" for _, d in orderings)
    envs = ("PandaSlide-v3", "PandaPickAndPlace-v3")
    quoted = claim(text, r"reaches or passes the paper's IQM: (\d\.\d+) against (\d\.\d+) on PandaSlide-v3, "
                         r"(\d\.\d+) against (\d\.\d+) on PandaPickAndPlace-v3\.")
    sources = [ours(env, "HiER+ [HER]", column) for env in envs for column in ("IQM (best) [95% CI]", "Paper IQM")]
    assert all(agrees(q, s) for q, s in zip(quoted, sources)), (quoted, sources)
    assert all(ours(env, "HiER+ [HER]") >= ours(env, "HiER+ [HER]", "Paper IQM") for env in envs)
    quoted = claim(text, r"HiER \[HER\] lies below the paper's IQM \((\d\.\d+) against (\d\.\d+), (\d\.\d+) against "
                         r"(\d\.\d+)\)")
    sources = [ours(env, "HiER [HER]", column) for env in envs for column in ("IQM (best) [95% CI]", "Paper IQM")]
    assert all(agrees(q, s) for q, s in zip(quoted, sources)), (quoted, sources)
    assert all(ours(env, "HiER [HER]") < ours(env, "HiER [HER]", "Paper IQM") for env in envs)

    # the authors' code's HiER [HER] on PandaSlide-v3 at 5e5: below the paper too, and not ahead of ours
    iqm, n = claim(text, r"so does the authors' own code's HiER \[HER\], (\d\.\d+) over its (\d) runs to 5e5 steps, "
                         r"not ahead of ours")
    theirs = row(side, env="PandaSlide-v3", config="HiER [HER]", code="authors' code", budget="500,000")
    assert int(n) == number(theirs["runs"]) and agrees(iqm, number(theirs["IQM of best success [95% CI]"]))
    assert number(theirs["IQM of best success [95% CI]"]) < ours("PandaSlide-v3", "HiER [HER]", "Paper IQM")
    pair = row(late, budget="500,000", **{"X > Y": "authors' code > ours"})
    assert number(pair["one-sided Mann-Whitney p, best"]) > 0.05, pair

    # "Unfinished": the runs per config at 5e5 on PandaPickAndPlace-v3, and where seed 3 stands
    (n,) = claim(text, r"PandaPickAndPlace-v3 has (\d) runs of each config at 5e5 steps")
    configs = ("Baseline [HER]", "HiER [HER]", "HiER+ [HER]")
    assert {ours("PandaPickAndPlace-v3", c, "Seeds") for c in configs} == {int(n)}
    (reached,) = claim(text, r"of seed 3, Baseline \[HER\] has reached (\d)e5 and HiER and HiER\+ have not started")
    assert f"Baseline [HER] seed 3 ({int(reached) * 100_000:,} steps)" in block(README, "results")
    grid = os.path.join(ROOT, "benchmarks", "results", "table3")
    assert [c for c in ("hier_her", "hierplus_her") if os.path.exists(os.path.join(
        grid, f"sac_hier__PandaPickAndPlace-v3__{c}__s3"))] == []


def table3_sps():
    return [json.load(open(p))["sps"] for p in glob.glob(os.path.join(ROOT, "benchmarks", "results", "table3", "*",
                                                                      "summary.json"))]


def test_reproducing_timings_are_the_committed_runs():
    """docs/reproducing.md's steps/s and hours of the Table 3 grid: the finished runs' summary.json (sps over each
    run's last start), 5e5 steps a run, 18 runs two at a time."""
    sps = table3_sps()
    assert len(sps) >= 10
    text = normalised(open(os.path.join(ROOT, "docs", "reproducing.md"), encoding="utf-8").read())
    low, high = round(min(sps)), round(max(sps))
    hours = [5e5 / s / 3600 for s in (max(sps), min(sps))]
    grid = 18 * sum(5e5 / s for s in sps) / len(sps) / 2 / 3600  # 18 runs of the mean time, two at a time
    assert f"At {low}-{high} steps/s per run" in text
    assert f"a run takes {hours[0]:.1f}-{hours[1]:.1f} hours, the grid about {round(grid, -1):.0f}" in text
    # our first grids (benchmarks/results/runs), one run at a time: each run's budget at its speed
    first = {}
    for grid in ("slide", "push"):
        for path in glob.glob(os.path.join(ROOT, "benchmarks", "results", "runs", grid, "*", "summary.json")):
            steps = json.load(open(os.path.join(os.path.dirname(path), "args.json")))["total_timesteps"]
            first.setdefault(grid, []).append((json.load(open(path))["sps"], steps))
    sps = [s for runs in first.values() for s, _ in runs]
    hours = {grid: round(sum(steps / s for s, steps in runs) / 3600) for grid, runs in first.items()}
    assert f"At {round(min(sps))}-{round(max(sps))} steps/s per run (their summary.json" in text
    assert f"the Slide grid takes about {hours['slide']} hours of this machine and the Push grid about " \
           f"{hours['push']};" in text


SPEED = os.path.join(ROOT, "docs", "speed.md")
PROGRAMS = {"`sac_hier.py`": "sac", "`sac_hier.py --bf16`": "sac-bf16", "`td3_hier.py`": "td3",
            "`ddpg_hier.py`": "ddpg", "SB3 SAC + HerReplayBuffer": "sb3", "the authors' code": "authors"}


def test_speed_table_is_its_json():
    """docs/speed.md's table for the AMD EPYC: each cell is throughput_epyc.json's median steps/s (share of the floor,
    ratio to SB3), the floor row its floor; and the sentence under it its ratios (from the medians: 89.46 / 79.54 =
    1.1247 in a grid is 1.12x, where the table's rounded 89.5 / 79.5 would give 1.13x)."""
    result = json.load(open(os.path.join(ROOT, "benchmarks", "results", "throughput_epyc.json")))
    text = open(SPEED, encoding="utf-8").read()
    section = text[text.index("### This machine: a 2-vCPU AMD EPYC") :]
    assert "--out benchmarks/results/throughput_epyc.json" in normalised(section[: section.index("| program |")])
    rows = tables(section[: section.index("\n\n", section.index("| program |"))])
    modes = {"all-cores": "all-cores, steps/s", "two-runs": "two-runs, total steps/s"}
    for r in rows:
        for mode, column in modes.items():
            if r["program"] == "floor":
                floor = result["floor"][mode]
                expected = (f"{floor['steps_per_s']:.1f} (GEMMs {floor['gemm_ms_per_step']:.1f} ms + env "
                            f"{floor['env_ms_per_step']:.2f} ms a step")
                assert r[column].startswith(expected), (r[column], expected)
                continue
            name = PROGRAMS[r["program"]]
            share, vs_sb3 = result["share_of_floor"][mode][name], result["vs_sb3"][mode][name]
            parts = [f"{share:.0%}" if share is not None else "-"] + ([f"{vs_sb3:.2f}x"] if name != "sb3" else [])
            expected = f"{result['steps_per_s'][mode][name]['median']:.1f} ({', '.join(parts)})"
            assert r[column] == expected, (r["program"], mode, r[column], expected)
    assert len(rows) == len(PROGRAMS) + 1
    median = {m: {n: v["median"] for n, v in by.items()} for m, by in result["steps_per_s"].items()}
    vs_authors = [median[m]["sac"] / median[m]["authors"] for m in modes]
    vs_sb3 = [result["vs_sb3"][m]["sac"] for m in modes]
    shares = [result["share_of_floor"][m]["sac"] for m in modes]
    assert (f"Ours runs {vs_authors[0]:.2f}x the authors' code on all cores and {vs_authors[1]:.2f}x in a grid, and "
            f"{vs_sb3[0]:.2f}x / {vs_sb3[1]:.2f}x SB3") in normalised(section)
    assert f"ours is at {shares[0]:.0%} and {shares[1]:.0%}" in normalised(section)
    bf16 = [median[m]["sac-bf16"] / median[m]["sac"] for m in modes]
    assert f"runs {bf16[0]:.2f}x (one run) and {bf16[1]:.2f}x (grid) the fp32" in normalised(section)


def test_fidelity_names_the_authors_runs_that_reached_5e5():
    """The side by side's prose names the authors' PandaSlide-v3 runs of each config that reached 5e5 steps (their
    committed eval.csv), as the block scores them; the old "2 runs each of the authors' code to 5e5" is gone."""
    text = open(FIDELITY, encoding="utf-8").read()
    start, end = text.index("## Side by side with the authors' code"), text.index("<!-- side-by-side:start")
    section = normalised(text[start:end])
    assert "2 runs each of the authors' code to 5e5" not in section
    for slug, config in (("hier_her", "HiER [HER]"), ("baseline_her", "Baseline [HER]")):
        reached = []
        for path in sorted(glob.glob(os.path.join(ROOT, "benchmarks", "results", "authors",
                                                  f"authors_PandaSlide-v3_{slug}_r*", "eval.csv"))):
            if open(path).read().split()[-1].split(",")[0] == "500000":
                reached.append(re.search(r"_(r\d+)$", os.path.dirname(path)).group(1))
        assert f"{config}: {listed(reached)} reached 5e5" in section, (config, reached)


def listed(names):
    """'none', 'r1', 'r1 and r3', 'r1, r3 and r4'."""
    if len(names) < 2:
        return names[0] if names else "none"
    return ", ".join(names[:-1]) + " and " + names[-1]


def test_method_quotes_only_numbers_of_the_equations():
    """docs/method.md's figures come from a run that is not committed: the page quotes Eq. 2's lambda at the first log
    point of that run's budget (30,000 steps, z_sat 0.8, -50 to -10 on Panda), computed here by buffers.py, and no
    number read off the run."""
    sys.path.insert(0, ROOT)
    from buffers import HighlightBuffer

    text = normalised(open(os.path.join(ROOT, "docs", "method.md"), encoding="utf-8").read())
    assert "--total-timesteps 30000" in text and "log points every 1,000 steps" in text
    lam = HighlightBuffer(1, 1, 1, total_timesteps=30_000, lambda_start=-50, lambda_end=-10).update_lambda(1000)
    assert f"-50 + 40 x 1,000 / 24,000 = {lam:.1f} at step 1,000" in text
    assert f"-10 from step {int(0.8 * 30_000):,} (0.8 of the budget)" in text
    read_off_the_run = ["In this run", "88 %", "0.53", "2,504", "0.19", "0.39", "mean 0.27", "0.25 (step 1,000)"]
    assert [n for n in read_off_the_run if n in text] == []


def test_checkpoints_lists_the_flags_a_resume_may_change():
    """docs/checkpoints.md names the flags --resume lets change: exactly the scripts' MAY_CHANGE_ON_RESUME (less
    --resume and --eval-only, which make the resume)."""
    from conftest import load_agent

    text = normalised(open(os.path.join(ROOT, "docs", "checkpoints.md"), encoding="utf-8").read())
    listed_flags = text[text.index("Flags given with `--resume` may change only") :].split("); a flag that differs")[0]
    named = set(re.findall(r"`--([a-z-]+)`", listed_flags)) - {"resume"}
    allowed = {f.replace("_", "-") for f in load_agent("sac_hier.py").MAY_CHANGE_ON_RESUME} - {"resume", "eval-only"}
    assert named == allowed


def test_testing_names_the_tests_ci_skips_and_how_to_run_them():
    """docs/testing.md's "What CI does not run": each test it names is in its file, each `-k` it gives selects that
    test, and each named test's skip reason points at the page."""
    text = open(os.path.join(ROOT, "docs", "testing.md"), encoding="utf-8").read()
    section = normalised(text[text.index("## What CI does not run") :])
    named = re.findall(r"`(tests/\w+\.py)(?:::(\w+))?`", section)
    assert {f for f, _ in named} >= {"tests/test_ray.py", "tests/test_report.py", "tests/test_policy_gif.py"}
    for file, test in named:
        code = open(os.path.join(ROOT, file), encoding="utf-8").read()
        assert "skip" in code, file
        if test:
            assert f"def {test}(" in code, (file, test)
    for file, expression in re.findall(r"pytest -q (tests/\w+\.py) -k (\w+)", section):
        selected = [t for f, t in named if f == file and expression in t]
        assert len(selected) == 1, (file, expression)
        code = open(os.path.join(ROOT, file), encoding="utf-8").read()
        at = code.index(f"def {selected[0]}(")
        body = code[code.rfind("\n\n\n", 0, at) : code.find("\n\n\n", at)]  # its decorators and its body
        assert "docs/testing.md" in body, (file, selected[0])
