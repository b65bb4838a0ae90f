# Alice: ReAct on the tiny model; Bob: the heuristic.
name: react_heuristic_tiny
split: tdw24-test
batch_size: 24
style: compact
agents:
  - {planner: react, backend: tiny}
  - {planner: heuristic}
backends:
  tiny: {type: hf, model: runs/tiny-model, batch_size: 48}
sampling: {temperature: 0.7, top_p: 1.0, max_tokens: 16}
output: runs/eval/react_heuristic_tiny
