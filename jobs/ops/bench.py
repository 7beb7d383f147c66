"""Speed of the learners on the paper's 100x100 maze, in one process, as ratios.

    python -m jobs.bench [--steps 2000000] [--repeat 3] [--json out.json] [--baseline REV]

Every kernel is compiled and warmed up first; each system then runs ``--steps`` steps of
the paper's loop ``--repeat`` times, the repeats taken in turn (every system once, then
every system again), so a minutes-long slow phase of a shared machine reaches all systems
in a repeat alike. A run is deterministic, so its block k (10,000 steps) does the same work
in every repeat: the figure is the sum over blocks of each block's fastest repeat: the run
as the least disturbed machine would have timed it (on a shared machine, whole repeats of
one run differ by 30% and more). Targets (issue 2): Q-learning
near a plain compiled loop; Fast Q(lambda) <= 1.7x Q-learning at every lambda and max/min
across lambda <= 1.25; PW at lambda = 0.95 >= 3x Fast, growing with lambda.

Each learner is also timed on its updates alone: one fixed random walk through the maze,
replayed into it (no action selection, no environment), the same block by block. That
column says how much of a system's time is its own work (README, Speed).

``--beyond`` times the learners beyond the paper instead (issue 19): Fast Watkins
Q(lambda), Fast Sarsa(lambda) and true online Sarsa(lambda) at every lambda beside
Q-learning and Fast Q(lambda), and Fast Watkins Q(0.95) at constant exploration rates 0.05,
0.2 and 0.5 (P_max = 1 - rate); targets: each <= 1.7x Q-learning at every lambda, max/min
across lambda <= 1.25, Watkins' max/min across the exploration rates <= 1.2.

``--scale`` times q, fast, watkins, pw and naive (lambda 0.95) on mazes from 10x10 to
1000x1000 (10^2 to 10^6 states): ns/step against |S| (naive runs fewer steps, its work a
step is |S||A|); target: Fast within 2x from the smallest maze to the largest.

With ``--baseline REV`` the core of git revision REV (jobs/baseline.py) runs every system
too, in the same rounds, each of its runs beside the current code's: the baseline column
and the ratio current / baseline say whether a change of the kernels made them slower.
"""

import argparse
import json
import sys
import time

import numpy as np
from numba import njit

import qlambda
from jobs.ops import baseline as jobs_baseline
from jobs.report.paper import load_table
from qlambda import loop, rng
from qlambda.experiment import random_walk

LAMBDAS = (0.5, 0.7, 0.9, 0.95, 0.99)
PAPER_BETA = {row.lam: row.beta for row in load_table().values() if row.algorithm == "fast"}
FAST_OVER_Q, FAST_SPREAD, PW_OVER_FAST = 1.7, 1.25, 3.0  # the targets of issue 2
BLOCK = 10_000  # steps a timed block


@njit(cache=True, _nrt=False, error_model="numpy")
def plain_q_learning(Q, next_state, start, goal, state_rng, t_begin, n_steps, steps, gamma, s):
    """Q-learning written out by hand in one function: the floor for the learner kernels."""
    n_actions = next_state.shape[1]
    reward = 0.0
    for t in range(t_begin, t_begin + n_steps):
        a = loop.max_random_action(Q, s, n_actions, 0.5 + 0.5 * t / steps, state_rng)
        s_next = next_state[s, a]
        node = s * n_actions + a
        if s_next == goal:
            Q[node] += 1000.0 - Q[node]
            reward += 1000.0
            s = start
        else:
            v = Q[s_next * n_actions]
            for b in range(1, n_actions):
                v = max(v, Q[s_next * n_actions + b])
            Q[node] += -1.0 + gamma * v - Q[node]
            reward -= 1.0
            s = s_next
    return reward, s


def time_plain(maze, steps):
    """CPU seconds of each 10,000-step block of the hand-written loop."""
    Q = np.zeros(maze.n_states * maze.n_actions)
    args = (maze.next_state, maze.start_state, maze.goal_state)
    plain_q_learning(Q.copy(), *args, rng.make_rng(0), 0, 1000, 1000, 0.99, args[1])  # compile
    state_rng, s, blocks = rng.make_rng(0), maze.start_state, []
    for begin in range(0, steps, BLOCK):
        cpu0 = time.thread_time()
        _, s = plain_q_learning(Q, *args, state_rng, begin, min(BLOCK, steps - begin), steps,
                                0.99, s)
        blocks.append(time.thread_time() - cpu0)
    return np.array(blocks)


def bench_learner(maze, name, lam, beta, core=qlambda):
    return core.make_learner(name, maze.n_states, maze.n_actions, gamma=0.99, lam=lam,
                             beta=beta, cutoff=0.01, pw_rate="own")


