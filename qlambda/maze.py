"""The paper's random mazes: a square grid with an outer wall, about 20% of the inner fields
blocked, one start S and goal G shared by all mazes, unsolvable draws discarded and redrawn.

Maze ``index`` of a set is drawn from its own stream ``(seed, index)``, so any one maze can be
rebuilt alone (as a Ray worker does) and equals the one in ``generate_mazes``.
"""

from dataclasses import dataclass, field

import numpy as np

from . import validate

# Actions as in the paper: north, east, south, west, as (row, column) moves.
ACTIONS = ((-1, 0), (0, 1), (1, 0), (0, -1))
ACTION_NAMES = ("north", "east", "south", "west")
MAX_DRAWS = 1000  # draws per maze before a request is declared impossible


@dataclass(frozen=True, eq=False)
class Maze:
    grid: np.ndarray  # bool (size, size): True = blocked (the outer wall included)
    start: tuple[int, int]
    goal: tuple[int, int]
    shortest_path: int  # fewest moves from start to goal (BFS)
    size: int
    blocked: float  # the requested fraction of blocked inner fields
    seed: int
    index: int
    _next: np.ndarray = field(repr=False, default=None)

    @property
    def n_states(self) -> int:
        return self.size * self.size

    @property
    def n_actions(self) -> int:
        return len(ACTIONS)

    def state(self, cell: tuple[int, int]) -> int:
        return cell[0] * self.size + cell[1]

    @property
    def start_state(self) -> int:
        return self.state(self.start)

    @property
    def goal_state(self) -> int:
        return self.state(self.goal)

    @property
    def next_state(self) -> np.ndarray:
        """int64 (n_states, 4): where each action leads; a blocked move stays put."""
        return self._next

    def optimum(self, window: int = 10_000, goal_reward: float = 1000.0,
                step_reward: float = -1.0) -> float:
        """Reward of an agent that walks shortest paths only, over ``window`` steps.

        Each trial of L moves earns (L - 1) step rewards and one goal reward.
        """
        per_trial = (self.shortest_path - 1) * step_reward + goal_reward
        return window / self.shortest_path * per_trial

    def to_text(self) -> str:
        """'#' blocked, '.' free, 'S' start, 'G' goal; one line per row."""
        rows = []
        for r in range(self.size):
            line = ["#" if b else "." for b in self.grid[r]]
            if r == self.start[0]:
                line[self.start[1]] = "S"
            if r == self.goal[0]:
                line[self.goal[1]] = "G"
            rows.append("".join(line))
        return "\n".join(rows)

    def __str__(self) -> str:
        return self.to_text()

    def to_rgb(self, scale: int = 4) -> np.ndarray:
        """uint8 (H, W, 3) image: walls dark, free fields white, S green, G red."""
        img = np.where(self.grid[..., None], 40, 255).astype(np.uint8).repeat(3, axis=2)
        img[self.start] = (0, 160, 0)
        img[self.goal] = (200, 0, 0)
        return img.repeat(scale, axis=0).repeat(scale, axis=1)

    def save_png(self, path, scale: int = 4) -> None:
        import matplotlib.image  # only the reports need it

        matplotlib.image.imsave(path, self.to_rgb(scale))


def generate_mazes(count: int = 20, size: int = 100, blocked: float = 0.2, seed: int = 0,
                   start=None, goal=None) -> list[Maze]:
    """``count`` solvable random mazes (the paper's default: 20 of 100x100, 20% blocked)."""
    count = validate.integer("count", count, minimum=1)
    return [generate_maze(i, size, blocked, seed, start, goal) for i in range(count)]


