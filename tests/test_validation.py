"""Bad input exits non-zero with a message naming the flag, before any training starts (no run folder).
The cases are the rows of the table of checks in docs/input-checks.md, so the table and the scripts cannot drift apart.
Rows that Args checks (tyro's types and choices, Args.__post_init__) are tested in-process; the others (the
env, the components) run the script."""
import importlib.util
import os
import re
import shlex

import pytest
import tyro
from conftest import ROOT, load_agent, run_script


def readme_rows():
    text = open(os.path.join(ROOT, "docs", "input-checks.md")).read()
    block = text.split("<!-- checks:start -->")[1].split("<!-- checks:end -->")[0]
    rows = []
    for line in block.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 3 and cells[1].startswith("`") and "--resume" not in cells[1]:
            rows.append((shlex.split(cells[1].strip("`")), re.findall(r"`([^`]*)`", cells[2])[0]))
    return rows


ROWS = readme_rows()
IDS = [" ".join(r[0]) for r in ROWS]
AGENT_ROWS = {"sac_hier.py": [(["--alpha", "-1"], "--alpha must be >= 0")],
              "td3_hier.py": [(["--policy-frequency", "0"], "--policy-frequency must be >= 1"),
                              (["--noise-clip", "-1"], "--noise-clip must be >= 0")],
              "ddpg_hier.py": [(["--exploration-noise", "-1"], "--exploration-noise must be >= 0")]}
OPTIONAL = {"--capture-video": "moviepy", "--track": "wandb"}


def normalise(text):
    """tyro draws its messages in a box and wraps them: compare without the box and the line breaks."""
    return " ".join(re.sub(r"[│╭╮╰╯─]", " ", text).split())


def args_error(agent, argv, capsys):
    """The message with which parsing argv into the script's Args exits, or None when Args accepts it."""
    try:
        tyro.cli(load_agent(agent).Args, args=argv)
    except SystemExit as e:
        return normalise(f"{e.code if isinstance(e.code, str) else ''} {capsys.readouterr().err}")
    return None


def skip_if_installed(argv):
    for flag, module in OPTIONAL.items():
        if flag in argv and importlib.util.find_spec(module) is not None:
            pytest.skip(f"{module} is installed here")


def test_readme_table_is_complete():
    assert len(ROWS) >= 30


@pytest.mark.parametrize("argv,message", ROWS, ids=IDS)
def test_args_refuse_bad_input(agent, argv, message, capsys):
    skip_if_installed(argv)
    err = args_error(agent, argv, capsys)
    if err is None:
        pytest.skip("checked once the env and the components are built: test_script_refuses_bad_input")
    assert normalise(message) in err


def test_agent_flags(agent, capsys):
    for argv, message in AGENT_ROWS[agent]:
        assert normalise(message) in (args_error(agent, argv, capsys) or "")


def test_eval_only_needs_resume(agent, capsys):
    err = args_error(agent, ["--eval-only", "--eval-episodes", "3"], capsys)
    assert normalise("error: --eval-only needs --resume <checkpoint.pt>") in (err or "")


@pytest.mark.slow
@pytest.mark.parametrize("argv,message", ROWS, ids=IDS)
def test_script_refuses_bad_input(agent, argv, message, tmp_path, capsys):
    skip_if_installed(argv)
    if args_error(agent, argv, capsys) is not None:
        pytest.skip("Args refuses it: test_args_refuse_bad_input")
    proc, run_dir = run_script(agent, argv, tmp_path, timeout=120)
    assert proc.returncode != 0
    assert normalise(message) in normalise(proc.stderr), proc.stderr[-2000:]
    assert not os.path.exists(os.path.join(run_dir, "eval.csv"))  # nothing was trained
