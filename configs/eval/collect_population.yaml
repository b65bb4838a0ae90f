# Behaviour-population traces with their observations, for the law study: Alice is drawn from the
# population (each habit in about one agent in six, a fixed seed), Bob is a fixed plain heuristic partner.
# The habits each agent drew are recorded in every episode's trace (`habits`).
name: collect_population
split: train
episodes: 256
batch_size: 128
style: compact
agents:
  - planner: population
    options: {seed: 0}
  - planner: heuristic
trace_jax_prompts: true
output: runs/eval/collect_population
