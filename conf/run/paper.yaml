# The paper's run: 5M steps, gamma 0.99, max-random exploration with P_max rising 0.5 -> 1.0,
# reward -1 per step and +1000 at the goal, monitored every 10,000 steps.
steps: 5000000
gamma: 0.99
monitor_every: 10000      # steps per monitoring block (one curve point per block)
final_window: 10000       # final performance = reward in the last final_window steps
goal_reward: 1000.0
step_reward: -1.0
p_max_start: 0.5
p_max_end: 1.0
reset_at_goal: true
steps_by_learner: null    # a learner's own run length, e.g. {naive: 5000}: monitor_every and
                          # final_window are clipped to it (experiment=scale)
