# Heuristic traces with their observations (for the law pipeline and behaviour cloning).
name: collect_heuristic
split: train
episodes: 256
batch_size: 128
style: compact
agents:
  - planner: heuristic
  - planner: heuristic
trace_jax_prompts: true
output: runs/eval/collect_heuristic
