"""Bad input exits non-zero with a message naming the flag, before any training starts (no run folder).
The cases are the rows of the README's table of checks, so the table and the scripts cannot drift apart."""
import importlib.util
import os
import re
import shlex

import pytest

from conftest import ROOT, run_script


def readme_rows():
    text = open(os.path.join(ROOT, "README.md")).read()
    block = text.split("<!-- checks:start -->")[1].split("<!-- checks:end -->")[0]
    rows = []
    for line in block.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 3 and cells[1].startswith("`") and "--resume" not in cells[1]:
            rows.append((shlex.split(cells[1].strip("`")), re.findall(r"`([^`]*)`", cells[2])[0]))
    return rows


ROWS = readme_rows()
AGENT_ROWS = {"sac_hier.py": [(["--alpha", "-1"], "--alpha must be >= 0")],
              "td3_hier.py": [(["--policy-frequency", "0"], "--policy-frequency must be >= 1"),
                              (["--noise-clip", "-1"], "--noise-clip must be >= 0")],
              "ddpg_hier.py": [(["--exploration-noise", "-1"], "--exploration-noise must be >= 0")]}


def test_readme_table_is_complete():
    assert len(ROWS) >= 30


def normalise(text):
    """tyro draws its messages in a box and wraps them: compare without the box and the line breaks."""
    return " ".join(re.sub(r"[│╭╮╰╯─]", " ", text).split())


def check_refused(agent, argv, message, tmp_path):
    proc, run_dir = run_script(agent, argv, tmp_path, timeout=120)
    assert proc.returncode != 0
    assert normalise(message) in normalise(proc.stderr), proc.stderr[-2000:]
    assert not os.path.exists(os.path.join(run_dir, "eval.csv"))  # nothing was trained


@pytest.mark.parametrize("argv,message", ROWS, ids=[" ".join(r[0]) for r in ROWS])
def test_bad_input_names_the_flag(agent, argv, message, tmp_path):
    optional = {"--capture-video": "moviepy", "--track": "wandb"}
    for flag, module in optional.items():
        if flag in argv and importlib.util.find_spec(module) is not None:
            pytest.skip(f"{module} is installed here")
    check_refused(agent, argv, message, tmp_path)


def test_agent_flags(agent, tmp_path):
    for argv, message in AGENT_ROWS[agent]:
        check_refused(agent, argv, message, tmp_path)
