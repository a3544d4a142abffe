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


# tyro's own refusals (a choice, a type, an unknown flag) exit with 2; the scripts' checks print `error: ...` and exit
# with 1 (docs/input-checks.md)
TYRO = ("invalid choice", "Unrecognized options", "Error parsing")


def promised_code(message):
    return 2 if message.startswith(TYRO) else 1


def exit_code(e):
    """The process exit status of a SystemExit: sys.exit("text") exits 1."""
    return 1 if isinstance(e.code, str) else e.code


def args_refusal(agent, argv, capsys):
    """(exit status, text) with which parsing argv into the script's Args exits, or None when Args accepts it: the
    scripts' own message (sys.exit's text), or what tyro printed on stderr."""
    try:
        tyro.cli(load_agent(agent).Args, args=argv)
    except SystemExit as e:
        return exit_code(e), e.code if isinstance(e.code, str) else capsys.readouterr().err
    return None


def args_error(agent, argv, capsys):
    """The message with which parsing argv into the script's Args exits, or None when Args accepts it."""
    refusal = args_refusal(agent, argv, capsys)
    return refusal and normalise(refusal[1])


def error_lines(text):
    """The `error: ...` lines of the scripts' own refusals."""
    return [normalise(line) for line in text.splitlines() if line.startswith("error: ")]


def skip_if_installed(argv):
    for flag, module in OPTIONAL.items():
        if flag in argv and importlib.util.find_spec(module) is not None:
            pytest.skip(f"{module} is installed here")


def test_readme_table_is_complete():
    assert len(ROWS) >= 30


@pytest.mark.parametrize("argv,message", ROWS, ids=IDS)
def test_args_refuse_bad_input(agent, argv, message, capsys):
    skip_if_installed(argv)
    refusal = args_refusal(agent, argv, capsys)
    if refusal is None:
        pytest.skip("checked once the env and the components are built: test_script_refuses_bad_input")
    code, text = refusal
    assert code == promised_code(message), refusal
    if code == 1:
        assert any(normalise(message) in line for line in error_lines(text)), text
    else:
        assert normalise(message) in normalise(text)


def test_agent_flags(agent, capsys):
    for argv, message in AGENT_ROWS[agent]:
        code, text = args_refusal(agent, argv, capsys)
        assert code == 1 and any(normalise(message) in line for line in error_lines(text)), text


def test_eval_only_needs_resume(agent, capsys):
    code, text = args_refusal(agent, ["--eval-only", "--eval-episodes", "3"], capsys)
    assert code == 1 and "error: --eval-only needs --resume <checkpoint.pt>" in text


@pytest.mark.slow
@pytest.mark.parametrize("argv,message", ROWS, ids=IDS)
def test_script_refuses_bad_input(agent, argv, message, tmp_path, capsys):
    skip_if_installed(argv)
    if args_error(agent, argv, capsys) is not None:
        pytest.skip("Args refuses it: test_args_refuse_bad_input")
    proc, run_dir = run_script(agent, argv, tmp_path, timeout=120)
    assert proc.returncode == 1, proc.stderr[-2000:]  # the env's and the components' checks are the script's own
    assert any(normalise(message) in line for line in error_lines(proc.stderr)), proc.stderr[-2000:]
    assert not os.path.exists(os.path.join(run_dir, "eval.csv"))  # nothing was trained
