"""What a new user meets first: CI runs the README's own setup and test commands, an optional dependency that is
missing ends in a one-line error naming its pip install, and --help gives each default once."""
import os
import re
import subprocess
import sys

import pytest
import tyro
from conftest import AGENTS, ROOT, load_agent

README = open(os.path.join(ROOT, "README.md"), encoding="utf-8").read()
CI = open(os.path.join(ROOT, ".ci", "run"), encoding="utf-8").read()


def commands(text):
    """The command lines of a shell text (a README's bash blocks, .ci/run): comments and blank lines dropped."""
    return [line.split(" #")[0].strip() for line in text.splitlines() if line.strip() and not line.startswith("#")]


def bash_blocks(text):
    return re.findall(r"^```bash\n(.*?)^```", text, flags=re.S | re.M)


def pip_install(line):
    """The requirement files of a `[python -m] pip install [-q] -r A -r B` line, in order; None for another line."""
    words = line.split()
    words = words[2:] if words[:2] == ["python", "-m"] else words
    if words[:2] != ["pip", "install"]:
        return None
    rest = [w for w in words[2:] if w != "-q"]  # -q only quiets pip
    if rest[::2] != ["-r"] * (len(rest) // 2) or len(rest) % 2:
        return None
    return rest[1::2]


def test_ci_installs_what_the_readme_setup_installs_then_runs_the_readme_test_command():
    setup = commands(bash_blocks(README.split("## Set up and run")[1])[0])
    readme_pip = [pip_install(c) for c in setup if c.startswith("pip ")]
    assert len(readme_pip) == 1 and readme_pip[0], f"one setup command, of requirement files: {setup}"
    ci = commands(CI)
    ci_pip = [c for c in ci if "pip" in c.split()]
    assert [pip_install(c) for c in ci_pip] == readme_pip, f".ci/run installs {ci_pip}, the README {setup}"
    tests = [c for c in ci if c.startswith("python -m pytest")]
    assert len(tests) == 1 and ci[-1] == tests[0]  # the suite is the last step, after the install (and lint)
    assert ci.index(ci_pip[0]) < ci.index(tests[0])
    readme_tests = {c for b in bash_blocks(README.split("## Run the tests")[1])[:1] for c in commands(b)}
    assert tests[0] in readme_tests
    for path in readme_pip[0]:  # the files the README names are the repository's
        assert os.path.exists(os.path.join(ROOT, path)), path


def test_the_pip_install_parser():
    assert pip_install("python -m pip install -q -r a.txt -r b/c.txt") == ["a.txt", "b/c.txt"]
    assert pip_install("pip install -r a.txt") == ["a.txt"]
    assert pip_install("pip install -r") is None and pip_install("python -m pytest -q tests") is None


def test_policy_gif_without_moviepy_is_a_one_line_error(tmp_path):
    """moviepy missing (blocked here, installed or not): the message names the pip install, no traceback."""
    code = ("import runpy, sys; sys.modules['moviepy'] = None; "  # None in sys.modules: its import fails
            f"sys.argv = ['policy_gif.py', {str(tmp_path / 'checkpoint.pt')!r}]; "
            f"runpy.run_path({os.path.join(ROOT, 'docs', 'policy_gif.py')!r}, run_name='__main__')")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert proc.returncode == 1
    assert proc.stderr == "error: docs/policy_gif.py needs moviepy 2 (pip install 'moviepy>=2')\n", proc.stderr


def help_entries(text):
    """{flag: its help text on one line} of a tyro --help (boxed flags and docs; a long name on a line of its own)."""
    entries, flag = {}, None
    for line in text.splitlines():
        line = re.sub(r"[│╭╮╰╯─|]", " ", line).strip()  # the box, drawn in Unicode or ASCII
        start = re.match(r"(-h, )?--([a-z][a-z0-9-]*)", line)
        if start:
            flag = start.group(2)
            entries[flag] = line
        elif flag and line and not re.fullmatch(r"[+\-\s]*(options|[a-z ]+ options)?[+\-\s]*", line):
            entries[flag] += " " + line
        else:
            flag = None
    return entries


@pytest.mark.parametrize("agent", AGENTS)
def test_help_gives_each_default_once(agent, capsys, monkeypatch):
    """tyro writes `(default: X)` after each flag's doc; a doc of its own that names a default would repeat or
    contradict it. Where a default follows from the env (None in Args), the doc says what None means, once."""
    monkeypatch.setenv("COLUMNS", "200")
    module = load_agent(agent)
    with pytest.raises(SystemExit):
        tyro.cli(module.Args, args=["--help"])
    entries = help_entries(capsys.readouterr().out)
    fields = module.Args.__dataclass_fields__
    assert set(entries) == {"help"} | {name.replace("_", "-") for name in fields}
    assert {f: doc for f, doc in entries.items() if f != "help" and doc.count("default") != 1} == {}
    derived = [n for n, f in fields.items() if f.default is None and n not in ("wandb_entity", "resume", "stop_at")]
    assert len(derived) >= 8  # gamma, the lambda and ama bounds, xi mode, ISE delta, the run name
    assert [n for n in derived if "(None: " not in entries[n.replace("_", "-")]] == []