def generate_maze(index: int, size: int = 100, blocked: float = 0.2, seed: int = 0,
                  start=None, goal=None) -> Maze:
    """Maze number ``index`` of the set ``(size, blocked, seed)``."""
    index = validate.integer("index", index, minimum=0)
    size, blocked, seed = _check_request(size, blocked, seed)
    start = _inner_cell("start", start, size, default=(1, 1))
    goal = _inner_cell("goal", goal, size, default=(size - 2, size - 2))
    if start == goal:
        raise ValueError(f"start and goal must differ, both are {start}")
    rng = np.random.default_rng([seed, index])
    for _ in range(MAX_DRAWS):
        grid = _draw_grid(rng, size, blocked, start, goal)
        next_state = _next_state_table(grid)
        length = _moves_between(next_state, size, start, goal)
        if length is not None:
            return Maze(grid, start, goal, length, size, blocked, seed, index, next_state)
    raise ValueError(
        f"no solvable {size}x{size} maze with blocked={blocked} in {MAX_DRAWS} draws "
        f"(seed={seed}, index={index}): lower `blocked`"
    )


def _check_request(size, blocked, seed):
    size = validate.integer("size", size)
    if size < 4:
        raise ValueError(
            f"size must be >= 4 (an outer wall around distinct start and goal corners), got {size}"
        )
    blocked = validate.real("blocked", blocked)
    if not 0.0 <= blocked < 1.0:
        raise ValueError(f"blocked must be in [0, 1), the fraction of inner fields, got {blocked}")
    seed = validate.integer("seed", seed, minimum=0)
    return size, blocked, seed


def _inner_cell(name, cell, size, default):
    if cell is None:
        return default
    try:
        r, c = (int(v) for v in cell)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a (row, column) pair, got {cell!r}") from None
    if not (1 <= r <= size - 2 and 1 <= c <= size - 2):
        raise ValueError(f"{name} {cell!r} is not an inner field of a {size}x{size} maze")
    return (r, c)


def _draw_grid(rng, size, blocked, start, goal):
    """Outer wall plus round(blocked * inner fields) blocked inner fields, never S or G."""
    grid = np.zeros((size, size), dtype=bool)
    grid[0, :] = grid[-1, :] = grid[:, 0] = grid[:, -1] = True
    # the inner fields in row-major order without S and G: the draw indexes this list
    rows, cols = np.divmod(np.arange((size - 2) ** 2), size - 2)
    rows, cols = rows + 1, cols + 1
    keep = ~(((rows == start[0]) & (cols == start[1])) | ((rows == goal[0]) & (cols == goal[1])))
    rows, cols = rows[keep], cols[keep]
    n_blocked = min(round(blocked * (size - 2) ** 2), len(rows))
    chosen = rng.choice(len(rows), size=n_blocked, replace=False)
    grid[rows[chosen], cols[chosen]] = True
    return grid


def shortest_path(grid: np.ndarray, start, goal) -> int | None:
    """Fewest moves from start to goal through free fields (BFS), or None if unreachable."""
    return _moves_between(_next_state_table(grid), grid.shape[0], start, goal)


def _moves_between(next_state: np.ndarray, size: int, start, goal) -> int | None:
    """BFS over the move table a level at a time (a blocked move stays put, so it is never
    new): the number of levels from cell ``start`` to cell ``goal``, or None."""
    start, goal = start[0] * size + start[1], goal[0] * size + goal[1]
    reached = np.zeros(len(next_state), dtype=bool)
    reached[start] = True
    frontier = np.array([start])
    moves = 0
    while not reached[goal]:
        candidates = next_state[frontier].ravel()
        frontier = np.unique(candidates[~reached[candidates]])
        if frontier.size == 0:
            return None
        reached[frontier] = True
        moves += 1
    return moves


def _next_state_table(grid: np.ndarray) -> np.ndarray:
    """int64 (size * size, 4): the field each action leads to; off the grid or into a
    blocked field the agent stays put."""
    size = grid.shape[0]
    rows, cols = np.divmod(np.arange(size * size), size)
    table = np.empty((size * size, len(ACTIONS)), dtype=np.int64)
    for a, (dr, dc) in enumerate(ACTIONS):
        to_row, to_col = rows + dr, cols + dc
        inside = (to_row >= 0) & (to_row < size) & (to_col >= 0) & (to_col < size)
        free = inside.copy()
        free[inside] = ~grid[to_row[inside], to_col[inside]]
        table[:, a] = np.where(free, to_row * size + to_col, rows * size + cols)
    return table