def time_system(maze, name, lam, beta, steps, core=qlambda, exploration=None):
    """CPU seconds of each block of one run, and the run's updates per step; `core` is
    this qlambda or a baseline's (jobs/baseline.py), on its own maze object; exploration:
    a constant 1 - P_max instead of the paper's schedule."""
    p_max = {} if exploration is None else dict(p_max_start=1.0 - exploration,
                                                p_max_end=1.0 - exploration)
    result = core.run_learner(bench_learner(maze, name, lam, beta, core), maze,
                              core.Schedule(steps=steps, seed=0, monitor_every=BLOCK,
                                            final_window=min(BLOCK, steps), **p_max))
    return result.cpu_curve, result.updates_per_step


def time_updates(maze, name, lam, beta, walk):
    """CPU seconds of each block of `walk` replayed into a fresh learner: its updates alone."""
    learner = bench_learner(maze, name, lam, beta)
    blocks = []
    for begin in range(0, walk[0].shape[0], BLOCK):
        part = tuple(column[begin:begin + BLOCK] for column in walk)
        cpu0 = time.thread_time()
        learner.replay(*part)
        blocks.append(time.thread_time() - cpu0)
    return np.array(blocks)


def ns_per_step(block_times, steps):
    """Each block's fastest repeat, summed (see the module's docstring)."""
    return float(np.min(block_times, axis=0).sum() / steps * 1e9)


def systems():
    yield "Q-learning", "q", 0.0, 0.0
    for name, label in (("fast", "Fast"), ("pw", "PW")):
        for lam in LAMBDAS:
            yield f"{label} Q({lam})", name, lam, PAPER_BETA[lam]
    yield "naive Q(0.9)", "naive", 0.9, 0.2


def measure(steps, repeat, naive_steps, baseline=None):
    maze = qlambda.generate_maze(0)
    qlambda.warm_up()
    if baseline is not None:
        baseline.warm_up()
        baseline_maze = baseline.generate_maze(0)
        before = {label: [] for label, *_ in systems()}
    walk = random_walk(maze, steps, seed=0)
    for _, name, lam, beta in systems():  # compile the replay kernels before any timing
        time_updates(maze, name, lam, beta, tuple(column[:10] for column in walk))
    plain, runs, alone = [], {label: [] for label, *_ in systems()}, {}
    for _ in range(repeat):  # round-robin: each repeat times every system, so a phase of a
        plain.append(time_plain(maze, steps))  # slow machine reaches all of them alike
        for label, name, lam, beta in systems():
            n = naive_steps if name == "naive" else steps
            runs[label].append(time_system(maze, name, lam, beta, n))
            if baseline is not None:
                before[label].append(time_system(baseline_maze, name, lam, beta, n, baseline))
            part = tuple(column[:n] for column in walk)
            alone.setdefault(label, []).append(time_updates(maze, name, lam, beta, part))
    rows = {"plain compiled loop": dict(ns_per_step=ns_per_step(plain, steps),
                                        alone_ns_per_step=None, updates_per_step=1.0,
                                        steps=steps)}
    for label, name, _, _ in systems():
        n = naive_steps if name == "naive" else steps
        rows[label] = dict(ns_per_step=ns_per_step([r[0] for r in runs[label]], n),
                           alone_ns_per_step=ns_per_step(alone[label], n),
                           updates_per_step=runs[label][0][1], steps=n)
        if baseline is not None:
            rows[label]["baseline_ns_per_step"] = ns_per_step([r[0] for r in before[label]], n)
    return rows


def verdicts(rows):
    ns = {k: v["ns_per_step"] for k, v in rows.items()}
    fast = [ns[f"Fast Q({lam})"] for lam in LAMBDAS]
    pw = [ns[f"PW Q({lam})"] for lam in LAMBDAS]
    q = ns["Q-learning"]
    over_q, spread = max(fast) / q, max(fast) / min(fast)
    best = LAMBDAS.index(0.95)
    pw_over_fast = pw[best] / fast[best]
    alone = {k: v["alone_ns_per_step"] for k, v in rows.items()}
    # the time the target leaves Fast beyond Q-learning, against what Fast's updates alone
    # take beyond Q-learning's: above 1, no overlap with selection and environment suffices
    fast_extra = max(alone[f"Fast Q({lam})"] for lam in LAMBDAS) - alone["Q-learning"]
    checks = {
        "Q-learning / plain compiled loop": (q / ns["plain compiled loop"], "report"),
        f"max Fast / Q-learning (<= {FAST_OVER_Q:g})": (over_q, over_q <= FAST_OVER_Q),
        f"Fast's extra updates alone / {FAST_OVER_Q:g}x budget": (
            fast_extra / ((FAST_OVER_Q - 1.0) * q), "report"),
        f"Fast max/min across lambda (<= {FAST_SPREAD:g})": (spread, spread <= FAST_SPREAD),
        f"PW / Fast at lambda 0.95 (>= {PW_OVER_FAST:g})": (pw_over_fast,
                                                            pw_over_fast >= PW_OVER_FAST),
        "PW grows with lambda": (pw[-1] / pw[0],
                                 all(a < b for a, b in zip(pw, pw[1:], strict=False))),
    }
    return {k: {"value": v, "ok": ok} for k, (v, ok) in checks.items()}


