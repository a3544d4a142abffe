"""benchmarks/throughput.py: how it reads each program's progress, its flags, and the floor's parts."""

import os
import sys

import pytest

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "benchmarks"))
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
    with pytest.raises(SystemExit):
        throughput.main(["--programs", "authors", "--out", os.devnull])
    assert "--authors-config" in capsys.readouterr().err


def test_machine_names_the_cpu_its_vector_flags_and_blas():
    m = throughput.machine()
    assert m["cores"] == len(os.sched_getaffinity(0))
    assert set(m["flags"]) == {"avx2", "avx512f", "avx512_bf16", "amx_tile"}
    assert m["torch"] and m["cpu_capability"] and "OMP_NUM_THREADS" in m["env"]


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
