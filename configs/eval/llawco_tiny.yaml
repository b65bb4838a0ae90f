# The law-guided planner (Alice) with a heuristic partner on the tiny local model. `llawco run` fills in
# options.laws and the trained adapter; to run it alone add: agents.0.options.laws=PATH
name: llawco_tiny
split: tdw24-test
batch_size: 24
style: compact
agents:
  - {planner: llawco, backend: tiny}
  - {planner: heuristic}
backends:
  tiny: {type: hf, model: runs/tiny-model, batch_size: 48}
sampling: {temperature: 0.7, top_p: 1.0, max_tokens: 256}
output: runs/eval/llawco_tiny
