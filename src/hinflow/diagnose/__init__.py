"""Diagnostic probes for your own task: read a trained policy, planner or run and say where the flows or the
policy fall short. Read only to diagnose; nothing here feeds training. `hinflow diagnose <probe> --help`.

- `flow_gap`: on demo episodes, the policy's action error given the achieved flows vs the planner's, and how
  long and well-aimed the planner's flows are against the achieved ones.
- `flow_following`: over an online run's relabelled episodes, how far the policy's achieved flows are from what
  the frozen planner asked for, at the start and at the end of the run.
- `release_probe`: counterfactual continuations (release / hold / lower) at chosen steps of PlaceSphere
  episodes: can flows alone make the policy let go or grasp, and which one does the planner ask for.
- `stages`: where PlaceSphere evaluations fail (furthest stage reached, from the simulator's body poses).
- `rollout_stats`: what an online run's rollouts did, read from its buffer (no simulator).
- `paired`: did one evaluation beat another on the same seeds (exact sign test on the episodes that changed).
"""