def print_report(rows, checks, out=sys.stdout):
    q = rows["Q-learning"]["ns_per_step"]
    compared = any("baseline_ns_per_step" in row for row in rows.values())
    extra = f" {'baseline':>9} {'/ baseline':>10}" if compared else ""
    print(f"{'system':22} {'ns/step':>9} {'x Q-learning':>13} {'updates alone':>14} "
          f"{'updates/step':>13} {'steps':>10}{extra}", file=out)
    for label, row in rows.items():
        alone = row["alone_ns_per_step"]
        alone = f"{alone:14.1f}" if alone is not None else f"{'-':>14}"
        before = row.get("baseline_ns_per_step")
        versus = (f" {before:9.1f} {row['ns_per_step'] / before:10.2f}" if before
                  else (f" {'-':>9} {'-':>10}" if compared else ""))
        print(f"{label:22} {row['ns_per_step']:9.1f} {row['ns_per_step'] / q:13.2f} {alone} "
              f"{row['updates_per_step']:13.2f} {row['steps']:10d}{versus}", file=out)
    print(file=out)
    for name, check in checks.items():
        verdict = "" if check["ok"] == "report" else ("PASS" if check["ok"] else "FAIL")
        print(f"{name:42} {check['value']:7.2f}  {verdict}", file=out)


# --- beyond the paper (issue 19) -----------------------------------------------------------

BEYOND = ("watkins", "sarsa", "true_online_sarsa")
EXPLORATION = (0.05, 0.2, 0.5)
WATKINS_SPREAD = 1.2  # max/min of Watkins' ns/step across EXPLORATION
SCALE_SIZES = (10, 32, 100, 316, 1000)
SCALE_LEARNERS = ("q", "fast", "watkins", "pw", "naive")
SCALE_FAST_SPREAD = 2.0


# Sarsa(lambda) with accumulating traces diverges at Fast Q(lambda)'s betas (max|Q| 7.9e6 at
# lambda 0.9, 5.1e6 at 0.99 on maze 0; the dense textbook Sarsa alike), and a diverged agent
# stuck at a wall times at memory latency. The paper's rule applied to Sarsa: the lowest beta
# whose values stay bounded on maze 0.
SARSA_BETA = {0.5: 0.0, 0.7: 0.1, 0.9: 0.3, 0.95: 0.4, 0.99: 0.5}


def beyond_beta(name, lam):
    """The paper's beta for lambda (Sarsa: its own, SARSA_BETA); true online Sarsa(lambda) is
    exact with a constant alpha."""
    if name == "sarsa" and lam in SARSA_BETA:
        return SARSA_BETA[lam]
    return 0.0 if name == "true_online_sarsa" or lam == 0 else PAPER_BETA[lam]


def beyond_systems():
    """(label, learner, lambda, beta, exploration): exploration None is the paper's schedule."""
    yield "Q-learning", "q", 0.0, 0.0, None
    for name in ("fast", *BEYOND):
        for lam in LAMBDAS:
            yield qlambda.learners.entry(name).system(lam), name, lam, beyond_beta(name, lam), None
    for rate in EXPLORATION:
        yield f"Fast Watkins Q(0.95) @{rate:g}", "watkins", 0.95, beyond_beta("watkins", 0.95), rate


def measure_beyond(steps, repeat):
    maze = qlambda.generate_maze(0)
    qlambda.warm_up([name for _, name, *_ in beyond_systems()])
    runs = {label: [] for label, *_ in beyond_systems()}
    for _ in range(repeat):  # round-robin, as measure
        for label, name, lam, beta, rate in beyond_systems():
            runs[label].append(time_system(maze, name, lam, beta, steps, exploration=rate))
    return {label: dict(ns_per_step=ns_per_step([r[0] for r in runs[label]], steps),
                        alone_ns_per_step=None, updates_per_step=runs[label][0][1],
                        steps=steps) for label in runs}


