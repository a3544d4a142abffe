"""--threads 0 (the default): the agents take the cores that other processes leave idle, read from /proc/stat at the
start and at every update phase; --threads N forces N. The rule is the same function in the three files."""
import io
import os
import re
import subprocess
import sys
import types

import pytest
from conftest import AGENTS, ROOT, TINY, load_agent

CORES = [0, 1, 2, 3]


def proc_stat(busy_per_core):
    """A /proc/stat whose cores 0-3 have the given busy seconds (user) and 1000 s idle, at 100 ticks per second."""
    rows = [f"cpu{c} {int(100 * b)} 0 0 100000 7 0 0 0 55 0" for c, b in enumerate(busy_per_core)]
    total = sum(int(100 * b) for b in busy_per_core)
    return "\n".join([f"cpu  {total} 0 0 400000 28 0 0 0 220 0", *rows, "intr 1 2 3", "procs_running 2"]) + "\n"


@pytest.fixture
def machine(monkeypatch):
    """A 4-core machine whose /proc/stat, wall clock and process CPU time the test sets."""
    state = {"stat": proc_stat([0, 0, 0, 0]), "wall": 0.0, "ours": 0.0}

    def fake_open(path, *args, **kwargs):
        assert path == "/proc/stat"
        return io.StringIO(state["stat"])

    def use(module):
        monkeypatch.setattr(module.os, "sched_getaffinity", lambda pid: set(CORES))
        monkeypatch.setattr(module, "open", fake_open, raising=False)
        clock = types.SimpleNamespace(monotonic=lambda: state["wall"], process_time=lambda: state["ours"])
        monkeypatch.setattr(module, "time", clock)
        return state

    return use


@pytest.mark.parametrize("agent", AGENTS)
def test_idle_cores_leaves_out_the_cores_other_processes_kept_busy(agent, machine):
    module = load_agent(agent)
    state = machine(module)
    threads, reading = module.idle_cores()
    assert threads == 4  # no reading yet: all the cores
    # 10 s later: our process used 20 s of CPU (2 cores) and the machine was busy 30 s: one core by another process
    state.update(stat=proc_stat([10, 10, 10, 0]), wall=10.0, ours=20.0)
    threads, reading = module.idle_cores(reading)
    assert threads == 3
    # 10 s more: two other processes (20 s) beside our one core (10 s)
    state.update(stat=proc_stat([20, 20, 10, 10]), wall=20.0, ours=30.0)
    threads, reading = module.idle_cores(reading)
    assert threads == 2
    # the others kept all four cores busy while we waited: still one thread
    state.update(stat=proc_stat([30, 30, 20, 20]), wall=30.0, ours=30.0)
    threads, reading = module.idle_cores(reading)
    assert threads == 1
    # background noise, 0.4 of a core, rounds away
    state.update(stat=proc_stat([31, 31, 21, 21]), wall=40.0, ours=30.0)
    assert module.idle_cores(reading)[0] == 4


@pytest.mark.parametrize("agent", AGENTS)
def test_idle_cores_counts_only_the_cores_this_process_may_use(agent, machine):
    module = load_agent(agent)
    state = machine(module)
    module.os.sched_getaffinity = lambda pid: {2, 3}  # the fixture's patch is undone after the test
    threads, reading = module.idle_cores()
    assert threads == 2
    state.update(stat=proc_stat([10, 10, 0, 0]), wall=10.0)  # others busy on cores 0 and 1 only
    assert module.idle_cores(reading)[0] == 2


@pytest.mark.parametrize("agent", AGENTS)
def test_idle_cores_without_proc_stat_takes_all_the_cores(agent, monkeypatch):
    module = load_agent(agent)

    def no_proc(path, *args, **kwargs):
        raise FileNotFoundError(path)

    monkeypatch.setattr(module, "open", no_proc, raising=False)
    assert module.idle_cores() == (len(os.sched_getaffinity(0)), None)
    assert module.idle_cores(None)[1] is None


def test_the_rule_is_the_same_function_in_the_three_files():
    sources = []
    for agent in AGENTS:
        text = open(os.path.join(ROOT, agent)).read()
        sources.append(re.search(r"\ndef idle_cores\(.*?\n\n\n", text, re.S).group(0))
        assert text.count("idle_cores(") == 3  # the definition, the start, each update phase
    assert len(set(sources)) == 1


@pytest.mark.slow
@pytest.mark.parametrize("agent", AGENTS)
def test_threads_flag_forces_the_count_and_the_default_logs_its_choice(agent, tmp_path):
    def logged_threads(*flags):
        cmd = [sys.executable, os.path.join(ROOT, agent), "--env-id", "PandaReach-v3", *TINY, "--log-freq", "50",
               "--runs-dir", str(tmp_path), *flags]
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=tmp_path)
        assert out.returncode == 0, out.stderr[-2000:]
        return [int(n) for n in re.findall(r"charts/threads=(\d+)", out.stdout)]

    forced = logged_threads("--threads", "3", "--run-name", "forced")
    assert forced and set(forced) == {3}  # more threads than this machine's cores, if asked: N is N
    default = logged_threads("--run-name", "default")
    assert default and all(1 <= n <= len(os.sched_getaffinity(0)) for n in default)
