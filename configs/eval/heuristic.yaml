# Two heuristic agents through the harness (a reference row; `jaxworld eval` is the fast path).
name: heuristic
split: tdw24-test
batch_size: 24
agents:
  - planner: heuristic
  - planner: heuristic
output: runs/eval/heuristic
