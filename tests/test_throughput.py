"""benchmarks/throughput.py: how it reads each program's progress, its flags, and the floor's parts."""

import dataclasses
import os
import sys

import pytest
import torch
from conftest import load_agent, load_benchmark

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "benchmarks"))
import run  # noqa: E402
import throughput  # noqa: E402


def tqdm_line(t, seconds):
    return f"Training:   0%|          | {t}/500000 [{seconds // 60:02d}:{seconds % 60:02d}<2:10:00, 60.00it/s]"


def test_authors_rate_is_steps_over_elapsed_seconds_after_learning_starts():
    random_phase = [tqdm_line(t, t // 100) for t in range(0, 1251, 50)]  # 100 steps/s while acting at random
    learning = [tqdm_line(1251 + 50 * i, 13 + i) for i in range(16)]  # 50 steps/s once learning has started
    out = "\r".join(random_phase + learning).replace("\r", "\n")
    assert throughput.windows("authors", out, steps=1000) == [750 / 15]
    assert throughput.windows("authors", out, steps=2000) == []  # the bar stopped 1,000 steps short


def test_authors_rate_reads_hours():
    out = "\n".join([tqdm_line(1300, 20), "Training:   1%|          | 4300/500000 [1:00:20<2:10:00, 60.00it/s]"])
    assert throughput.windows("authors", out, steps=3300) == [3000 / 3600]


def test_our_windows_leave_out_the_first_window_of_learning():
    out = "\n".join(f"global_step={s} episodes=1 charts/SPS={v}" for s, v in [(1000, 900), (1250, 60), (1500, 50)])
    assert throughput.windows("sac", out, steps=500) == [50]


def test_authors_command_runs_their_main_from_the_config_folder():
    cmd = throughput.command("authors", 750, 1, "unused", authors=("venv/bin/python", "code/slide_hierplus.yaml"))
    assert cmd == ["venv/bin/python", "main.py", "--config", "slide_hierplus.yaml", "--hwid", "0"]
    ours = throughput.command("sac", 750, 2, "runs")
    assert ours[0] == sys.executable and ours[ours.index("--threads") + 1] == "2"


def test_authors_program_needs_its_config(capsys):
    with pytest.raises(SystemExit) as exited:
        throughput.main(["--programs", "authors", "--out", os.devnull])
    assert exited.value.code == 2
    assert "error: --programs authors needs --authors-config, an existing file (got None)" in capsys.readouterr().err


CPUINFO = """processor\t: 0
vendor_id\t: AuthenticAMD
model name\t: AMD EPYC 9B14
cpu MHz\t\t: 2599.998
flags\t\t: fpu sse2 avx2 avx512f avx512_bf16
power management:

processor\t: 1
model name\t: another CPU
flags\t\t: amx_tile
"""


def test_cpu_info_reads_the_first_processor(tmp_path):
    (tmp_path / "cpuinfo").write_text(CPUINFO)
    info = run.cpu_info(str(tmp_path / "cpuinfo"))
    assert (info["model name"], info["cpu MHz"], info["vendor_id"]) == ("AMD EPYC 9B14", "2599.998", "AuthenticAMD")
    assert info["flags"].split() == ["fpu", "sse2", "avx2", "avx512f", "avx512_bf16"]
    assert run.cpu_info(str(tmp_path / "none")) == {}


def test_machine_names_the_cpu_its_vector_flags_and_blas(tmp_path, monkeypatch):
    """throughput.py's machine() and run.py's config.json read the CPU through run.cpu_info."""
    (tmp_path / "cpuinfo").write_text(CPUINFO)
    read = run.cpu_info
    monkeypatch.setattr(run, "cpu_info", lambda: read(str(tmp_path / "cpuinfo")))
    m = throughput.machine()
    assert (m["cpu"], m["mhz"]) == ("AMD EPYC 9B14", "2599.998")
    assert m["flags"] == {"avx2": True, "avx512f": True, "avx512_bf16": True, "amx_tile": False}
    assert m["cores"] == len(os.sched_getaffinity(0))
    assert m["torch"] == torch.__version__ and m["cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    assert m["blas"] in torch.__config__.show() and m["env"]["OMP_NUM_THREADS"] == os.environ.get("OMP_NUM_THREADS")
    assert run.machine(str(tmp_path / "no-python"))["cpu"] == "AMD EPYC 9B14"
    monkeypatch.setattr(run, "cpu_info", lambda: read(str(tmp_path / "none")))  # not Linux: no model name
    assert throughput.machine()["cpu"] is None and run.machine(str(tmp_path / "no-python"))["cpu"]


def test_sb3_peer_takes_sac_hier_py_hyperparameters():
    """benchmarks/sb3_sac_her.py maps sac_hier.py's Args onto SB3's names: a changed value reaches SB3."""
    sb3 = load_benchmark("sb3_sac_her")
    Args = load_agent("sac_hier.py").Args
    args = dataclasses.replace(Args(), gamma=0.9, policy_lr=3e-4, q_lr=3e-4, buffer_size=5000, batch_size=64, tau=0.01,
                               update_every=20, hidden_dim=64, alpha=0.3, seed=5, her_k=2, her_strategy="future",
                               learning_starts=700)
    h = sb3.hyperparameters(args)
    assert {k: h[k] for k in ("learning_rate", "buffer_size", "batch_size", "learning_starts", "tau", "gamma",
                              "train_freq", "gradient_steps", "ent_coef", "seed")} == {
        "learning_rate": 3e-4, "buffer_size": 5000, "batch_size": 64, "learning_starts": 700, "tau": 0.01,
        "gamma": 0.9, "train_freq": 20, "gradient_steps": 20, "ent_coef": 0.3, "seed": 5}
    assert h["policy_kwargs"] == {"net_arch": {"pi": [64] * 3, "qf": [64] * 3}}
    assert h["replay_buffer_kwargs"] == {"n_sampled_goal": 2, "goal_selection_strategy": "future"}
    assert sb3.hyperparameters(dataclasses.replace(args, autotune=True))["ent_coef"] == "auto"
    with pytest.raises(ValueError, match="one learning rate"):
        sb3.hyperparameters(dataclasses.replace(args, q_lr=1e-3))
    # its default --learning-starts is the step at which throughput.py starts ours learning (and SB3's random
    # actions end, as ours do with --random-steps 1000), not sac_hier.py's 100
    assert sb3.parse_args([]).learning_starts == throughput.LEARNING_STARTS == Args().random_steps == 1000
    ours = throughput.command("sac", 750, 1, "runs")
    assert ours[ours.index("--learning-starts") + 1] == "1000"


@pytest.mark.slow
def test_floor_times_the_matrix_products_of_a_real_update():
    argv, path = list(sys.argv), list(sys.path)
    ops = throughput.op_s_per_step(1, steps=100)  # two update phases of 50 updates, 100 acting passes
    assert (sys.argv, sys.path) == (argv, path)  # the in-process run leaves the interpreter as it was
    assert 0 < ops["gemm"] < 1 and 0 < ops["other"] < 1
    assert 0 < throughput.env_s_per_step(steps=50) < 0.1


def test_sharing_rate_is_steps_over_time_between_the_marks_inside_the_window():
    marks = [(0.5, 1000, 2), (1.0, 1050, 2), (3.0, 1150, 1), (5.0, 1250, 1), (9.0, 1300, 1)]
    assert throughput.rate(marks, 1.0, 5.0) == ((1250 - 1050) / (5.0 - 1.0), 3, [2, 1, 1])
    assert throughput.rate(marks, 5.5, 8.0) == (50 / 2.5, 0, [])  # no mark inside: the bound of one more phase


def test_sharing_runs_the_default_without_a_threads_flag():
    assert "--threads" not in throughput.command("sac", 10, None, "runs")
    assert throughput.SHARING["default"] == ([], {})
    assert throughput.SHARING["threads-1"][0] == ["--threads", "1"]


def test_sharing_table_gives_the_medians_each_round_and_the_target():
    result = {"config": {"settings": {"default": [], "threads-1": []}, "scenarios": {"together": 2}},
              "steps_per_s": {"together": {
                  "default": {"total": 70.0, "rounds": [{"runs": [35.0, 35.0]}, {"runs": [30.0, 40.0]}]},
                  "threads-1": {"total": 80.0, "rounds": [{"runs": [40.0, 40.0]}]}}},
              "targets": {"together": {"default / threads-1": 0.875, "target": 0.9, "met": False}}}
    table = throughput.sharing_table(result).splitlines()
    assert table[0] == "| scenario | `default` | `threads-1` | default / reference (target) |"
    assert table[2] == ("| together (2 run(s)) | 70.0 (35.0 + 35.0; 30.0 + 40.0) | 80.0 (40.0 + 40.0) | "
                        "88% of `threads-1` (>= 90%: not met) |")
