# A few small mazes, for smoke tests and quick looks.
size: 12
blocked: 0.2
seed: 0
count: 2
start: null
goal: null
