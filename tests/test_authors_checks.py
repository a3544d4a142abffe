"""The pure parts of benchmarks/authors_checks: the maze walk's path, the trajectory comparison's cells and the
distribution of the authors' HER done values."""

import numpy as np

import curriculum
from benchmarks.authors_checks.env_trajectories import cells_to_goal, push, summary, walk
from benchmarks.authors_checks.replay_ours import done_distribution


class GridMaze:
    """A maze whose cells are their own coordinates: xy (x, y) is the cell (row x, column y)."""

    def __init__(self, maze_map):
        self.maze_map = maze_map

    def cell_xy_to_rowcol(self, xy):
        return np.round(np.asarray(xy)).astype(int)

    def cell_rowcol_to_xy(self, rowcol):
        return np.asarray(rowcol, float)


def test_cells_to_goal_follows_the_s_maze_round_its_walls():
    steps = cells_to_goal(GridMaze(curriculum.S_MAZE), np.array([1.0, 5.0]))
    assert steps[(1, 5)] == 0
    assert steps[(1, 1)] == 12  # down column 1, across row 5, up column 3, across row 1
    assert steps[(5, 3)] == 6
    assert (1, 2) not in steps and (3, 4) not in steps  # walls


def test_walk_heads_for_the_neighbouring_cell_nearer_the_goal():
    maze = GridMaze(curriculum.S_MAZE)
    goal = np.array([1.0, 5.0])
    steps = cells_to_goal(maze, goal)
    o = np.r_[1.0, 1.0, 0.0, 0.0, goal]  # at rest in cell (1, 1): the path goes down column 1 first
    a = walk(o, maze, steps, np.zeros(2))
    assert a[0] == 1.0 and a[1] == 0.0  # 2 * ((2, 1) - (1, 1)) clipped to 1
    o = np.r_[1.0, 5.0, 0.0, 0.0, goal]  # in the goal's cell: straight at the goal
    assert np.array_equal(walk(o, maze, steps, np.zeros(2)), [0.0, 0.0])


def test_push_keeps_fetch_fingers_closed_and_clips():
    o = np.zeros(28)
    o[3:6] = [0.5, 0.0, 0.0]  # object far from the gripper, goal at the origin
    a = push(o, 0, slice(0, 3), slice(3, 6), np.zeros(4))
    assert a.shape == (4,) and a[3] == -1.0 and np.all(np.abs(a) <= 1)
    assert a[0] == 1.0  # towards the point behind the object, + x


def test_summary_counts_the_rows_that_differ_and_the_first():
    a = [np.zeros((4, 2)), np.zeros((4, 2))]
    b = [np.zeros((4, 2)), np.zeros((4, 2))]
    b[1][2, 1] = 0.5  # episode 1, row 2 (a step: row 0 is the reset)
    cells = summary(a, b, reset_row=True)
    assert cells[0] == "0.00e+00"  # nothing differs at the reset
    assert cells[1] == "5.00e-01"
    assert cells[3] == "1/8" and cells[4] == "1/2" and cells[5] == "2"
    steps = summary([np.zeros(3)], [np.array([0.0, 0.0, 1.0])], reset_row=False)
    assert steps[5] == "3" and steps[6] == "0 / 1"  # step fields count from step 1


def test_done_distribution_bins_the_goal_distances():
    d = np.array([0.0, 0.003, 0.02, 0.3, 0.8, 1.5, 3.0, 6.0])
    text = done_distribution(d)
    assert text.startswith("min 0.0000") and "max 6.0000" in text
    for label in ("= 0 12.5%", "(0, 0.005] 12.5%", "(0.005, 0.05] 12.5%", "(0.05, 0.45] 12.5%", "(0.45, 1] 12.5%",
                  "(1, 2] 12.5%", "(2, 5] 12.5%", "> 5 12.5%"):
        assert label in text
