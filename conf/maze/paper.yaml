# The paper's mazes: 20 random 100x100 mazes (outer wall), ~20% of the fields blocked,
# start and goal at opposite inner corners. Maze i is qlambda.generate_maze(i, size, blocked, seed).
size: 100      # or a list of sizes, count mazes of each: [10, 100, 1000] (experiment=scale)
blocked: 0.2
seed: 0        # maze-generation seed (not the run seed): same seed, same 20 mazes
count: 20      # mazes 0..count-1
start: null    # null: the core's default (1, 1); or [row, col]
goal: null     # null: the core's default (size-2, size-2); or [row, col]