def verdicts_beyond(rows):
    ns = {k: v["ns_per_step"] for k, v in rows.items()}
    q = ns["Q-learning"]
    checks = {}
    for name in ("fast", *BEYOND):
        entry = qlambda.learners.entry(name)
        times = [ns[entry.system(lam)] for lam in LAMBDAS]
        over_q, spread = max(times) / q, max(times) / min(times)
        checks[f"max {entry.legend} / Q-learning (<= {FAST_OVER_Q:g})"] = (
            over_q, over_q <= FAST_OVER_Q)
        checks[f"{entry.legend} max/min across lambda (<= {FAST_SPREAD:g})"] = (
            spread, spread <= FAST_SPREAD)
    watkins = [ns[f"Fast Watkins Q(0.95) @{rate:g}"] for rate in EXPLORATION]
    spread = max(watkins) / min(watkins)
    checks[f"Watkins max/min across exploration (<= {WATKINS_SPREAD:g})"] = (
        spread, spread <= WATKINS_SPREAD)
    return {k: {"value": v, "ok": ok} for k, (v, ok) in checks.items()}


def measure_scale(sizes, steps, naive_work):
    """ns/step of SCALE_LEARNERS (lambda 0.95) on mazes of each size; naive runs
    naive_work / (|S||A|) steps (at least 100, at most `steps`)."""
    rows = {}
    for size in sizes:
        maze = qlambda.generate_maze(0, size=size)
        n_saps = maze.n_states * maze.n_actions
        row = {"states": maze.n_states}
        for name in SCALE_LEARNERS:
            lam = 0.0 if name == "q" else 0.95
            n = min(steps, max(100, naive_work // n_saps)) if name == "naive" else steps
            times, _ = time_system(maze, name, lam, beyond_beta(name, lam), n)
            row[name] = dict(ns_per_step=float(times.sum() / n * 1e9), steps=n)
        rows[f"{size}x{size}"] = row
    return rows


def verdicts_scale(rows):
    fast = [row["fast"]["ns_per_step"] for row in rows.values()]
    naive = [row["naive"]["ns_per_step"] for row in rows.values()]
    spread = max(fast) / min(fast)
    checks = {
        f"Fast max/min across maze sizes (<= {SCALE_FAST_SPREAD:g})": (
            spread, spread <= SCALE_FAST_SPREAD),
        "naive largest / smallest maze": (naive[-1] / naive[0], "report"),
    }
    return {k: {"value": v, "ok": ok} for k, (v, ok) in checks.items()}


def print_scale(rows, checks, out=sys.stdout):
    print(f"{'maze':10} {'states':>9} " + " ".join(f"{n:>10}" for n in SCALE_LEARNERS)
          + "   (ns/step)", file=out)
    for label, row in rows.items():
        print(f"{label:10} {row['states']:9d} "
              + " ".join(f"{row[n]['ns_per_step']:10.1f}" for n in SCALE_LEARNERS), file=out)
    print(file=out)
    for name, check in checks.items():
        verdict = "" if check["ok"] == "report" else ("PASS" if check["ok"] else "FAIL")
        print(f"{name:42} {check['value']:7.2f}  {verdict}", file=out)


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m jobs.bench",
                                     description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=2_000_000, help="steps per timed run")
    parser.add_argument("--repeat", type=int, default=3,
                        help="repeats; each block's fastest counts")
    parser.add_argument("--naive-steps", type=int, default=20_000,
                        help="steps for the dense O(|S||A|) reference (it is ~10^4x slower)")
    parser.add_argument("--json", metavar="PATH", help="also write the figures as JSON")
    parser.add_argument("--baseline", metavar="REV",
                        help="also time the core of this git revision, interleaved")
    parser.add_argument("--beyond", action="store_true",
                        help="time the learners beyond the paper (issue 19) instead")
    parser.add_argument("--scale", action="store_true",
                        help="ns/step against maze size, 10x10 to 1000x1000, instead")
    parser.add_argument("--naive-work", type=int, default=200_000_000,
                        help="--scale: SAP updates naive may take per maze")
    args = parser.parse_args(argv)
    if args.scale:
        rows = measure_scale(SCALE_SIZES, args.steps, args.naive_work)
        return report(rows, verdicts_scale(rows), print_scale, "scale", args.json)
    if args.steps < 1_000_000:
        parser.error("--steps must be >= 1000000 (the issue's minimum)")
    if args.beyond:
        rows = measure_beyond(args.steps, max(1, args.repeat))
        return report(rows, verdicts_beyond(rows), print_report, "systems", args.json)
    try:
        baseline = jobs_baseline.load(args.baseline) if args.baseline else None
    except jobs_baseline.BaselineError as error:
        parser.error(f"--baseline {args.baseline}: {error}")
    rows = measure(args.steps, max(1, args.repeat), args.naive_steps, baseline)
    return report(rows, verdicts(rows), print_report, "systems", args.json)


def report(rows, checks, show, key, json_path) -> int:
    """Print the figures and their checks; with --json, also write them under `key`."""
    show(rows, checks)
    if json_path:
        with open(json_path, "w") as f:
            json.dump({key: rows, "checks": checks}, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
