# coela planner for both agents on the tiny local model (build it first: agents tiny-model --out runs/tiny-model).
name: coela_tiny
split: tdw24-test
batch_size: 24
style: compact
agents:
  - {planner: coela, backend: tiny}
  - {planner: coela, backend: tiny}
backends:
  tiny: {type: hf, model: runs/tiny-model, batch_size: 48}
sampling: {temperature: 0.7, top_p: 1.0, max_tokens: 64}
output: runs/eval/coela_tiny
