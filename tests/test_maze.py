"""The paper's random mazes: shape, blocking, solvability, reproducibility, bad requests."""

import hashlib
from collections import deque

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import qlambda
from qlambda.maze import shortest_path


@pytest.fixture(scope="module")
def paper_mazes():
    return qlambda.generate_mazes(20, size=100, blocked=0.2, seed=0)


def test_the_paper_default_is_twenty_solvable_100x100_mazes(paper_mazes):
    assert len(paper_mazes) == 20
    for m in paper_mazes:
        assert m.grid.shape == (100, 100)
        assert m.grid[0].all() and m.grid[-1].all() and m.grid[:, 0].all() and m.grid[:, -1].all()
        assert m.start == (1, 1) and m.goal == (98, 98), "S and G at opposite inner corners"
        inner = m.grid[1:-1, 1:-1]
        assert inner.mean() == pytest.approx(0.2, abs=0.002), "about 20% of inner fields"
        assert not m.grid[m.start] and not m.grid[m.goal]
        assert m.shortest_path >= 194, "no path can beat the Manhattan distance 97 + 97"
    assert len({m.grid.tobytes() for m in paper_mazes}) == 20, "the mazes differ"


def test_a_maze_is_rebuilt_alone_from_seed_and_index(paper_mazes):
    again = qlambda.generate_maze(7, size=100, blocked=0.2, seed=0)
    assert np.array_equal(again.grid, paper_mazes[7].grid)
    other = qlambda.generate_maze(7, size=100, blocked=0.2, seed=1)
    assert not np.array_equal(other.grid, paper_mazes[7].grid), "the seed matters"


def test_shortest_path_is_a_bfs_distance():
    grid = np.ones((5, 5), dtype=bool)
    grid[1, 1:4] = grid[2, 3] = grid[3, 1:4] = False  # an S-shaped corridor
    assert shortest_path(grid, (1, 1), (3, 1)) == 6
    grid[2, 3] = True
    assert shortest_path(grid, (1, 1), (3, 1)) is None


def _textbook_bfs(grid, start, goal):
    """A cell-by-cell BFS with a queue, as in any textbook: what shortest_path must equal."""
    size = grid.shape[0]
    dist, queue = {start: 0}, deque([start])
    while queue:
        cell = queue.popleft()
        if cell == goal:
            return dist[cell]
        for dr, dc in ((-1, 0), (0, 1), (1, 0), (0, -1)):
            nxt = (cell[0] + dr, cell[1] + dc)
            if 0 <= nxt[0] < size and 0 <= nxt[1] < size and not grid[nxt] and nxt not in dist:
                dist[nxt] = dist[cell] + 1
                queue.append(nxt)
    return None


@settings(max_examples=300, deadline=None)
@given(st.integers(1, 9).flatmap(lambda n: st.tuples(
    st.lists(st.lists(st.booleans(), min_size=n, max_size=n), min_size=n, max_size=n),
    st.tuples(st.integers(0, n - 1), st.integers(0, n - 1)),
    st.tuples(st.integers(0, n - 1), st.integers(0, n - 1)))))
def test_shortest_path_equals_a_textbook_bfs_on_any_grid(case):
    rows, start, goal = case
    grid = np.array(rows, dtype=bool)
    assert shortest_path(grid, start, goal) == _textbook_bfs(grid, start, goal), (
        f"start {start}, goal {goal}, grid\n{grid.astype(int)}")


def test_the_mazes_are_the_ones_drawn_before(paper_mazes):
    # pinned (sha256 of the packed grids): every recorded result depends on the draw, so
    # the order in which inner fields are indexed must never change with the code around it
    digests = [hashlib.sha256(np.packbits(paper_mazes[i].grid).tobytes()).hexdigest()[:16]
               for i in (0, 7, 19)]
    assert digests == ["e96856f28cde2185", "95d788217182dbff", "f80a3c8123390e0d"]
    assert qlambda.generate_maze(3, size=20, blocked=0.3, seed=4).shortest_path == 34


def test_next_state_table_follows_the_paper_moves():
    m = qlambda.generate_maze(0, size=6, blocked=0.0)
    s = m.start_state  # (1, 1): north and west are walls, east and south are free
    north, east, south, west = m.next_state[s]
    assert north == s and west == s, "a move into the wall is not executed"
    assert east == m.state((1, 2)) and south == m.state((2, 1))


def test_custom_start_goal_and_size():
    m = qlambda.generate_maze(0, size=12, blocked=0.1, seed=3, start=(1, 10), goal=(10, 1))
    assert (m.start, m.goal) == ((1, 10), (10, 1))
    assert m.shortest_path >= 18


def test_optimum_counts_goal_reward_and_step_costs():
    m = qlambda.generate_maze(0, size=6, blocked=0.0)
    assert m.shortest_path == 6
    assert m.optimum(window=12, goal_reward=1000.0) == pytest.approx(2 * (1000 - 5))


def test_text_and_image_renderings():
    m = qlambda.generate_maze(0, size=8, blocked=0.2)
    lines = m.to_text().splitlines()
    assert len(lines) == 8 and all(len(line) == 8 for line in lines)
    assert lines[1][1] == "S" and lines[6][6] == "G" and lines[0] == "#" * 8
    img = m.to_rgb(scale=3)
    assert img.shape == (24, 24, 3) and img.dtype == np.uint8


@pytest.mark.parametrize("kwargs,message", [
    (dict(blocked=1.0), "blocked"), (dict(blocked=-0.1), "blocked"), (dict(size=3), "size"),
    (dict(size=2), "size"), (dict(size=10, blocked=0.9), "no solvable"),
    (dict(start=(0, 0)), "start"), (dict(start=(5, 5), goal=(5, 5), size=10), "differ"),
    (dict(seed=-1), "seed"), (dict(size=10.5), "size"),
])
def test_impossible_requests_raise_value_errors_that_say_why(kwargs, message):
    with pytest.raises(ValueError, match=message):
        qlambda.generate_maze(0, **kwargs)


def test_count_must_be_positive():
    with pytest.raises(ValueError, match="count"):
        qlambda.generate_mazes(0)
