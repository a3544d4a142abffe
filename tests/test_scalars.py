"""benchmarks/scalars.py: the learning scalars at each evaluation, read from TensorBoard events; run.py's patch.diff."""
import json
import os
import subprocess
import sys

import pandas as pd
from torch.utils.tensorboard import SummaryWriter

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "benchmarks"))
import run  # noqa: E402
import scalars  # noqa: E402

EVAL = "global_step,success_rate,mean_return,mean_length\n1000,0.0,-50.0,50.0\n2000,0.5,-30.0,40.0\n"


def test_ours_reads_each_evaluation_step_and_a_window_of_ten_training_episodes(tmp_path):
    (tmp_path / "eval.csv").write_text(EVAL)
    w = SummaryWriter(str(tmp_path))
    for step in (500, 1000, 1500, 2000):
        w.add_scalar("hier/lambda", -step / 100, step)
        w.add_scalar("hier/buffer_size", step * 2, step)
        w.add_scalar("losses/log_pi", -1.0, step)
    successes = [1.0] * 5 + [0.0] * 10 + [1.0] * 2  # episodes ending at steps 50, 100, ...: 17 by 850
    for i, s in enumerate(successes):
        w.add_scalar("charts/success_rate", s, 50 * (i + 1))
    w.close()
    rows = scalars.ours(str(tmp_path))
    assert rows.global_step.tolist() == [1000, 2000]
    assert rows["lambda"].tolist() == [-10.0, -20.0] and rows.hier_buffer_size.tolist() == [2000, 4000]
    assert rows.log_pi_mean.tolist() == [-1.0, -1.0] and rows.q_mean.isna().all()
    assert rows.train_success_rate.tolist() == [0.2, 0.2]  # the last 10 episodes: eight failures, two successes


def test_a_resumed_run_is_read_as_tensorboard_reads_it(tmp_path):
    """A resume's writer purges the steps from its checkpoint on: the crashed start's later points go, also those the
    resumed run does not log again (it may log less often: --log-freq may change on --resume)."""
    first = SummaryWriter(str(tmp_path))
    for step in range(10, 101, 10):
        first.add_scalar("hier/lambda", -step, step)
    first.close()
    resumed = SummaryWriter(str(tmp_path), purge_step=61)  # its file's name (time, counter) sorts after the first's
    for step in (80, 100):
        resumed.add_scalar("hier/lambda", step, step)
    resumed.close()
    assert scalars.scalar_events(str(tmp_path))["hier/lambda"] == [(s, -s) for s in range(10, 61, 10)] + [(80, 80),
                                                                                                      (100, 100)]
    (tmp_path / "eval.csv").write_text("global_step,success_rate,mean_return,mean_length\n60,0,-50,50\n70,0,-50,50\n"
                                       "80,0,-50,50\n")
    assert scalars.ours(str(tmp_path))["lambda"].tolist()[:1] == [-60.0]
    assert scalars.ours(str(tmp_path))["lambda"].isna().tolist() == [False, True, False]  # 70: purged, not logged again


def test_authors_read_at_their_t_one_step_before(tmp_path):
    (tmp_path / "eval.csv").write_text(EVAL)
    starts = [str(tmp_path / "logs" / str(i)) for i in (0, 1)]  # a resumed run logs each start to its own folder
    for start, t in zip(starts, (999, 1999)):
        w = SummaryWriter(os.path.join(start, "runs", "a"))
        w.add_scalar("hier/buffer_size", t, t)
        w.add_scalar("rollout/success_rate", (t + 1) / 2000, t)
        w.add_scalar("hier/buffer_size", -1, 1000)  # not an evaluation's t
        w.close()
    rows = scalars.authors(starts, str(tmp_path))
    assert rows.hier_buffer_size.tolist() == [999, 1999]
    assert rows.train_success_rate.tolist() == [0.5, 1.0] and rows.log_pi_mean.isna().all()
    assert scalars.authors(starts[:1], str(tmp_path)).hier_buffer_size.isna().tolist() == [False, True]
    scalars.main([str(tmp_path), "--authors", *starts])
    assert pd.read_csv(tmp_path / "scalars.csv").hier_buffer_size.tolist() == [999, 1999]


def test_a_modified_checkout_leaves_its_diff_beside_config_json(tmp_path):
    code = tmp_path / "code"
    code.mkdir()
    (code / "sac_hier.py").write_text("x = 1\n")
    git = ["git", "-c", "user.name=t", "-c", "user.email=t@t"]
    for cmd in (["init", "-q"], ["add", "."], ["commit", "-qm", "c"]):
        subprocess.run(git + cmd, cwd=code, check=True)
    argv = ["--env-ids", "PandaPush-v3", "--configs", "Baseline", "--seeds", "1", "--results", str(tmp_path / "r"),
            "--script-dir", str(code)]
    (r,) = run.grid_from_args(run.parse_args(argv)[1])
    run.write_config(r, here=False)
    assert "patch" not in json.load(open(os.path.join(r.run_dir, "config.json")))
    (code / "sac_hier.py").write_text("x = 2\n")
    run.write_config(r, here=False)
    cfg = json.load(open(os.path.join(r.run_dir, "config.json")))
    assert cfg["patch"] == "patch.diff" and cfg["commits"][-1].endswith(" (modified)")
    assert "+x = 2" in open(os.path.join(r.run_dir, "patch.diff")).read()
